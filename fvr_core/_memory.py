"""How much memory this process may use, and big zeroed arrays that cost nothing until written."""

from __future__ import annotations

import math
import mmap
import os
import resource

import numpy as np

__all__ = ["available_memory", "total_memory", "fresh_zeros", "out_of_memory_message"]


def _meminfo(key: str) -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _read_int(path: str) -> int | None:
    try:
        with open(path, encoding="ascii") as fh:
            text = fh.read().strip()
    except OSError:
        return None
    if not text or text == "max":
        return None
    try:
        value = int(text)
    except ValueError:
        return None
    return value if 0 < value < (1 << 60) else None  # cgroup v1 writes a huge number for "no limit"


def _cgroup_room() -> tuple[int | None, int | None]:
    """(limit, limit - usage) of this process's memory cgroup (v2, else v1), each None when unlimited."""
    rel = ""
    try:
        with open("/proc/self/cgroup", encoding="ascii") as fh:
            for line in fh:
                parts = line.strip().split(":", 2)
                if len(parts) == 3 and (parts[0] == "0" or "memory" in parts[1].split(",")):
                    rel = parts[2]
                    if parts[0] == "0":
                        break
    except OSError:
        return None, None
    for root, limit_name, usage_name in (
        ("/sys/fs/cgroup", "memory.max", "memory.current"),
        ("/sys/fs/cgroup/memory", "memory.limit_in_bytes", "memory.usage_in_bytes"),
    ):
        base = os.path.join(root, rel.lstrip("/"))
        limit = _read_int(os.path.join(base, limit_name))
        if limit is None:
            continue
        usage = _read_int(os.path.join(base, usage_name)) or 0
        return limit, max(0, limit - usage)
    return None, None


def _address_space_room() -> int | None:
    """Bytes of address space left under RLIMIT_AS (None when unlimited)."""
    try:
        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ValueError, OSError, AttributeError):
        return None
    if soft in (resource.RLIM_INFINITY, -1) or soft <= 0:
        return None
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return max(0, soft - int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    return soft


def available_memory() -> int | None:
    """Bytes this process can still allocate now: the machine's ``MemAvailable``, its memory cgroup's room
    (v2 or v1) and its address-space limit (RLIMIT_AS), whichever is least; None when unknown."""
    figures = [_meminfo("MemAvailable"), _cgroup_room()[1], _address_space_room()]
    if figures[0] is None:
        try:
            figures[0] = int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            pass
    known = [f for f in figures if f is not None]
    return min(known) if known else None


def out_of_memory_message(what: str = "rendering") -> str:
    """A one-line message for an allocation that failed while ``what``, naming the limit that was hit and
    what to change (the bare "[Errno 12] Cannot allocate memory" names neither)."""
    limits = []
    soft = None
    try:
        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    except (ValueError, OSError, AttributeError):
        pass
    if soft not in (None, resource.RLIM_INFINITY, -1) and soft > 0:
        limits.append(f"the address-space limit (ulimit -v) of {soft / 2**30:.2f} GiB")
    cg = _cgroup_room()[0]
    if cg is not None:
        limits.append(f"the memory cgroup's limit of {cg / 2**30:.2f} GiB")
    free = _meminfo("MemAvailable")
    if free is not None:
        limits.append(f"{free / 2**30:.1f} GiB of free memory")
    where = f" (this process has {', '.join(limits)})" if limits else ""
    return (
        f"out of memory while {what}{where}; use a smaller volume (--downsample 2, a crop), fewer spectra "
        "(--terms) or a smaller image (--size), or raise the limit"
    )


def total_memory() -> int | None:
    """The machine's physical memory (``MemTotal``), or its memory cgroup's limit when that is smaller."""
    figures = [_meminfo("MemTotal"), _cgroup_room()[0]]
    known = [f for f in figures if f is not None]
    return min(known) if known else None


def fresh_zeros(shape: tuple[int, ...], dtype: np.dtype | type) -> np.ndarray:
    """A zero-filled, page-aligned C-ordered array in its own anonymous memory map.

    For the spectra (gigabytes): no page is touched here, so this returns at once and holds the GIL for no
    time (a populating ``madvise`` held it for seconds: the viewer froze while a CT's spectra were allocated);
    pages are mapped, zeroed by the kernel, where the builders first write them, in compiled code that has
    released the GIL. The map opts out of transparent huge pages: measured here, 4 GiB first written in
    0.9 s with 4 KiB pages, 1.2-3.9 s with huge pages (their zeroing and compaction), and the slice kernel is
    no faster with them. Other platforms get ``np.zeros``.
    """
    dt = np.dtype(dtype)
    count = math.prod(shape)
    nbytes = count * dt.itemsize
    private = getattr(mmap, "MAP_PRIVATE", None)
    anonymous = getattr(mmap, "MAP_ANONYMOUS", None)
    if nbytes == 0 or private is None or anonymous is None:
        return np.zeros(shape, dtype=dt)
    buf = mmap.mmap(-1, nbytes, flags=private | anonymous)
    advice = getattr(mmap, "MADV_NOHUGEPAGE", None)
    if advice is not None:
        try:
            buf.madvise(advice)
        except OSError:
            pass  # a kernel without transparent huge pages: nothing to opt out of
    return np.frombuffer(buf, dtype=dt, count=count).reshape(shape)
