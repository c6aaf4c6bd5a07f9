"""Which source a run came from: the git commit of the merrow checkout, for results kept beside their figures."""

from __future__ import annotations

import functools
import subprocess
from dataclasses import asdict, dataclass
from pathlib import Path

__all__ = ["SourceRevision", "source_revision"]

_ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class SourceRevision:
    """The commit a run came from.

    Attributes:
        git_commit: The checkout's HEAD (None outside a git checkout, e.g. an installed wheel).
        git_dirty: Tracked files differ from it (None when unknown).
    """

    git_commit: str | None
    git_dirty: bool | None

    def as_dict(self) -> dict[str, str | bool | None]:
        """The revision as JSON-ready fields."""
        return asdict(self)

    def describe(self) -> str:
        """``commit 1a2b3c4d5e6f`` (``+ local changes`` when dirty), or ``no git commit``."""
        if self.git_commit is None:
            return "no git commit"
        return f"commit {self.git_commit[:12]}" + (" + local changes" if self.git_dirty else "")


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(_ROOT), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@functools.cache
def source_revision() -> SourceRevision:
    """The commit merrow runs from (asked of git once per process)."""
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return SourceRevision(commit, None if status is None else bool(status))
