"""The mission's behaviour tree (py_trees): the mission loop as behaviours.

::

    [?] mission
        [->] failsafe guard
            (?) failsafe in force
            [!] pause the mission
        [->] end
            (?) finish requested or nothing worth seeing left
            [!] terminate
        [/] explore
            [!] update map and collision world
            [!] generate viewpoint sets
            [!] rank and publish suggestions
            [!] wait for operator or timeout
            [!] plan
            [!] replan on failure
            [!] execute and monitor

``[?]`` is a selector and ``[->]`` a sequence, both without memory: every tick starts
from the top, so a failsafe, an operator finish or a low-information verdict is seen at
once. The failsafe guard (:mod:`merrow.planner.behaviours_guard`) comes first: while
the vehicle's supervision flies a failsafe, the mission is paused (its goal dropped, no
new one chosen, an operator's finish taken once it recovers).
``[/]`` is a parallel (:class:`merrow.planner.mission_loop.EveryStep`): every step of
the loop is ticked, in order, at every tick, and each keeps its own status (the vehicle
flies while the operator is waited for, an operator choice overrides a flight at any
time, and a step that fails, e.g. a refused goal, does not stop the flight). ``explore``
is RUNNING while the mission goes on; its feedback names the steps that failed, else
those running.

The behaviours live in :mod:`merrow.planner.behaviours_guard`,
:mod:`merrow.planner.behaviours_cycle` and :mod:`merrow.planner.behaviours_motion`; each
sets its ``feedback_message`` to why it is RUNNING, SUCCESS or FAILURE. They share one
:class:`merrow.planner.mission_loop.LoopState` and take their services (map, collision
world, motion layer, arbiter, operator, strategy) from the engine given to
``setup(engine=...)``. :func:`status_lines` reports the live tree (:func:`status_text`
as text, as the operator console shows it), :func:`render` its shape.
"""

from __future__ import annotations

from collections.abc import Sequence

import py_trees

from merrow.planner.behaviours_cycle import FinishRequested, GenerateViewpoints, RankSuggestions, Terminate, UpdateWorld
from merrow.planner.behaviours_guard import FailsafeActive, PauseForFailsafe
from merrow.planner.behaviours_motion import ExecuteAndMonitor, Plan, ReplanOnFailure, WaitForOperator
from merrow.planner.mission_loop import EveryStep

__all__ = ["build_tree", "render", "status_lines", "status_text"]


def build_tree() -> py_trees.trees.BehaviourTree:
    """The mission tree; call ``setup(engine=...)`` on the result before ticking it."""
    guard = py_trees.composites.Sequence(
        "failsafe guard", memory=False, children=[FailsafeActive(), PauseForFailsafe()]
    )
    end = py_trees.composites.Sequence("end", memory=False, children=[FinishRequested(), Terminate()])
    explore = EveryStep(
        "explore",
        [
            UpdateWorld(),
            GenerateViewpoints(),
            RankSuggestions(),
            WaitForOperator(),
            Plan(),
            ReplanOnFailure(),
            ExecuteAndMonitor(),
        ],
    )
    root = py_trees.composites.Selector("mission", memory=False, children=[guard, end, explore])
    return py_trees.trees.BehaviourTree(root)


def render(tree: py_trees.trees.BehaviourTree) -> str:
    """The tree's shape as text (for documentation and ``merrow tree``)."""
    return py_trees.display.unicode_tree(tree.root)


def status_lines(tree: py_trees.trees.BehaviourTree) -> list[tuple[int, str, str, str]]:
    """Every node of the tree, depth first: (depth, name, status, feedback message)."""
    out: list[tuple[int, str, str, str]] = []

    def visit(node: py_trees.behaviour.Behaviour, depth: int) -> None:
        out.append((depth, node.name, node.status.value, node.feedback_message))
        for child in node.children:
            visit(child, depth + 1)

    visit(tree.root, 0)
    return out


def status_text(lines: Sequence[tuple[int, str, str, str]]) -> str:
    """:func:`status_lines` as text: one node a line, indented by depth, with its status and feedback."""
    return "\n".join(
        f"{'  ' * depth}{name} [{status}]" + (f": {feedback}" if feedback else "")
        for depth, name, status, feedback in lines
    )
