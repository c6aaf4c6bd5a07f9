"""Property-based tests of the launch-config loader and the ``--set`` parser.

Whatever a file or an override holds, the loader either returns a config or raises
:class:`ConfigError` with one line per problem naming the file; it never raises
anything else, and it never accepts a variant every correct loader must reject.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from merrow.config import ConfigError, default_mission_path, load_config, load_mission
from merrow.config.mutations import mutants

# the number of examples comes from the profile of the selection (tests/conftest.py)
FUZZ = settings(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
# an example that loads a whole launch config costs 0.2-1 s: 5/12 of the profile's count (25 in the full suite)
FUZZ_LOADS = settings(FUZZ, max_examples=max(3, settings.default.max_examples * 5 // 12))


def _load(path: Path) -> str:
    """'accepted' or 'rejected'; any other exception fails the test."""
    try:
        load_config(path)
    except ConfigError as exc:
        assert exc.problems, "a ConfigError must name at least one problem"
        assert all("\n" not in line for line in exc.problems)
        return "rejected"
    return "accepted"


@FUZZ_LOADS
@given(seed=st.integers(min_value=0, max_value=2**31 - 1))
def test_mutated_shipped_configs_never_give_a_traceback(tmp_path: Path, seed: int) -> None:
    path = tmp_path / "config.yaml"
    (mutant,) = mutants(seed, 1, self_path=str(path))
    path.write_bytes(mutant.content)
    outcome = _load(path)
    assert not (mutant.must_reject and outcome == "accepted"), f"accepted an invalid variant: {mutant.name}"


@FUZZ
@given(content=st.binary(max_size=400))
def test_arbitrary_bytes_never_give_a_traceback(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "config.yaml"
    path.write_bytes(content)
    assert _load(path) == "rejected"  # no byte string this short is a complete config


_KEY = st.text(alphabet=st.characters(codec="utf-8", exclude_characters="=\n"), max_size=12)


@FUZZ_LOADS
@given(
    keys=st.lists(
        st.one_of(
            _KEY, st.sampled_from(["vehicle", "mpc", "horizon", "autonomy", "timeout", "scenario", "0", "fleet"])
        ),
        min_size=0,
        max_size=4,
    ),
    value=st.one_of(
        st.text(max_size=20), st.sampled_from(["1", "-1", ".nan", ".inf", "[1, 2]", "{a: 1}", "null", "[", "true"])
    ),
    separator=st.sampled_from(["=", ""]),
)
def test_any_override_is_applied_or_one_clear_line(keys: list[str], value: str, separator: str) -> None:
    text = ".".join(keys) + separator + value
    try:
        load_mission(default_mission_path(), [text])
    except ConfigError as exc:
        assert len(exc.problems) >= 1 and all("\n" not in line for line in exc.problems)


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_non_finite_override_is_rejected(value: str) -> None:
    with pytest.raises(ConfigError):
        load_mission(default_mission_path(), [f"vehicle.mass={value}"])
