"""merrow: shared-autonomy underwater inspection.

The parts import as ``merrow.mapping``, ``merrow.planner``, ``merrow.control``,
``merrow.estimation`` and ``merrow.sim``; this package holds the glue: frames and
message types, configuration loading, the mission runtime and the command line.
"""

__version__ = "0.1.0"
