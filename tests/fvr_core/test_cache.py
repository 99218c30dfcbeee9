"""The disk cache of built spectra (fvr_core.cache): hits, misses, damage, eviction, unwritable folders.

Real files throughout: volumes are written as NRRD and read back with the project's loader, entries are
real folders on disk, and every renderer below builds (or loads) real spectra.
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

import nrrd
import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume
from fvr_core.cache import SpectraCache, volume_hash
from fvr_core.io import load_volume


def _blob(seed: int = 0, shape=(30, 26, 22)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    ii, jj, kk = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape), indexing="ij")
    data = 300.0 * np.exp(-((ii - 0.2) ** 2 + (jj + 0.1) ** 2 + kk**2) / 0.1) + rng.normal(0, 3, shape)
    return np.clip(np.round(data), 0, None).astype(np.int16)


def _write(path: Path, data: np.ndarray) -> Path:
    nrrd.write(
        str(path),
        np.asfortranarray(data),
        {
            "space": "left-posterior-superior",
            "space directions": np.diag([1.0, 1.1, 0.9]).tolist(),
            "encoding": "raw",
            "kinds": ["domain"] * 3,
        },
        index_order="F",
    )
    return path


def _open(path: Path, cache: SpectraCache, **kw) -> FourierRenderer:
    r = FourierRenderer(load_volume(path), image_size=32, cache=cache, **kw)
    cache.wait()
    return r


def _image(r: FourierRenderer, tau: float = 60.0) -> np.ndarray:
    return r.render(np.eye(3), TransferFunction.threshold(tau)).image


def test_a_second_open_of_the_same_file_comes_from_the_cache_and_renders_the_same(tmp_path):
    path = _write(tmp_path / "vol.nrrd", _blob())
    cache = SpectraCache(tmp_path / "cache")
    first = _open(path, cache)
    assert not first.from_cache and len(cache.entries()) == 1
    again = _open(path, cache)
    assert again.from_cache
    for tau in (20.0, 60.0, 150.0):
        np.testing.assert_array_equal(_image(again, tau), _image(first, tau))
    tf = TransferFunction.threshold(60.0)
    first.refine(tf)
    again.refine(tf)  # the restored box and layout give the same exact spectrum
    np.testing.assert_allclose(_image(again), _image(first), rtol=0, atol=1e-6 * np.abs(_image(first)).max())


def test_a_changed_file_or_parameter_misses(tmp_path):
    data = _blob()
    path = _write(tmp_path / "vol.nrrd", data)
    cache = SpectraCache(tmp_path / "cache")
    _open(path, cache)
    changed = data.copy()
    changed[10, 10, 10] += 1  # one voxel
    _write(path, changed)
    assert not _open(path, cache).from_cache
    assert not _open(path, cache, n_spectra=5).from_cache  # another parameter
    assert not _open(path, cache, floor=-5.0).from_cache
    assert _open(path, cache).from_cache
    assert len(cache.entries()) == 4  # the first file, the changed one, two other parameter sets


@pytest.mark.parametrize("damage", ["flip a byte", "truncate", "drop meta"])
def test_a_damaged_entry_is_detected_deleted_and_rebuilt(tmp_path, damage):
    path = _write(tmp_path / "vol.nrrd", _blob())
    cache = SpectraCache(tmp_path / "cache")
    reference = _image(_open(path, cache))
    ((_, _, folder),) = cache.entries()
    cells = folder / "cells.bin"
    if damage == "flip a byte":
        raw = bytearray(cells.read_bytes())
        raw[len(raw) // 2] ^= 0x40
        cells.write_bytes(bytes(raw))
    elif damage == "truncate":
        with open(cells, "r+b") as fh:
            fh.truncate(cells.stat().st_size - 8)
    else:
        (folder / "meta.json").write_text("{not json", encoding="utf-8")
    with pytest.warns(RuntimeWarning, match="damaged; rebuilding|unreadable or damaged"):
        rebuilt = _open(path, cache)
    assert not rebuilt.from_cache
    np.testing.assert_array_equal(_image(rebuilt), reference)  # the rebuild, not the damaged values
    assert _open(path, cache).from_cache  # and it was written again


def test_least_recently_used_entries_are_evicted_at_the_size_limit(tmp_path):
    paths = [_write(tmp_path / f"v{i}.nrrd", _blob(i)) for i in range(3)]
    probe = SpectraCache(tmp_path / "probe")
    _open(paths[0], probe)
    one = probe.size()
    cache = SpectraCache(tmp_path / "cache", limit_bytes=int(2.5 * one))  # room for two entries
    _open(paths[0], cache)
    os.utime(cache.entries()[0][2] / "meta.json", (1e9, 1e9))  # make the order unambiguous
    _open(paths[1], cache)
    assert _open(paths[0], cache).from_cache  # a load counts as a use: v1 is now the least recent
    _open(paths[2], cache)
    assert len(cache.entries()) == 2 and cache.size() <= cache.limit_bytes
    assert _open(paths[0], cache).from_cache
    assert _open(paths[2], cache).from_cache
    assert not _open(paths[1], cache).from_cache  # evicted


def test_an_unwritable_cache_folder_falls_back_to_memory_with_one_warning(tmp_path):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the cache folder would be")
    cache = SpectraCache(blocker / "spectra")
    a = _write(tmp_path / "a.nrrd", _blob(0))
    b = _write(tmp_path / "b.nrrd", _blob(1))
    with pytest.warns(RuntimeWarning, match="cannot write the spectra cache") as seen:
        r = _open(a, cache)
        _open(b, cache)
    assert len([w for w in seen if "spectra cache" in str(w.message)]) == 1
    assert not cache.writable and not r.from_cache
    assert np.isfinite(_image(r)).all() and _image(r).max() > 0  # works from memory
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not _open(a, cache).from_cache  # no entry, no second warning


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores folder permissions")
def test_a_read_only_cache_folder_falls_back_to_memory(tmp_path):
    root = tmp_path / "ro"
    root.mkdir()
    root.chmod(0o500)
    try:
        cache = SpectraCache(root)
        with pytest.warns(RuntimeWarning, match="cannot write the spectra cache"):
            r = _open(_write(tmp_path / "a.nrrd", _blob()), cache)
        assert not r.from_cache and _image(r).max() > 0
    finally:
        root.chmod(0o700)


def test_the_content_hash_follows_values_dtype_and_layout():
    data = _blob()
    h = volume_hash(data)
    assert volume_hash(data.copy()) == h
    assert volume_hash(data.astype(np.int32)) != h
    assert volume_hash(np.asfortranarray(data)) != h  # another memory order is another array to the renderer
    other = data.copy()
    other.flat[-1] += 1
    assert volume_hash(other) != h


def test_a_cached_volume_is_the_same_volume_as_built(tmp_path):
    """Restoring keeps everything a renderer derives from the data (a spot check of the scan and basis)."""
    path = _write(tmp_path / "vol.nrrd", _blob())
    cache = SpectraCache(tmp_path / "cache")
    first, again = _open(path, cache), _open(path, cache)
    assert again.from_cache
    assert again.value_range == first.value_range and again.floor == first.floor
    assert again.box_shape == first.box_shape and again.padded_shape == first.padded_shape
    np.testing.assert_array_equal(again.hist, first.hist)
    tf = TransferFunction.threshold(80.0)
    np.testing.assert_allclose(again.coefficients(tf), first.coefficients(tf), rtol=1e-12, atol=1e-12)
    assert again.kept_fraction(tf) == pytest.approx(first.kept_fraction(tf))
    assert isinstance(again.volume, Volume)


_BUILD_AND_EXIT = r"""
import sys
import numpy as np
from fvr_core import FourierRenderer, Volume
from fvr_core.cache import SpectraCache
ii, jj, kk = np.meshgrid(*(np.linspace(-1, 1, 96),) * 3, indexing="ij")
data = np.round(1000.0 * np.exp(-(ii**2 + 2 * jj**2 + 3 * kk**2) / 0.2)).astype(np.int16)
FourierRenderer(Volume(data, spacing=(1.0, 1.0, 1.0)), image_size=32, cache=SpectraCache(sys.argv[1]))
"""  # and exits at once, while the entry is still being written in the background


def test_a_process_that_exits_right_after_a_build_leaves_a_complete_entry(tmp_path):
    import subprocess
    import sys

    root = tmp_path / "cache"
    subprocess.run([sys.executable, "-c", _BUILD_AND_EXIT, str(root)], check=True, timeout=600)
    cache = SpectraCache(root)
    assert len(cache.entries()) == 1, "the writer was cut off at exit"
    assert not list(root.glob(".*.partial-*")), "a partial folder was left behind"
    entry = cache.load(cache.entries()[0][2].name)
    assert entry is not None  # and it verifies


def test_partial_folders_of_writers_that_are_gone_are_removed(tmp_path):
    import subprocess
    import sys

    root = tmp_path / "cache"
    root.mkdir()
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(gone.stdout)
    old = time.time() - 3600
    dead_old = root / f".abc.partial-{dead_pid}-0000aaaa"
    dead_new = root / f".abd.partial-{dead_pid}-0000bbbb"  # may be a writer on another machine: wait
    alive_old = root / f".abe.partial-{os.getpid()}-0000cccc"
    for folder in (dead_old, dead_new, alive_old):
        folder.mkdir()
        (folder / "spectra.bin").write_bytes(b"x" * 100)
    for folder in (dead_old, alive_old):
        os.utime(folder, (old, old))
    _open(_write(tmp_path / "v.nrrd", _blob()), SpectraCache(root))  # a save cleans up first
    assert not dead_old.exists()
    assert dead_new.exists() and alive_old.exists()


def test_wisdom_is_saved_only_after_planning_that_measured(tmp_path, monkeypatch) -> None:
    """FFTW's wisdom is written after a real measurement (a new size), not after plans found in it: exporting
    holds the GIL for 15-20 ms, which a rebuild's re-planning of known sizes made the GUI thread wait out."""
    import pyfftw

    from fvr_core.cache import CACHE_VERSION, wisdom_saved_if_learned

    monkeypatch.setenv("FVR_CACHE_DIR", str(tmp_path / "spectra"))
    wisdom = tmp_path / f"fftw-wisdom-v{CACHE_VERSION}.bin"
    shape = (3, 97, 103)  # odd sizes no other test plans: FFTW measures them here
    buf = pyfftw.empty_aligned(shape, dtype=np.complex64)
    with wisdom_saved_if_learned(threshold_s=0.0):
        pyfftw.FFTW(buf, buf, axes=(1, 2), flags=("FFTW_MEASURE",))
    assert wisdom.is_file()
    wisdom.unlink()
    with wisdom_saved_if_learned():  # now found in the wisdom: well under the 20 ms threshold
        pyfftw.FFTW(buf, buf, axes=(1, 2), flags=("FFTW_MEASURE",))
    assert not wisdom.exists()
