"""The mission's behaviour tree (py_trees).

::

    [?] mission
        [->] end
            (?) finish requested or nothing worth seeing left
            [!] terminate
        [->] explore
            [!] update map and collision world
            [!] suggest (every cycle period)
            [!] wait for operator or timeout
            [!] execute and monitor (replan on map change)

``[?]`` is a selector, ``[->]`` a sequence (both without memory: every tick starts
from the top, so an operator finish or a low-information verdict is seen at once),
``(?)`` a condition and ``[!]`` an action. "execute and monitor" is RUNNING while a
trajectory is flown. The engine (:class:`merrow.planner.engine.AutonomyEngine`) does
the work; the behaviours only decide the order. :func:`render` prints the tree for
documentation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import py_trees
from py_trees.common import Status

if TYPE_CHECKING:
    from merrow.planner.engine import AutonomyEngine


class EngineAction(py_trees.behaviour.Behaviour):
    """A leaf that runs one engine step.

    Args:
        name: Name shown in the tree.
        run: The step; returns a status, or None for SUCCESS.
    """

    def __init__(self, name: str, run: Callable[[], Status | None]) -> None:
        super().__init__(name)
        self._run = run

    def update(self) -> Status:
        """Run the step."""
        status = self._run()
        return Status.SUCCESS if status is None else status


class EngineCondition(py_trees.behaviour.Behaviour):
    """A leaf that is SUCCESS when a predicate holds, else FAILURE.

    Args:
        name: Name shown in the tree.
        predicate: The condition.
    """

    def __init__(self, name: str, predicate: Callable[[], bool]) -> None:
        super().__init__(name)
        self._predicate = predicate

    def update(self) -> Status:
        """Evaluate the predicate."""
        return Status.SUCCESS if self._predicate() else Status.FAILURE


def build_tree(engine: AutonomyEngine) -> py_trees.trees.BehaviourTree:
    """The mission tree over an engine (call ``setup()`` on the result)."""

    def should_finish() -> bool:
        return engine.state.finished or engine.low_information()

    def terminate() -> None:
        engine.finish(engine.state.finish_reason or engine.low_information_reason)

    def suggest() -> None:
        if engine.suggestion_due():
            engine.run_suggestion_cycle()

    end = py_trees.composites.Sequence(
        "end",
        memory=False,
        children=[
            EngineCondition("finish requested or nothing worth seeing left", should_finish),
            EngineAction("terminate", terminate),
        ],
    )
    explore = py_trees.composites.Sequence(
        "explore",
        memory=False,
        children=[
            EngineAction("update map and collision world", engine.update_world),
            EngineAction("suggest", suggest),
            EngineAction("wait for operator or timeout", engine.arbitrate),
            EngineAction("execute and monitor", engine.execute),
        ],
    )
    root = py_trees.composites.Selector("mission", memory=False, children=[end, explore])
    return py_trees.trees.BehaviourTree(root)


def render(tree: py_trees.trees.BehaviourTree) -> str:
    """The tree as text (for documentation and ``merrow tree``)."""
    return py_trees.display.unicode_tree(tree.root)
