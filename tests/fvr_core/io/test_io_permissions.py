"""A file or folder that may not be read is reported as "permission denied" with the fix, by name, never as a
missing, empty or damaged file.

root reads every file whatever its mode, so the real cases run in a child process as the user ``nobody``
(through ``setpriv``; skipped when the tests do not run as root or setpriv is missing). The monkeypatched
cases run everywhere."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from pydicom.uid import generate_uid
from test_io_dicom import NORMAL, ORIGIN, pixels, write_series, write_slice

from fvr_core.io import VolumeLoadError, VolumePermissionError, list_dicom_series, load_volume

REPO = Path(__file__).resolve().parents[3]
NHDR = "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 5 6\nencoding: raw\ndata file: {}\n"
MHD = "ObjectType = Image\nNDims = 3\nDimSize = 4 5 6\nElementType = MET_UCHAR\nElementDataFile = {}\n"
NOBODY = 65534

_CHILD = r"""
import json, sys, warnings
sys.path.insert(0, sys.argv[1])
from fvr_core.io import load_volume, list_dicom_series
out = {}
for name, path, kind in json.loads(sys.argv[2]):
    try:
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            if kind == "series":
                list_dicom_series(path)
            else:
                load_volume(path)
        out[name] = ["loaded", " | ".join(str(x.message) for x in w)]
    except Exception as exc:
        out[name] = [type(exc).__name__, str(exc), [c.__name__ for c in type(exc).__mro__]]
print(json.dumps(out))
"""


def _can_drop_to_nobody() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("setpriv") is not None


def ramp() -> np.ndarray:
    return (np.arange(120) % 200).astype(np.uint8).reshape((4, 5, 6), order="F")


def _build(root: Path) -> list[tuple[str, str, str]]:
    """The cases: (name, path, 'load' | 'series'); what nobody may not read is chmod 000."""
    cases = []
    # a volume file
    import nibabel as nib

    nib.save(nib.Nifti1Image(ramp(), np.eye(4)), str(root / "v.nii.gz"))
    os.chmod(root / "v.nii.gz", 0)
    cases.append(("nifti", str(root / "v.nii.gz"), "load"))
    # a NIfTI pair whose image file may not be read
    nib.save(nib.Nifti1Pair(ramp(), np.eye(4)), str(root / "p.hdr"))
    os.chmod(root / "p.img", 0)
    cases.append(("nifti_pair", str(root / "p.hdr"), "load"))
    # a detached NRRD header whose data file may not be read
    (root / "d.raw").write_bytes(ramp().tobytes(order="F"))
    os.chmod(root / "d.raw", 0)
    (root / "d.nhdr").write_text(NHDR.format("d.raw"))
    cases.append(("nhdr_data", str(root / "d.nhdr"), "load"))
    # a MetaImage header whose data file may not be read
    (root / "m.raw").write_bytes(ramp().tobytes(order="F"))
    os.chmod(root / "m.raw", 0)
    (root / "m.mhd").write_text(MHD.format("m.raw"))
    cases.append(("mhd_data", str(root / "m.mhd"), "load"))
    # a folder that may not be read, and a file in a folder that may not be searched
    (root / "closed").mkdir()
    np.save(root / "closed" / "v.npy", ramp())
    os.chmod(root / "closed", 0)
    cases.append(("folder", str(root / "closed"), "load"))
    cases.append(("behind_folder", str(root / "closed" / "v.npy"), "load"))
    cases.append(("series_folder", str(root / "closed"), "series"))
    # a DICOM series with a middle slice that may not be read
    write_series(root / "s", n=5)
    os.chmod(root / "s" / "IM0002", 0)
    cases.append(("dicom_slice", str(root / "s"), "load"))
    # a DICOM series with an end slice that may not be read: it is left out, with a warning that says why
    series = generate_uid()
    (root / "e").mkdir()
    for k in range(4):
        write_slice(root / "e" / f"IM{k}", pixels(k), ORIGIN + NORMAL * 2.0 * k, series=series, instance=k + 1)
    os.chmod(root / "e" / "IM3", 0)
    cases.append(("dicom_end_slice", str(root / "e"), "load"))
    # a sub-folder of a series folder that may not be read
    write_series(root / "t", n=3)
    (root / "t" / "more").mkdir()
    os.chmod(root / "t" / "more", 0)
    cases.append(("dicom_subfolder", str(root / "t"), "load"))
    return cases


@pytest.fixture(scope="module")
def as_nobody():
    """The outcome of every case loaded by the user nobody: name -> [class, message, mro] or ['loaded', warnings]."""
    if not _can_drop_to_nobody():
        pytest.skip("needs root and setpriv to test as another user (root reads files whatever their mode)")
    root = Path(tempfile.mkdtemp(prefix="fvr_perm_", dir="/tmp"))
    cache = Path(tempfile.mkdtemp(prefix="fvr_perm_numba_", dir="/tmp"))
    try:
        os.chmod(root, 0o755)
        os.chmod(cache, 0o777)
        cases = _build(root)
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), HOME=str(cache))
        r = subprocess.run(
            [
                "setpriv",
                f"--reuid={NOBODY}",
                f"--regid={NOBODY}",
                "--clear-groups",
                sys.executable,
                "-c",
                _CHILD,
                str(REPO),
                json.dumps(cases),
            ],
            capture_output=True,
            text=True,
            timeout=240,
            env=env,
            check=False,
        )
        if r.returncode != 0 or not r.stdout.strip():
            pytest.fail(f"the child process as nobody failed: {r.stderr[-2000:]}")
        yield json.loads(r.stdout.strip().splitlines()[-1])
    finally:
        for dirpath, dirnames, _filenames in os.walk(root):
            os.chmod(dirpath, 0o755)
            for d in dirnames:
                os.chmod(os.path.join(dirpath, d), 0o755)
        shutil.rmtree(root, ignore_errors=True)
        shutil.rmtree(cache, ignore_errors=True)


def _denied(outcome, *names: str) -> str:
    cls, text, mro = outcome
    assert cls == "VolumePermissionError" and "PermissionError" in mro and "ValueError" in mro, outcome
    assert "permission denied" in text and "chmod" in text and "\n" not in text, text
    for n in names:
        assert n in text, (n, text)
    for wrong in ("does not exist", "damaged", "truncated", "empty"):
        assert wrong not in text, text
    return text


@pytest.mark.timeout(300)
@pytest.mark.parametrize(
    "case,names",
    [
        ("nifti", ["v.nii.gz"]),
        ("nifti_pair", ["p.hdr", "p.img"]),
        ("nhdr_data", ["d.nhdr", "d.raw"]),
        ("mhd_data", ["m.mhd", "m.raw"]),
        ("folder", ["closed", "r-x"]),
        ("series_folder", ["closed"]),
        ("behind_folder", ["v.npy", "a folder above it"]),
    ],
)
def test_unreadable_files_and_folders_say_permission_denied(as_nobody, case, names) -> None:
    _denied(as_nobody[case], *names)


@pytest.mark.timeout(300)
def test_an_unreadable_slice_of_a_series_is_named_with_the_reason(as_nobody) -> None:
    cls, text, _ = as_nobody["dicom_slice"]
    assert cls == "InconsistentSeriesError"
    assert "IM0002 could not be read (permission denied" in text, text


@pytest.mark.timeout(300)
def test_an_unreadable_end_slice_is_left_out_with_a_warning_that_says_why(as_nobody) -> None:
    state, warns = as_nobody["dicom_end_slice"][:2]
    assert state == "loaded"
    assert "IM3 could not be read (permission denied" in warns, warns


@pytest.mark.timeout(300)
def test_an_unreadable_sub_folder_of_a_series_folder_is_named(as_nobody) -> None:
    state, warns = as_nobody["dicom_subfolder"][:2]
    assert state == "loaded"
    assert "more/ (a folder that cannot be read: permission denied)" in warns, warns


# ------------------------------------------------------------------------------- monkeypatched (any user)
def _deny(monkeypatch, *denied: Path) -> None:
    """os.open raises EACCES for the ``denied`` paths, as it does for a user without read permission."""
    real = os.open
    names = {os.fspath(p) for p in denied}

    def fake(path, flags, *a, **k):
        if os.fspath(path) in names:
            raise PermissionError(errno.EACCES, "Permission denied", os.fspath(path))
        return real(path, flags, *a, **k)

    monkeypatch.setattr(os, "open", fake)


@pytest.mark.parametrize("name", ["v.nrrd", "v.npy", "v.nii", "v.dcm", "v_4x5x6_uint8.raw"])
def test_a_file_that_may_not_be_read_says_permission_denied(tmp_path, monkeypatch, name) -> None:
    p = tmp_path / name
    p.write_bytes(b"NRRD0004\n" + bytes(200))
    _deny(monkeypatch, p)
    with pytest.raises(VolumePermissionError, match=r"cannot be read \(permission denied\); give your user read") as e:
        load_volume(p)
    assert isinstance(e.value, PermissionError) and isinstance(e.value, VolumeLoadError)
    assert str(p) in str(e.value)


def test_a_data_file_that_may_not_be_read_is_named(tmp_path, monkeypatch) -> None:
    (tmp_path / "d.raw").write_bytes(ramp().tobytes(order="F"))
    (tmp_path / "d.nhdr").write_text(NHDR.format("d.raw"))
    _deny(monkeypatch, tmp_path / "d.raw")
    with pytest.raises(VolumePermissionError, match=r"^d\.nhdr: data file d\.raw: the file .* \(permission denied\)"):
        load_volume(tmp_path / "d.nhdr")


def test_a_folder_that_may_not_be_read_says_permission_denied(tmp_path, monkeypatch) -> None:
    real = os.scandir

    def fake(path="."):
        if os.fspath(path) == os.fspath(tmp_path):
            raise PermissionError(errno.EACCES, "Permission denied", os.fspath(path))
        return real(path)

    monkeypatch.setattr(os, "scandir", fake)
    with pytest.raises(VolumePermissionError, match=r"the folder .* cannot be read \(permission denied\)"):
        load_volume(tmp_path)
    with pytest.raises(VolumePermissionError, match="permission denied"):
        list_dicom_series(tmp_path)
