"""The commit a run came from, as metrics, benchmark results and resolved configs name it."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from merrow import provenance
from merrow.config import load_mission
from merrow.config.overrides import resolved_yaml
from merrow.launch_configs import LAUNCH_CONFIGS_DIR

ROOT = Path(provenance.__file__).resolve().parent.parent


def test_the_revision_is_the_checkouts_head_and_the_resolved_config_names_it() -> None:
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip(f"{ROOT} is not a git checkout")
    revision = provenance.source_revision()
    assert revision.git_commit == head.stdout.strip()
    assert isinstance(revision.git_dirty, bool)
    config = load_mission(LAUNCH_CONFIGS_DIR / "missions" / "gravity_base_inspection.yaml")
    assert f"commit {head.stdout.strip()[:12]}" in resolved_yaml(config, "0.0").splitlines()[0]


def test_outside_a_checkout_the_revision_is_unknown(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(provenance, "_ROOT", tmp_path)
    provenance.source_revision.cache_clear()
    try:
        revision = provenance.source_revision()
        assert revision.as_dict() == {"git_commit": None, "git_dirty": None}
        assert revision.describe() == "no git commit"
    finally:
        provenance.source_revision.cache_clear()
    assert provenance.SourceRevision("0123456789abcdef", True).describe() == "commit 0123456789ab + local changes"
