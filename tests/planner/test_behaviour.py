"""The mission's behaviour tree: its shape, and the ``merrow tree`` rendering."""

from typer.testing import CliRunner

from merrow.cli import app


def test_tree_is_printed_with_every_step_in_order() -> None:
    result = CliRunner().invoke(app, ["tree"])
    assert result.exit_code == 0, result.output
    steps = [
        "mission",
        "end",
        "finish requested or nothing worth seeing left",
        "terminate",
        "explore",
        "update map and collision world",
        "suggest",
        "wait for operator or timeout",
        "execute and monitor",
    ]
    positions = [result.output.index(step) for step in steps]
    assert positions == sorted(positions)
