"""Suite-wide test settings: the Hypothesis profiles.

Property tests take their number of examples from the profile, never from the test:

* ``fast``, loaded for a selection that leaves the slow tests out (``-m "not slow"``):
  a few examples per property, so the quick run still exercises every property;
* ``full``, loaded otherwise (the whole suite, CI): as many examples as the properties
  were written for;
* ``fuzz``: many more, for a deliberate fuzzing session
  (``MERROW_HYPOTHESIS_PROFILE=fuzz python -m pytest tests/test_fuzz_config.py``).

``fast`` and ``full`` are derandomised (the examples follow from each test's name), so a
failure repeats on the next run and on another machine; ``fuzz`` draws new examples.
``MERROW_HYPOTHESIS_PROFILE`` or Hypothesis' own ``--hypothesis-profile`` picks one by name.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

_COMMON = {
    "deadline": None,  # the machine is shared: wall time per example says nothing
    "suppress_health_check": [HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    "print_blob": True,
}
settings.register_profile("fast", max_examples=10, derandomize=True, **_COMMON)
settings.register_profile("full", max_examples=60, derandomize=True, **_COMMON)
settings.register_profile("fuzz", max_examples=2000, derandomize=False, **_COMMON)


def pytest_configure(config: pytest.Config) -> None:
    """Loads the Hypothesis profile of the selection (see the module docstring)."""
    name = os.environ.get("MERROW_HYPOTHESIS_PROFILE") or config.getoption("hypothesis_profile", None)
    if not name:
        name = "fast" if "not slow" in (config.getoption("markexpr", "") or "") else "full"
    settings.load_profile(name)
