"""The operator console: a viser web page showing the mission and taking operator actions.

The mission publishes a :class:`ConsoleSnapshot` (map, frontier, one :class:`VehicleView`
per vehicle) through :meth:`OperatorConsole.update`; a render thread turns the latest one
into a 3D scene. Operator actions from the page (select a suggestion, inject a goal, hold,
resume, finish) are checked by :class:`ConsoleAccess` (token, one controlling browser per
vehicle) and pushed to that vehicle's :class:`~merrow.planner.operators.QueueOperator`.

The modules follow those seams: :mod:`~merrow.console.snapshot` (what the mission sends),
:mod:`~merrow.console.scene` (NED -> z-up and the viser scene nodes),
:mod:`~merrow.console.access` (token, loopback check, who controls which vehicle) and
:mod:`~merrow.console.server` (the web server and the per-browser panel). Needs the
``console`` extra (viser).
"""

from merrow.console.access import TOKEN_ENV, ActionRecord, ConsoleAccess, ConsoleSecurityError, is_loopback
from merrow.console.scene import (
    ConsoleSettings,
    SceneNodes,
    SuggestionScene,
    VehicleScene,
    depth_colors,
    goal_from_zup,
    goal_to_eta,
    pose_to_zup,
    vehicle_scene,
)
from merrow.console.server import HEADLESS_CHROMIUM_ARGS, OperatorConsole
from merrow.console.snapshot import ConsoleSnapshot, VehicleView

__all__ = [
    "HEADLESS_CHROMIUM_ARGS",
    "TOKEN_ENV",
    "ActionRecord",
    "ConsoleAccess",
    "ConsoleSecurityError",
    "ConsoleSettings",
    "ConsoleSnapshot",
    "OperatorConsole",
    "SceneNodes",
    "SuggestionScene",
    "VehicleScene",
    "VehicleView",
    "depth_colors",
    "goal_from_zup",
    "goal_to_eta",
    "is_loopback",
    "pose_to_zup",
    "vehicle_scene",
]
