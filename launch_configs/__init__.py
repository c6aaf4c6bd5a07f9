"""Launch configurations shipped with merrow (vehicles, scenarios, missions).

The folder is installed as ``merrow.launch_configs`` so that the built-in default
scenario is available after a plain ``pip install merrow``.
"""

from pathlib import Path

LAUNCH_CONFIGS_DIR: Path = Path(__file__).resolve().parent
"""Folder holding ``vehicles/``, ``scenarios/``, ``missions/``, ``runtimes/`` and ``suites/``."""
