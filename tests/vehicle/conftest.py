"""The ArduSub SITL fixture: one SITL process per test module, in its own folder and -I instance."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from merrow.vehicle.sitl import ArduSubSitl, SitlUnavailableError, find_ardusub


def require_sitl() -> None:
    """Fail in CI, skip elsewhere, when the SITL build is missing."""
    try:
        find_ardusub()
    except SitlUnavailableError as exc:
        if os.environ.get("CI", "").lower() in ("1", "true") or os.environ.get("MERROW_REQUIRE_SITL") == "1":
            pytest.fail(f"ArduSub SITL is required in CI: {exc}")
        pytest.skip(f"ArduSub SITL not available: {exc}")


@pytest.fixture(scope="module")
def sitl() -> Iterator[ArduSubSitl]:
    require_sitl()
    process = ArduSubSitl(instance=int(os.environ.get("MERROW_SITL_INSTANCE", "11")))
    process.start()
    try:
        yield process
    finally:
        process.stop()
