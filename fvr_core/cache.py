"""The disk cache of built spectra: a second open of a volume skips preprocessing.

An entry holds everything a :class:`~fvr_core.renderer.FourierRenderer` builds from the data: the scan
(range, histogram, box), the voxels grouped for exact edges, the value basis and the spectra's cells (memory
mapped when loaded, so reopening reads only what the first views touch). Entries live in the user's cache
folder (``platformdirs.user_cache_dir('fvr-viewer')/spectra``; ``$FVR_CACHE_DIR`` replaces it,
``FVR_CACHE=off`` turns the cache off) and are keyed by

* the content hash of the volume's values (xxh3-128 of the array as loaded, so every format, crop,
  downsample and raw layout gives its own key, and a changed file a new one), and
* every parameter that changes the spectra (basis, spectra, floor, oversampling, kernel, storage, band,
  exact edges, band budget) and the cache format's version.

Every file of an entry carries its xxh3 hash in the entry's ``meta.json``; a load verifies all of them (a
4 GiB entry in about 0.4 s) and a damaged, truncated or unreadable entry is deleted and rebuilt, never used.
Entries are written in the background into a private folder that is renamed into place when complete (two
processes building the same volume both succeed; one entry is kept). The cache keeps to a size limit
(``$FVR_CACHE_GB``, default 20) by deleting the least recently used entries. A cache folder that cannot be
written (read-only, full) turns saving off with one warning; the renderer then works from memory.

FFTW's wisdom (its measured plans) is kept beside the entries, so FFT planning is paid once per machine.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import threading
import time
import uuid
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xxhash

__all__ = [
    "SpectraCache",
    "CacheEntry",
    "default_cache",
    "volume_hash",
    "CACHE_VERSION",
    "load_wisdom",
    "save_wisdom",
    "wisdom_saved_if_learned",
]

#: bump when the entries' layout or meaning changes: older entries then miss (and are evicted in time)
#: 2: the SVD basis leaves out nodes within 1e-6 of the floor (a floor just below the data broke it)
CACHE_VERSION = 2
_DEFAULT_LIMIT_GB = 20.0
_CHUNK = 64 << 20  # bytes per write or hash step: the GIL is released inside each


def _root_from_env() -> Path | None:
    if os.environ.get("FVR_CACHE", "").lower() in ("0", "off", "no", "false"):
        return None
    given = os.environ.get("FVR_CACHE_DIR")
    if given:
        return Path(given)
    import platformdirs

    return Path(platformdirs.user_cache_dir("fvr-viewer", appauthor=False)) / "spectra"


def volume_hash(data: np.ndarray) -> str:
    """xxh3-128 of a volume's values (in its memory order, with its dtype and shape): its identity in the cache."""
    h = xxhash.xxh3_128()
    h.update(f"{data.dtype.str}|{data.shape}|{'F' if data.flags.f_contiguous else 'C'}".encode())
    flat = data.reshape(-1, order="F" if data.flags.f_contiguous and not data.flags.c_contiguous else "C")
    if not (flat.flags.c_contiguous or flat.flags.f_contiguous):
        flat = np.ascontiguousarray(flat)
    raw = memoryview(flat).cast("B")  # type: ignore[arg-type]  # ndarray is a buffer
    for a in range(0, raw.nbytes, _CHUNK):
        h.update(raw[a : a + _CHUNK])
    return h.hexdigest()


def _file_hash(path: Path) -> str:
    """xxh3-128 of a file, read into one reused buffer (fresh 64 MiB reads cost as much in page faults as the
    hashing: 2.3 s for a 4 GiB entry against 0.8 s)."""
    h = xxhash.xxh3_128()
    buf = bytearray(8 << 20)
    view = memoryview(buf)
    with open(path, "rb", buffering=0) as fh:
        while True:
            n = fh.readinto(view)
            if not n:
                break
            h.update(view[:n])
    return h.hexdigest()


def _array_hash(a: np.ndarray) -> str:
    h = xxhash.xxh3_128()
    raw = memoryview(np.ascontiguousarray(a)).cast("B")  # type: ignore[arg-type]  # ndarray is a buffer
    for i in range(0, raw.nbytes, _CHUNK):
        h.update(raw[i : i + _CHUNK])
    return h.hexdigest()


@dataclass
class CacheEntry:
    """A loaded entry: ``meta`` (what was stored, as JSON) and ``arrays`` (name -> array; the spectra's cells
    are a read-only memory map)."""

    key: str
    meta: dict
    arrays: dict[str, np.ndarray]


def _writer_alive(partial_name: str) -> bool:
    """Whether the process named in a partial folder (``.KEY.partial-PID-TAG``) still runs on this machine."""
    try:
        pid = int(partial_name.rsplit(".partial-", 1)[1].split("-")[0])
    except (IndexError, ValueError):
        return True  # not ours to judge: left to the one-day rule
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # exists, owned by another user
    return True


class SpectraCache:
    """A folder of cache entries (see the module docstring). ``root=None``: a cache that stores nothing."""

    def __init__(self, root: Path | str | None, limit_bytes: int | None = None) -> None:
        self.root = None if root is None else Path(root)
        if limit_bytes is None:
            try:
                limit_bytes = int(float(os.environ.get("FVR_CACHE_GB", _DEFAULT_LIMIT_GB)) * 2**30)
            except ValueError:
                limit_bytes = int(_DEFAULT_LIMIT_GB * 2**30)
        self.limit_bytes = int(limit_bytes)
        self.writable = self.root is not None
        self._warned = False
        self._writers: list[threading.Thread] = []
        self._lock = threading.Lock()

    # ------------------------------------------------------------------------------------------- keys
    @staticmethod
    def key(content: str, params: dict[str, Any]) -> str:
        """The entry key of a volume's content hash and the build parameters."""
        text = json.dumps({"version": CACHE_VERSION, "content": content, **params}, sort_keys=True, default=str)
        return xxhash.xxh3_128_hexdigest(text.encode())

    def _entry(self, key: str) -> Path:
        assert self.root is not None
        return self.root / key

    # ------------------------------------------------------------------------------------------ loading
    def load(self, key: str) -> CacheEntry | None:
        """The verified entry of ``key``, or None (a miss, or a damaged entry, which is deleted)."""
        if self.root is None:
            return None
        folder = self._entry(key)
        meta_path = folder / "meta.json"
        if not meta_path.is_file():
            return None
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
            if meta.get("version") != CACHE_VERSION or meta.get("key") != key:
                raise ValueError("an entry of another version or key")
            arrays: dict[str, np.ndarray] = {}
            for name, spec in meta["arrays"].items():
                path = folder / spec["file"]
                if path.stat().st_size != spec["nbytes"]:
                    raise ValueError(f"{spec['file']} has {path.stat().st_size} bytes, not {spec['nbytes']}")
                if _file_hash(path) != spec["xxh3"]:
                    raise ValueError(f"{spec['file']} does not match its hash")
                shape = tuple(spec["shape"])
                if spec["nbytes"] == 0:
                    arrays[name] = np.zeros(shape, spec["dtype"])
                elif spec.get("map"):
                    arrays[name] = np.memmap(path, dtype=spec["dtype"], mode="r", shape=shape)
                else:
                    arrays[name] = np.fromfile(path, dtype=spec["dtype"]).reshape(shape)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            self._discard(folder, f"the cached spectra in {folder} were unreadable or damaged ({exc}); rebuilding")
            return None
        try:
            os.utime(meta_path)  # least recently used: the last load counts
        except OSError:
            pass
        return CacheEntry(key, meta, arrays)

    def _discard(self, folder: Path, message: str) -> None:
        warnings.warn(message, RuntimeWarning, stacklevel=3)
        shutil.rmtree(folder, ignore_errors=True)

    # ------------------------------------------------------------------------------------------- saving
    def save(
        self, key: str, meta: dict, arrays: dict[str, np.ndarray], mapped: tuple[str, ...] = (), background: bool = True
    ) -> threading.Thread | None:
        """Write an entry (in a background thread unless ``background`` is False); returns the thread.

        ``mapped``: arrays loaded later as memory maps (the big ones). Failures to write turn saving off
        with one warning; nothing half written is ever visible under the entry's name.
        """
        if self.root is None or not self.writable:
            return None
        total = sum(int(a.nbytes) for a in arrays.values())
        if total > self.limit_bytes:
            return None  # larger than the whole cache: not worth evicting everything for

        def work() -> None:
            try:
                self._write(key, meta, arrays, mapped, total)
            except OSError as exc:
                self._give_up(exc)

        if not background:
            work()
            return None
        # not a daemon: a process that exits right after a build (``fvr render``, a script) finishes the entry
        # first; a daemon writer was killed at exit, leaving a partial folder and no entry
        thread = threading.Thread(target=work, name="fvr-cache-writer", daemon=False)
        with self._lock:
            self._writers = [t for t in self._writers if t.is_alive()] + [thread]
        thread.start()
        return thread

    def wait(self, timeout: float | None = None) -> None:
        """Wait for the background writers (benchmarks and tests)."""
        with self._lock:
            writers = list(self._writers)
        for t in writers:
            t.join(timeout)

    def _give_up(self, exc: OSError) -> None:
        self.writable = False
        if not self._warned:
            self._warned = True
            reason = exc.strerror or str(exc)
            warnings.warn(
                f"cannot write the spectra cache in {self.root} ({reason}); working from memory "
                f"(set FVR_CACHE_DIR to a writable folder, or FVR_CACHE=off)",
                RuntimeWarning,
                stacklevel=2,
            )

    def _write(self, key: str, meta: dict, arrays: dict[str, np.ndarray], mapped: tuple[str, ...], total: int) -> None:
        assert self.root is not None
        self.root.mkdir(parents=True, exist_ok=True)
        final = self._entry(key)
        if (final / "meta.json").is_file():
            return  # another process (or an earlier open) wrote it
        self._evict(total)
        tmp = self.root / f".{key}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        try:
            specs = {}
            for name, a in arrays.items():
                fname = f"{name}.bin"
                flat = np.ascontiguousarray(a).reshape(-1)
                raw = memoryview(flat).cast("B") if flat.nbytes else memoryview(b"")  # type: ignore[arg-type]
                h = xxhash.xxh3_128()
                with open(tmp / fname, "wb") as fh:
                    for i in range(0, raw.nbytes, _CHUNK):
                        block = raw[i : i + _CHUNK]
                        fh.write(block)
                        h.update(block)
                specs[name] = {
                    "file": fname,
                    "dtype": a.dtype.str,
                    "shape": list(a.shape),
                    "nbytes": int(a.nbytes),
                    "xxh3": h.hexdigest(),
                    "map": name in mapped,
                }
            doc = {"version": CACHE_VERSION, "key": key, "created": time.time(), "arrays": specs, **meta}
            (tmp / "meta.json").write_text(json.dumps(doc, sort_keys=True, default=str), encoding="utf-8")
            try:
                os.rename(tmp, final)
            except OSError:
                if (final / "meta.json").is_file():
                    shutil.rmtree(tmp, ignore_errors=True)  # written meanwhile by another process
                    return
                raise
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    # ----------------------------------------------------------------------------------------- eviction
    def entries(self) -> list[tuple[float, int, Path]]:
        """(last used, bytes, folder) of every complete entry, least recently used first."""
        if self.root is None or not self.root.is_dir():
            return []
        out = []
        for folder in self.root.iterdir():
            meta = folder / "meta.json"
            if folder.name.startswith(".") or not meta.is_file():
                continue
            try:
                size = sum(f.stat().st_size for f in folder.iterdir())
                out.append((meta.stat().st_mtime, size, folder))
            except OSError:
                continue
        return sorted(out)

    def _evict(self, incoming: int) -> None:
        """Delete least recently used entries until ``incoming`` more bytes fit the limit; also the partial
        folders of writers that are gone (older than a day, or than ten minutes when no process of this machine
        has the writer's pid: the folder may be on a disk that other machines share)."""
        assert self.root is not None
        now = time.time()
        for folder in self.root.glob(".*.partial-*"):
            try:
                age = now - folder.stat().st_mtime
                if age > 86400 or (age > 600 and not _writer_alive(folder.name)):
                    shutil.rmtree(folder, ignore_errors=True)
            except OSError:
                pass
        items = self.entries()
        used = sum(size for _, size, _ in items)
        for _, size, folder in items:
            if used + incoming <= self.limit_bytes:
                break
            shutil.rmtree(folder, ignore_errors=True)
            used -= size

    def size(self) -> int:
        return sum(size for _, size, _ in self.entries())


_default: SpectraCache | None = None
_default_lock = threading.Lock()


def default_cache() -> SpectraCache:
    """The process's cache in the user cache folder (a cache that stores nothing when turned off)."""
    global _default
    with _default_lock:
        if _default is None:
            _default = SpectraCache(_root_from_env())
        return _default


# ------------------------------------------------------------------------------------------ FFTW wisdom
_wisdom_loaded = False
_wisdom_lock = threading.Lock()


def _wisdom_path() -> Path | None:
    root = _root_from_env()
    return None if root is None else root.parent / f"fftw-wisdom-v{CACHE_VERSION}.bin"


def load_wisdom() -> None:
    """Import FFTW's saved wisdom once per process (missing or unreadable wisdom is ignored)."""
    global _wisdom_loaded
    with _wisdom_lock:
        if _wisdom_loaded:
            return
        _wisdom_loaded = True
        path = _wisdom_path()
        if path is None or not path.is_file():
            return
        try:
            import pyfftw

            parts = json.loads(path.read_text(encoding="ascii"))
            pyfftw.import_wisdom(tuple(bytes.fromhex(p) for p in parts))
        except (OSError, ValueError, TypeError):
            pass


@contextlib.contextmanager
def wisdom_saved_if_learned(threshold_s: float = 0.02) -> Iterator[None]:
    """Save FFTW's wisdom after the planning in the block, when it took long enough to have measured a plan.

    A plan FFTW finds in its wisdom takes well under a millisecond; one measured anew takes tens of ms or more.
    Exporting the wisdom holds the GIL for 15-20 ms (it grows with every size measured), which the viewer's GUI
    thread would wait out while a rebuild plans sizes it already knows."""
    t0 = time.perf_counter()
    yield
    if time.perf_counter() - t0 >= threshold_s:
        save_wisdom()


def save_wisdom() -> None:
    """Save FFTW's wisdom (atomically; failures are ignored: it only saves planning time)."""
    path = _wisdom_path()
    if path is None:
        return
    try:
        import pyfftw

        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}")
        tmp.write_text(json.dumps([p.hex() for p in pyfftw.export_wisdom()]), encoding="ascii")
        os.replace(tmp, path)
    except (OSError, ValueError):
        pass
