"""Where the real third-party test data lives: ``../shared/data`` beside the repository, or the
folder ``UWFUSE_SHARED_DATA`` names (for a checkout elsewhere, e.g. a git worktree). It adds
cases to tests that stand without it; the project keeps no copy."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SHARED_DATA = Path(os.environ.get("UWFUSE_SHARED_DATA", ROOT / ".." / "shared" / "data"))


def shared_data_exists(*parts: str) -> bool:
    """Whether ``SHARED_DATA / parts`` is there (for choosing test cases at collection time)."""
    return SHARED_DATA.joinpath(*parts).exists()


def shared_data_path(*parts: str) -> Path:
    """``SHARED_DATA / parts``, or skip the calling test, saying which file is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(
            f"real test data not available: {p} (../shared/data or $UWFUSE_SHARED_DATA "
            "is absent or partial)"
        )
    return p
