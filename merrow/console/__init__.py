"""The operator console: a viser web page showing the mission and taking operator actions.

The mission publishes a :class:`ConsoleSnapshot` (map, frontier, one :class:`VehicleView`
per vehicle) through :meth:`OperatorConsole.update`; a render thread turns the latest one
into a 3D scene. Operator actions from the page (select a suggestion, inject a goal, hold,
resume, finish) are checked by :class:`ConsoleAccess` (token, one controlling browser per
vehicle) and pushed to that vehicle's :class:`~merrow.planner.operators.QueueOperator`.
Every request to the page passes :class:`RequestGate` first (Host and Origin must be the
console's own; the operator token is needed to view, unless the view is public, and to command).

The modules follow those seams: :mod:`~merrow.console.snapshot` (what the mission sends),
:mod:`~merrow.console.scene` (NED -> z-up and the viser scene nodes),
:mod:`~merrow.console.access` (token, rate limits, who controls which vehicle),
:mod:`~merrow.console.origins` (the Host and Origin a request may carry),
:mod:`~merrow.console.gate` (the check of every request),
:mod:`~merrow.console.clients` (per-browser state) and
:mod:`~merrow.console.server` (the web server and the per-browser panel). Needs the
``console`` extra (viser).
"""

from merrow.console.access import (
    TOKEN_ENV,
    AccessSettings,
    ActionRecord,
    ConsoleAccess,
    ConsoleSecurityError,
    TokenCheck,
    TokenGuard,
    generate_token,
    load_token,
    read_token_file,
)
from merrow.console.clients import HEADLESS_CHROMIUM_ARGS
from merrow.console.gate import RequestGate
from merrow.console.origins import OriginPolicy, is_loopback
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
from merrow.console.server import OperatorConsole
from merrow.console.snapshot import ConsoleSnapshot, VehicleView

__all__ = [
    "HEADLESS_CHROMIUM_ARGS",
    "TOKEN_ENV",
    "AccessSettings",
    "ActionRecord",
    "ConsoleAccess",
    "ConsoleSecurityError",
    "ConsoleSettings",
    "ConsoleSnapshot",
    "OperatorConsole",
    "OriginPolicy",
    "RequestGate",
    "SceneNodes",
    "SuggestionScene",
    "TokenCheck",
    "TokenGuard",
    "VehicleScene",
    "VehicleView",
    "depth_colors",
    "generate_token",
    "goal_from_zup",
    "goal_to_eta",
    "is_loopback",
    "load_token",
    "pose_to_zup",
    "read_token_file",
    "vehicle_scene",
]
