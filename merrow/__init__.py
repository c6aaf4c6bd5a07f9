"""merrow: shared-autonomy underwater inspection.

The parts import as ``merrow.mapping``, ``merrow.planner``, ``merrow.control``,
``merrow.estimation`` and ``merrow.sim``; this package holds the glue: frames and
message types, configuration loading, the mission runtime and the command line.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("merrow")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"
