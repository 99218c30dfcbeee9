"""Where the shared real test data live (tests skip when they are absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


def data_dir() -> Path | None:
    """``$FVR_DATA_DIR``, else ``<repo>/../shared/data``; None when it does not exist."""
    env = os.environ.get("FVR_DATA_DIR")
    d = Path(env) if env else Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
    d = d.resolve()
    return d if d.is_dir() else None


DATA = data_dir()

needs_data = pytest.mark.skipif(
    DATA is None,
    reason="real test data not found: set FVR_DATA_DIR or put the data in ../shared/data next to the repository",
)


def data(rel: str) -> Path:
    if DATA is None:
        pytest.skip("real test data not found (set FVR_DATA_DIR)")
    return DATA / rel
