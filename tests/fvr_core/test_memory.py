"""fresh_zeros: the spectra's allocation (zeroed, writable, aligned, released with the array)."""

from __future__ import annotations

import gc
import mmap
import weakref

import numpy as np

from fvr_core._memory import fresh_zeros


def test_zeroed_writable_aligned() -> None:
    a = fresh_zeros((5, 7, 3, 2), np.complex64)
    assert a.shape == (5, 7, 3, 2) and a.dtype == np.complex64 and a.flags.c_contiguous and a.flags.writeable
    assert not np.any(a)
    assert a.ctypes.data % 64 == 0  # SIMD alignment for FFTW and the kernels
    a[...] = 1 + 2j
    assert np.all(a == 1 + 2j)


def test_empty_shape() -> None:
    a = fresh_zeros((0, 4), np.float32)
    assert a.shape == (0, 4) and a.dtype == np.float32


def test_memory_is_released_with_the_array() -> None:
    """The mapping belongs to the array: when the last view goes, the map object goes (and unmaps)."""
    a = fresh_zeros((1 << 20,), np.float32)[::2]
    owner = a
    while getattr(owner, "base", None) is not None:
        owner = owner.base
    owner = owner.obj  # numpy keeps a memoryview of the map
    assert isinstance(owner, mmap.mmap) and len(owner) == 4 << 20
    ref = weakref.ref(owner)
    del a, owner
    gc.collect()
    assert ref() is None
