"""The installer's warm-up compiles every cached numba kernel of the engine (fvr_core.warmup)."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest
from numba.core.registry import CPUDispatcher

from fvr_core.warmup import warm_kernels

pytestmark = pytest.mark.slow  # seconds when the installer has run it (the kernels load from the cache)

#: kernels the viewer's paths never call (VoxelBuckets counts its bins itself only when given no counts)
NOT_WARMED = {"count_bins", "weighted_sum"}  # weighted_sum: the complex64 sum the packed one replaced (tests)


def test_the_warm_up_compiles_every_cached_kernel() -> None:
    """After the warm-up every kernel with ``cache=True`` has its machine code on disk (numba's index file),
    compiled by this process or loaded from an earlier one's."""
    said: list[str] = []
    assert warm_kernels(said.append) > 0 and said
    cold = []
    for name in ("_kernels", "_spectra_kernels", "_depth_kernels", "_scan", "_es"):
        module = importlib.import_module(f"fvr_core.{name}")
        for attr, obj in vars(module).items():
            if not isinstance(obj, CPUDispatcher) or obj.__module__ != module.__name__ or attr in NOT_WARMED:
                continue
            cache = obj._cache
            if type(cache).__name__ == "NullCache":  # no cache=True (inlined helpers)
                continue
            if not (obj.signatures or Path(cache._cache_file._index_path).exists()):
                cold.append(f"{name}.{attr}")
    assert cold == [], f"not compiled by fvr_core.warmup: {cold} (add their paths to warm_kernels)"
