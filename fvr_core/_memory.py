"""How much memory the machine has free now, and big zeroed arrays in fresh pages."""

from __future__ import annotations

import math
import mmap
import os

import numpy as np

__all__ = ["available_memory", "fresh_zeros"]


def available_memory() -> int | None:
    """Bytes of memory available now (``MemAvailable`` of /proc/meminfo), or None when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def fresh_zeros(shape: tuple[int, ...], dtype: np.dtype | type) -> np.ndarray:
    """A zero-filled, page-aligned C-ordered array in its own anonymous memory map, without huge pages.

    For the spectra (gigabytes). numpy asks for transparent huge pages for large arrays; where the kernel's
    THP defrag policy is ``madvise`` (a common default) their first touch can stall in memory compaction.
    Here the mapping opts out, then all its pages are faulted in at once, writing (left to the FFT, a first
    read maps the shared zero page and each write faults again). Measured on this machine for 2.5 GB:
    np.zeros + touch 4.0-8.1 s with huge pages, 0.9-1.05 s without; this function's way 0.6 s (once 3.1 s);
    bonsai preprocessing 9.4 s the first time in a process with numpy's allocation against 3.5-4.7 s. The
    slice kernel is as fast without huge pages (55-59 ms per final view). Other platforms get ``np.zeros``.
    """
    dt = np.dtype(dtype)
    count = math.prod(shape)
    nbytes = count * dt.itemsize
    private = getattr(mmap, "MAP_PRIVATE", None)
    anonymous = getattr(mmap, "MAP_ANONYMOUS", None)
    if nbytes == 0 or private is None or anonymous is None:
        return np.zeros(shape, dtype=dt)
    buf = mmap.mmap(-1, nbytes, flags=private | anonymous)
    if hasattr(mmap, "MADV_NOHUGEPAGE"):
        try:
            buf.madvise(mmap.MADV_NOHUGEPAGE)
        except OSError:
            pass  # a kernel without THP: nothing to opt out of
    try:
        buf.madvise(_MADV_POPULATE_WRITE)
    except (OSError, ValueError):  # before Linux 5.14: touch one byte per page
        np.frombuffer(buf, dtype=np.uint8)[::mmap.PAGESIZE] = 0
    return np.frombuffer(buf, dtype=dt, count=count).reshape(shape)


_MADV_POPULATE_WRITE = getattr(mmap, "MADV_POPULATE_WRITE", 23)  # Linux 5.14 (the constant is not in Python 3.11)
