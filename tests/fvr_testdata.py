"""Where the real data lives (``../shared/data`` beside the repository, or $FVR_DATA_DIR)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    return Path(os.environ.get("FVR_DATA_DIR", REPO.parent / "shared" / "data"))


def data_file(rel: str) -> Path:
    """Path of a file under the shared data folder; skips the test with a reason when it is absent."""
    p = data_dir() / rel
    if not p.exists():
        pytest.skip(f"real data not available: {p} is missing (set FVR_DATA_DIR to the shared data folder)")
    return p
