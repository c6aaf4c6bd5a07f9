"""The wheel a user installs on a vehicle computer works outside the checkout."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

IMPORT_EVERY_PART = """
import sys
import merrow, merrow.planner, merrow.control, merrow.mapping, merrow.estimation, merrow.sim
from merrow.config import default_scenario_path, load_scenario
from merrow.control.vehicle_model import VehicleModel
scenario = load_scenario(default_scenario_path())
VehicleModel(scenario.vehicle, scenario.water.density)
sys.stdout.write(merrow.__file__)
"""


@pytest.mark.slow
def test_wheel_installs_and_imports_every_part_outside_the_checkout(tmp_path: Path) -> None:
    wheel_dir = tmp_path / "wheel"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(wheel_dir), str(REPO)],
        check=True,
        capture_output=True,
    )
    (wheel,) = wheel_dir.glob("merrow-*.whl")
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    # Dependencies come from the test environment's site-packages, with its .pth hooks
    # (some wheels, e.g. coal, put their modules on the path that way) except the one
    # of the editable install of this checkout.
    source_site = Path(sysconfig.get_paths()["purelib"])
    target_site = Path(
        subprocess.run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    (target_site / "00_test_dependencies.pth").write_text(f"{source_site}\n")
    for hook in source_site.glob("*.pth"):
        if "merrow" not in hook.name:
            (target_site / hook.name).write_text(hook.read_text())
    subprocess.run(
        [str(python), "-m", "pip", "install", "--no-deps", "--quiet", str(wheel)], check=True, capture_output=True
    )
    result = subprocess.run([str(python), "-c", IMPORT_EVERY_PART], cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert str(env_dir) in result.stdout


def test_version_is_the_package_metadata_one() -> None:
    import tomllib
    from importlib.metadata import version

    import merrow

    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert merrow.__version__ == version("merrow") == declared
