"""merrow: shared-autonomy underwater inspection.

The parts import as ``merrow.mapping``, ``merrow.planner``, ``merrow.control``,
``merrow.estimation`` and ``merrow.sim``; this package holds the glue: frames and
message types, configuration loading, the mission runtime and the command line.
"""

from importlib.metadata import PackageNotFoundError, version

# coal, python-fcl and octomap-python each carry their own build of OctoMap (1.10, 1.9.8
# and a static 1.10); C++ symbols of the first one loaded are shared by all three, and the
# map they build differs in the last bits. Load coal first, before anything (trimesh
# imports python-fcl) can load another: mission results then do not depend on which
# module happened to be imported first.
import coal  # noqa: F401, E402  (imported for its side effect on the load order)

try:
    __version__ = version("merrow")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"
