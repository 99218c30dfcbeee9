"""Fuzz driver for ``fvr_core.io.load_volume`` (Hypothesis).

It generates NRRD headers with random fields, sizes, encodings, skips and garbage; headerless raw files with
random parameters (shape, dtype, offset against the file size) and raw names to guess from; truncated or
corrupted copies of small valid NRRD, NIfTI, MetaImage, NumPy and DICOM files; and hostile paths: named pipes
(FIFOs), sockets and devices as the file, its data file or an entry of a scanned folder, files and folders that
may not be read, empty and blank paths. Each input is written to a fresh temporary folder and loaded, with a
time limit (a load that blocks is a bug). The only acceptable outcomes are a ``Volume`` or a
``VolumeLoadError`` (of any subclass), a ValueError for an empty path, and for the hostile paths the error
class that names the problem (NotARegularFileError, VolumePermissionError); anything else (another exception,
a warning raised from fvr_core other than VolumeLoadWarning, a Volume that breaks its invariants, a load that
blocks) is a bug and the offending input is printed.

Usage::

    python benchmarks/fuzz_loaders.py --minutes 10

``tests/fvr_core/io/test_fuzz.py`` runs a short bounded version under pytest.
"""

from __future__ import annotations

import argparse
import bz2
import errno
import gzip
import io
import os
import shutil
import signal
import socket
import sys
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fvr_core.io import (  # noqa: E402  # noqa: E402,F401
    RawParams,
    VolumeLoadError,
    VolumeLoadWarning,
    load_volume,
)
from fvr_core.volume import Volume  # noqa: E402

FVR_DIR = str(ROOT / "fvr_core")
MAX_BYTES = 64 << 20  # keep the fuzz's memory use small
CASE_SECONDS = 60  # a load that takes longer is taken to block (a FIFO opened, an endless read)
ADDRESS_SPACE = 6 << 30  # the driver's address-space limit: a runaway allocation raises MemoryError, not an OOM kill


def limit_memory(nbytes: int = ADDRESS_SPACE) -> None:
    """Cap this process's address space (Linux), so that a loader bug cannot take the machine's memory."""
    try:
        import resource

        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        if hard == resource.RLIM_INFINITY or hard > nbytes:
            resource.setrlimit(resource.RLIMIT_AS, (nbytes, hard))
    except (ImportError, ValueError, OSError):
        pass


class LoaderBug(AssertionError):
    """An outcome other than a Volume or a VolumeLoadError."""


@dataclass
class Case:
    """One input: files to write (relative path -> bytes), what to load and with which arguments."""

    kind: str
    files: dict[str, bytes]
    target: str
    kwargs: dict = field(default_factory=dict)
    note: str = ""
    #: relative path -> 'fifo', 'socket' (made instead of a file) or 'noread' (a file or folder that may not be read)
    special: dict[str, str] = field(default_factory=dict)
    #: error class names (or 'volume') the load must end in; empty: any VolumeLoadError or a Volume
    expect: tuple[str, ...] = ()
    #: text a VolumeLoadWarning must hold when the load gives a Volume (a skipped entry named)
    expect_warning: str = ""

    def describe(self) -> str:
        lines = [f"kind={self.kind} target={self.target!r} kwargs={self.kwargs!r} {self.note}"]
        if self.special:
            lines.append(f"  special: {self.special!r} expect: {self.expect!r} {self.expect_warning!r}")
        for name, blob in self.files.items():
            if name.endswith((".nrrd", ".nhdr")):
                head = blob.split(b"\n\n", 1)[0][:1500]
                lines.append(
                    f"  {name} ({len(blob)} bytes), header:\n    " + head.decode("latin-1").replace("\n", "\n    ")
                )
            else:
                lines.append(f"  {name}: {len(blob)} bytes, starts {blob[:48]!r}")
        return "\n".join(lines)


# ------------------------------------------------------------------------------------------------ seeds
_SEEDS: dict[str, tuple[dict[str, bytes], str]] | None = None


def _ramp(shape=(6, 5, 4), dtype=np.int16) -> np.ndarray:
    return (np.arange(np.prod(shape)).reshape(shape) * 37 % 251 - 40).astype(dtype)


def seeds() -> dict[str, tuple[dict[str, bytes], str]]:
    """Small valid files of every format, as bytes: name -> (files, target)."""
    global _SEEDS
    if _SEEDS is not None:
        return _SEEDS
    import nibabel as nib
    import SimpleITK as sitk
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian

    out: dict[str, tuple[dict[str, bytes], str]] = {}
    a = _ramp()
    raw = a.astype("<i2").tobytes(order="F")
    hdr = (
        b"NRRD0004\ntype: short\ndimension: 3\nsizes: 6 5 4\nendian: little\nspace: left-posterior-superior\n"
        b"space directions: (1,0,0) (0,1,0) (0,0,2)\nspace origin: (1,2,3)\n"
    )
    out["nrrd_raw"] = ({"v.nrrd": hdr + b"encoding: raw\n\n" + raw}, "v.nrrd")
    out["nrrd_gz"] = ({"v.nrrd": hdr + b"encoding: gzip\n\n" + gzip.compress(raw, mtime=0)}, "v.nrrd")
    out["nrrd_bz2"] = ({"v.nrrd": hdr + b"encoding: bzip2\n\n" + bz2.compress(raw)}, "v.nrrd")
    out["nrrd_ascii"] = (
        {"v.nrrd": hdr + b"encoding: ascii\n\n" + " ".join(map(str, a.flatten("F"))).encode()},
        "v.nrrd",
    )
    out["nhdr"] = ({"v.nhdr": hdr + b"encoding: raw\ndata file: v.raw\n", "v.raw": raw}, "v.nhdr")
    out["raw_named"] = ({"ct_6x5x4_int16.raw": raw}, "ct_6x5x4_int16.raw")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for suffix in (".nii", ".nii.gz"):
            aff = np.array([[0.9, -0.3, 0, 1], [0.3, 0.9, 0, 2], [0, 0, 2, 3], [0, 0, 0, 1.0]])
            nib.save(nib.Nifti1Image(a, aff), d / f"v{suffix}")
            blob = bytearray((d / f"v{suffix}").read_bytes())
            if suffix.endswith(".gz"):
                blob[4:8] = b"\0\0\0\0"  # gzip mtime: the same bytes in every run
            out["nifti" + suffix] = ({f"v{suffix}": bytes(blob)}, f"v{suffix}")
        img = sitk.GetImageFromArray(a.transpose(2, 1, 0))
        img.SetSpacing((0.5, 0.5, 2.0))
        sitk.WriteImage(img, str(d / "v.mha"))
        out["mha"] = ({"v.mha": (d / "v.mha").read_bytes()}, "v.mha")
        sitk.WriteImage(img, str(d / "w.mhd"))
        out["mhd"] = ({"w.mhd": (d / "w.mhd").read_bytes(), "w.raw": (d / "w.raw").read_bytes()}, "w.mhd")
        buf = io.BytesIO()
        np.save(buf, a)
        out["npy"] = ({"v.npy": buf.getvalue()}, "v.npy")
        buf = io.BytesIO()
        np.savez_compressed(buf, a)
        out["npz"] = ({"v.npz": buf.getvalue()}, "v.npz")
        files = {}
        uid = "1.2.826.0.1.3680043.9.7777.1"  # fixed UIDs: the seeds are the same bytes in every run
        for k in range(3):
            meta = FileMetaDataset()
            meta.MediaStorageSOPClassUID = CTImageStorage
            meta.MediaStorageSOPInstanceUID = f"{uid}.{k + 1}"
            meta.TransferSyntaxUID = ExplicitVRLittleEndian
            ds = Dataset()
            ds.file_meta = meta
            ds.SOPClassUID = CTImageStorage
            ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
            ds.Modality = "CT"
            ds.SeriesInstanceUID = uid
            ds.Rows, ds.Columns = 5, 6
            ds.SamplesPerPixel = 1
            ds.PhotometricInterpretation = "MONOCHROME2"
            ds.BitsAllocated = ds.BitsStored = 16
            ds.HighBit = 15
            ds.PixelRepresentation = 1
            ds.ImagePositionPatient = [0, 0, 2.5 * k]
            ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
            ds.PixelSpacing = [0.5, 0.5]
            ds.RescaleSlope, ds.RescaleIntercept = 1, -1024
            ds.PixelData = a[:, :, k].T.astype("<i2").tobytes()
            p = d / f"im{k}.dcm"
            ds.save_as(p, enforce_file_format=True)
            files[f"dcm/im{k}.dcm"] = p.read_bytes()
        out["dicom"] = (files, "dcm")
    _SEEDS = out
    return out


# ------------------------------------------------------------------------------------------- strategies
NRRD_TYPES = [
    "uchar",
    "signed char",
    "short",
    "ushort",
    "int",
    "uint",
    "float",
    "double",
    "int64",
    "uint8",
    "block",
    "quaternion",
    "",
]
NRRD_ENCODINGS = ["raw", "gzip", "gz", "bzip2", "bz2", "ascii", "text", "txt", "hex", "zrl", "lzma", ""]
SPACES = [
    "left-posterior-superior",
    "right-anterior-superior",
    "LAS",
    "RAST",
    "scanner-xyz",
    "3D-left-handed",
    "martian",
    "",
]
SPACE_UNITS = ['"mm" "mm" "mm"', '"cm" "cm" "cm"', '"parsec" x', "mm", '"m"']
_NP = {
    "uchar": "u1",
    "uint8": "u1",
    "signed char": "i1",
    "short": "i2",
    "ushort": "u2",
    "int": "i4",
    "uint": "u4",
    "float": "f4",
    "double": "f8",
    "int64": "i8",
}

numbers = st.one_of(st.floats(-5, 5, allow_nan=False, width=32), st.sampled_from([0.0, 1.0, -1.0, 1e30, 1e-30]))
number_text = st.one_of(numbers.map(lambda v: f"{v:g}"), st.sampled_from(["nan", "inf", "-inf", "x", "", "1e999"]))


@st.composite
def vector(draw, n: int) -> str:
    if draw(st.integers(0, 12)) == 0:
        return "none"
    comps = (
        draw(st.lists(number_text, min_size=n, max_size=n))
        if draw(st.integers(0, 8))
        else draw(st.lists(number_text, min_size=0, max_size=5))
    )
    return "(" + ",".join(comps) + ")"


@st.composite
def nrrd_case(draw) -> Case:
    dim = draw(st.sampled_from([3, 3, 3, 3, 1, 2, 4, 5, 0]))
    sizes = draw(
        st.lists(
            st.one_of(st.integers(1, 6), st.sampled_from([0, 1, 1, 2, 100, 10**5, 2**31, 2**62])),
            min_size=max(dim, 0),
            max_size=max(dim, 0),
        )
    )
    if draw(st.integers(0, 10)) == 0:
        sizes = sizes + [draw(st.integers(1, 4))]  # disagree with 'dimension'
    tname = draw(st.sampled_from(NRRD_TYPES))
    enc = draw(st.sampled_from(NRRD_ENCODINGS))
    endian = draw(st.sampled_from(["little", "big", None, "middle"]))
    lines = ["NRRD000" + draw(st.sampled_from(["4", "5", "1", "9", "x"]))]
    lines += [f"type: {tname}", f"dimension: {dim}", "sizes: " + " ".join(map(str, sizes)), f"encoding: {enc}"]
    if endian:
        lines.append(f"endian: {endian}")
    n_space = dim
    if draw(st.booleans()):
        lines.append(f"space: {draw(st.sampled_from(SPACES))}")
    if draw(st.booleans()):
        lines.append("space directions: " + " ".join(draw(vector(3)) for _ in range(n_space)))
    if draw(st.integers(0, 3)) == 0:
        lines.append(f"space origin: {draw(vector(3))}")
    if draw(st.integers(0, 3)) == 0:
        lines.append("spacings: " + " ".join(draw(number_text) for _ in range(dim)))
    if draw(st.integers(0, 4)) == 0:
        lines.append(
            "kinds: "
            + " ".join(
                draw(st.sampled_from(["domain", "space", "vector", "RGB-color", "list", "scalar", "???"]))
                for _ in range(dim)
            )
        )
    if draw(st.integers(0, 4)) == 0:
        lines.append(f"line skip: {draw(st.integers(-2, 3))}")
    byte_skip = 0
    if draw(st.integers(0, 3)) == 0:
        byte_skip = draw(st.sampled_from([-5, -2, -1, -1, 0, 1, 7, 64, 10**6]))
        lines.append(f"byte skip: {byte_skip}")
    if draw(st.integers(0, 4)) == 0:
        lines.append("space units: " + draw(st.sampled_from(SPACE_UNITS)))
    for _ in range(draw(st.integers(0, 2))):
        lines.append(
            draw(
                st.sampled_from(
                    [
                        "# comment",
                        "key:=value",
                        "byte skip:= -1",
                        "modality:=CT",
                        "units:=HU",
                        "sample units: HU",
                        "no colon here",
                        "type: short",
                        ": empty field",
                        "content: CT head",
                        "measurement frame: (1,0,0) (0,1,0) (0,0,1)",
                        "centerings: cell cell cell",
                        "old min: 5",
                    ]
                )
            )
        )
    # the voxel bytes the header describes (when that is small), encoded
    files: dict[str, bytes] = {}
    npt = _NP.get(tname)
    count = int(np.prod(sizes, dtype=object)) if sizes else 0
    payload = b""
    if npt and 0 < count <= 20000:
        vals = draw(st.sampled_from(["ramp", "const", "nan", "rand"]))
        dt = np.dtype(npt).newbyteorder(">" if endian == "big" else "<")
        if vals == "ramp":
            arr = (np.arange(count) % 120).astype(dt)
        elif vals == "const":
            arr = np.full(count, 3, dtype=dt)
        elif vals == "nan" and dt.kind == "f":
            arr = np.arange(count).astype(dt)
            arr[:: max(1, count // 3)] = np.nan
        else:
            arr = np.frombuffer(draw(st.binary(min_size=count * dt.itemsize, max_size=count * dt.itemsize)), dtype=dt)
        raw = arr.tobytes()
        if enc in ("gzip", "gz"):
            payload = gzip.compress(raw, mtime=0)
        elif enc in ("bzip2", "bz2"):
            payload = bz2.compress(raw)
        elif enc in ("ascii", "text", "txt"):
            payload = " ".join(str(v) for v in arr.astype(np.dtype(npt))).encode()
        elif enc == "hex":
            payload = raw.hex().encode()
        else:
            payload = raw
        if byte_skip > 0 and byte_skip < 10**6:
            payload = b"\0" * byte_skip + payload if enc == "raw" else payload
    else:
        payload = draw(st.binary(max_size=200))
    mut = draw(st.sampled_from(["none", "none", "truncate", "extend", "flip", "empty"]))
    if mut == "truncate" and payload:
        payload = payload[: draw(st.integers(0, len(payload) - 1))]
    elif mut == "extend":
        payload += draw(st.binary(min_size=1, max_size=64))
    elif mut == "flip" and payload:
        b = bytearray(payload)
        for _ in range(draw(st.integers(1, 4))):
            b[draw(st.integers(0, len(b) - 1))] ^= draw(st.integers(1, 255))
        payload = bytes(b)
    elif mut == "empty":
        payload = b""
    detached = draw(st.sampled_from(["attached", "attached", "single", "multi", "list", "missing"]))
    if detached == "attached":
        blob = ("\n".join(lines) + "\n\n").encode() + payload
        return Case("nrrd", {"v.nrrd": blob}, "v.nrrd", {"max_bytes": MAX_BYTES}, f"mutation={mut}")
    if detached == "single":
        lines.append("data file: d.raw")
        files["d.raw"] = payload
    elif detached == "missing":
        lines.append("data file: nothere.raw")
    else:
        nf = draw(st.integers(1, 4))
        step = max(1, -(-len(payload) // nf)) if payload else 1
        parts = [payload[i * step : (i + 1) * step] for i in range(nf)]
        for i, part in enumerate(parts):
            files[f"p{i + 1}.raw"] = part
        if detached == "multi":
            lo, hi, stp = draw(st.sampled_from([(1, nf, 1), (nf, 1, -1), (1, nf + 1, 1), (1, nf, 0), (1, nf, 2)]))
            lines.append(f"data file: p%d.raw {lo} {hi} {stp}" + draw(st.sampled_from(["", " 2", " 9", " x"])))
        else:
            lines.append("data file: LIST" + draw(st.sampled_from(["", " 2"])))
            lines += [f"p{i + 1}.raw" for i in range(nf)]
    files["v.nhdr"] = ("\n".join(lines) + "\n").encode()
    return Case("nhdr", files, "v.nhdr", {"max_bytes": MAX_BYTES}, f"mutation={mut} data={detached}")


RAW_DTYPES = ["uint8", "int16", "uint16", "int32", "uint32", "float32", "float64"]


@st.composite
def raw_case(draw) -> Case:
    shape = tuple(draw(st.lists(st.integers(1, 12), min_size=3, max_size=3)))
    dtype = draw(st.sampled_from(RAW_DTYPES))
    endian = draw(st.sampled_from(["little", "big"]))
    offset = draw(st.sampled_from([0, 0, 0, 1, 16, 100]))
    n = int(np.prod(shape)) * np.dtype(dtype).itemsize
    size = draw(st.sampled_from([n + offset, n + offset, n + offset - 1, n + offset + 1, 0, (n + offset) // 2]))
    blob = draw(st.sampled_from(["zeros", "rand", "ramp"]))
    if blob == "rand":
        data = draw(st.binary(min_size=max(size, 0), max_size=max(size, 0)))
    elif blob == "ramp":
        data = (np.arange(max(size, 0)) % 251).astype(np.uint8).tobytes()
    else:
        data = b"\0" * max(size, 0)
    mode = draw(st.sampled_from(["params", "params", "name", "slices"]))
    if mode == "name":
        words = draw(st.sampled_from(["", "_" + dtype, "_be", "_u16", "_float", "_1x2x3mm"]))
        name = f"vol_{shape[0]}x{shape[1]}x{shape[2]}{words}.raw"
        return Case("raw-name", {name: data}, name, {"max_bytes": MAX_BYTES})
    params = RawParams(shape, dtype, endian, (1.0, 1.0, draw(st.sampled_from([1.0, 2.5]))), offset)
    if mode == "slices":
        nf = draw(st.integers(1, 4))
        per = max(1, len(data) // nf)
        files = {f"s.{i + 1}": data[i * per : (i + 1) * per] for i in range(nf)}
        target = draw(st.sampled_from(["s.1", "glob", "folder"]))
        target = {"glob": "s.*", "folder": "."}.get(target, target)
        return Case("raw-slices", files, target, {"raw": params, "max_bytes": MAX_BYTES})
    kwargs = {"raw": params, "max_bytes": MAX_BYTES}
    if draw(st.integers(0, 3)) == 0:
        kwargs["downsample"] = draw(st.integers(1, 3))
    if draw(st.integers(0, 3)) == 0:
        kwargs["crop"] = tuple(
            draw(st.one_of(st.none(), st.tuples(st.integers(0, 6), st.integers(0, 13)))) for _ in range(3)
        )
    return Case("raw", {"v.raw": data}, "v.raw", kwargs)


@st.composite
def corrupt_case(draw) -> Case:
    name = draw(st.sampled_from(sorted(seeds())))
    files, target = seeds()[name]
    files = dict(files)
    victim = draw(st.sampled_from(sorted(files)))
    blob = bytearray(files[victim])
    ops = []
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["truncate", "flip", "zero", "insert", "append", "swap_header"]))
        if not blob:
            break
        pos = draw(st.integers(0, len(blob) - 1))
        if op == "truncate":
            del blob[pos:]
        elif op == "flip":
            blob[pos] ^= draw(st.integers(1, 255))
        elif op == "zero":
            n = draw(st.integers(1, 64))
            blob[pos : pos + n] = b"\0" * len(blob[pos : pos + n])
        elif op == "insert":
            blob[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif op == "append":
            blob += draw(st.binary(min_size=1, max_size=64))
        else:
            blob[: min(len(blob), 400)] = draw(st.binary(min_size=0, max_size=400))
        ops.append(f"{op}@{pos}")
    files[victim] = bytes(blob)
    kwargs = {"max_bytes": MAX_BYTES}
    if draw(st.integers(0, 4)) == 0:
        kwargs["downsample"] = 2
    return Case("corrupt-" + name, files, target, kwargs, f"{victim}: {' '.join(ops)}")


# ------------------------------------------------------------------------------ hostile paths and file kinds
_FILE_SEEDS = ["nrrd_raw", "nrrd_gz", "nhdr", "raw_named", "nifti.nii", "nifti.nii.gz", "mha", "mhd", "npy", "npz"]
_DATA_FILES = {"nhdr": "v.raw", "mhd": "w.raw"}  # seeds whose header names a data file


@st.composite
def special_case(draw) -> Case:
    """A seed whose target, data file or a folder entry is a FIFO, a socket or may not be read; a device; an
    empty or blank path."""
    what = draw(st.sampled_from(["target", "data", "extra", "slice", "folder", "device", "empty", "nested", "glob"]))
    how = draw(st.sampled_from(["fifo", "fifo", "socket", "noread"]))
    kwargs = {"max_bytes": MAX_BYTES}
    if what == "empty":
        target = draw(st.sampled_from(["", " ", "  \t", "\n"]))
        return Case(
            "special-empty", {"x.nrrd": seeds()["nrrd_raw"][0]["v.nrrd"]}, target, kwargs, expect=("ValueError",)
        )
    if what == "device":
        dev = draw(st.sampled_from(["/dev/null", "/dev/zero", "/dev/urandom", "/dev/full"]))
        return Case("special-device", {}, dev, kwargs, expect=("NotARegularFileError",))
    if what == "glob":  # raw slices matched by a pattern, one match a FIFO or socket: left out and named
        raw = seeds()["raw_named"][0]["ct_6x5x4_int16.raw"]
        files = {"s.1": raw[:120], "s.2": raw[120:]}
        kwargs["raw"] = RawParams((6, 5, 4), "int16")
        how = "socket" if how == "socket" else "fifo"
        return Case(
            f"special-glob-{how}", files, "s.*", kwargs, special={"s.3": how}, expect=("volume",), expect_warning="s.3"
        )
    if what in ("slice", "folder", "nested"):
        files, target = seeds()["dicom"]
        files = dict(files)
        if what == "slice":  # one slice of the series (the scan must not open a FIFO; unreadable: named)
            victim = draw(st.sampled_from(sorted(files)))
            del files[victim]
            return Case(f"special-dicom-slice-{how}", files, target, kwargs, special={victim: how})
        if what == "nested":  # an extra entry in a sub-folder of the series folder
            extra = "dcm/sub/" + draw(st.sampled_from(["x.dcm", "pipe", "DICOMDIR"]))
            files["dcm/sub/keep.txt"] = b"notes"
            return Case(
                f"special-dicom-nested-{how}",
                files,
                target,
                kwargs,
                special={extra: how},
                expect=("volume",),
                expect_warning=extra.split("/")[-1],
            )
        # the series folder itself may not be read
        return Case(
            "special-dicom-folder-noread",
            files,
            target,
            kwargs,
            special={"dcm": "noread"},
            expect=("VolumePermissionError",),
        )
    seed = draw(st.sampled_from(_FILE_SEEDS))
    files, target = seeds()[seed]
    files = dict(files)
    if what == "data" and seed in _DATA_FILES:
        victim = _DATA_FILES[seed]
        del files[victim]
        want = "VolumePermissionError" if how == "noread" else "NotARegularFileError"
        return Case(f"special-data-{seed}-{how}", files, target, kwargs, special={victim: how}, expect=(want,))
    if what == "extra":  # an entry beside the file: never looked at when the file is opened by name
        extra = draw(st.sampled_from(["x.dcm", "pipe", target + ".bak"]))
        return Case(f"special-extra-{seed}-{how}", files, target, kwargs, special={extra: how}, expect=("volume",))
    del files[target]
    if seed == "raw_named" and draw(st.booleans()):
        kwargs["raw"] = RawParams((6, 5, 4), "int16")
    want = "VolumePermissionError" if how == "noread" else "NotARegularFileError"
    return Case(f"special-target-{seed}-{how}", files, target, kwargs, special={target: how}, expect=(want,))


def all_cases():
    return st.one_of(nrrd_case(), raw_case(), corrupt_case(), special_case())


# --------------------------------------------------------------------------------------------- running
def _check_volume(vol: Volume) -> None:
    if not isinstance(vol, Volume):
        raise LoaderBug(f"load_volume returned {type(vol).__name__}, not a Volume")
    d = vol.data
    if d.ndim != 3 or min(d.shape) < 2 or not d.dtype.isnative:
        raise LoaderBug(f"bad volume data {d.shape} {d.dtype}")
    if d.dtype.kind == "f" and not np.all(np.isfinite(d)):
        raise LoaderBug("volume holds non-finite values")
    lo, hi = vol.value_range()
    if not lo < hi:
        raise LoaderBug("constant volume returned")


LAST_CASE: Path | None = None  # when set, each input is described there before it is loaded (native crashes)


def run_case(case: Case, base: Path) -> str:
    """Write ``case`` into a fresh folder under ``base`` and load it: 'volume' or the error class name.

    Raises
    ------
    LoaderBug
        For any other outcome.
    """
    work = Path(tempfile.mkdtemp(dir=base))
    sockets: list[socket.socket] = []
    try:
        for rel, blob in case.files.items():
            p = work / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(blob)
        denied = _make_special(case, work, sockets)
        if case.target in (".",):
            target = str(work)
        elif os.path.isabs(case.target) or not case.target.strip():
            target = case.target
        else:
            target = str(work / case.target)
        if LAST_CASE is not None:
            LAST_CASE.write_text(case.describe() + "\n" + repr(case.files)[:20000] + "\n")
        with warnings.catch_warnings(record=True) as rec, _deny_reads(denied), _time_limit(CASE_SECONDS):
            warnings.simplefilter("always")
            try:
                vol = load_volume(target, **case.kwargs)
            except VolumeLoadError as exc:
                msg = str(exc)
                if not msg or "Traceback" in msg:
                    raise LoaderBug(f"unreadable message: {msg!r}") from exc
                outcome = type(exc).__name__
            except _Hung:
                raise LoaderBug(f"the load did not end within {CASE_SECONDS} s (it blocks)") from None
            except BaseException as exc:
                if isinstance(exc, KeyboardInterrupt):
                    raise
                if not (type(exc) is ValueError and "ValueError" in case.expect and "`path`" in str(exc)):
                    raise LoaderBug(f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}") from exc
                outcome = "ValueError"  # an empty path: refused before anything is opened
            else:
                _check_volume(vol)
                outcome = "volume"
        for w in rec:
            if issubclass(w.category, VolumeLoadWarning):
                continue
            if str(w.filename).startswith(FVR_DIR):
                raise LoaderBug(f"warning from fvr_core: {w.category.__name__}: {w.message} ({w.filename}:{w.lineno})")
        if case.expect and outcome not in case.expect:
            raise LoaderBug(f"ended in {outcome}, not {' or '.join(case.expect)} (for {case.special or case.target!r})")
        if case.expect_warning and outcome == "volume":
            texts = [str(w.message) for w in rec if issubclass(w.category, VolumeLoadWarning)]
            if not any(case.expect_warning in t for t in texts):
                raise LoaderBug(f"no warning names the skipped entry {case.expect_warning!r}: {texts}")
        return outcome
    finally:
        for sk in sockets:
            sk.close()
        for dirpath, dirs, _files in os.walk(work):  # top-down: a folder is opened before it is entered
            for d in dirs:
                os.chmod(os.path.join(dirpath, d), 0o755)
        shutil.rmtree(work, ignore_errors=True)


class _Hung(BaseException):
    """Raised by the alarm of :func:`_time_limit` (a BaseException: no loader catches it as an error)."""


class _time_limit:
    """Raise :class:`_Hung` in the main thread after ``seconds`` (no limit where SIGALRM does not exist)."""

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.old = None

    def __enter__(self):
        if hasattr(signal, "setitimer") and threading_is_main():

            def on_alarm(signum, frame):
                raise _Hung()

            self.old = signal.signal(signal.SIGALRM, on_alarm)
            signal.setitimer(signal.ITIMER_REAL, self.seconds)
        return self

    def __exit__(self, *exc) -> None:
        if self.old is not None:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self.old)


def threading_is_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _make_special(case: Case, work: Path, sockets: list) -> set[str]:
    """Create the case's FIFOs and sockets; make its 'noread' paths unreadable. Returns the paths whose reads
    must be refused by :func:`_deny_reads` (root reads every file whatever its mode)."""
    denied: set[str] = set()
    for rel, how in case.special.items():
        p = work / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if how == "fifo":
            os.mkfifo(p)
        elif how == "socket":
            sk = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            sk.bind(str(p))
            sockets.append(sk)
        elif how == "noread":
            if not p.exists():
                p.write_bytes(case.files.get(rel, b"\0" * 64) or b"\0" * 64)
            os.chmod(p, 0)
            denied.add(os.fspath(p))
    return denied


class _deny_reads:
    """While active, ``os.open`` and ``os.scandir`` of the ``denied`` paths raise EACCES, as they do for a user
    without permission: needed when the fuzzer runs as root, which chmod 000 does not stop."""

    def __init__(self, denied: set[str]) -> None:
        self.denied = denied
        self.saved: tuple | None = None

    def __enter__(self):
        if not self.denied or (hasattr(os, "geteuid") and os.geteuid() != 0):
            return self  # not root: chmod 000 does it
        real_open, real_scandir = os.open, os.scandir
        denied = self.denied

        def fake_open(path, flags, *a, **k):
            if isinstance(path, (str, os.PathLike)) and os.fspath(path) in denied:
                raise PermissionError(errno.EACCES, "Permission denied", os.fspath(path))
            return real_open(path, flags, *a, **k)

        def fake_scandir(path="."):
            if isinstance(path, (str, os.PathLike)) and os.fspath(path) in denied:
                raise PermissionError(errno.EACCES, "Permission denied", os.fspath(path))
            return real_scandir(path)

        self.saved = (real_open, real_scandir)
        os.open, os.scandir = fake_open, fake_scandir
        return self

    def __exit__(self, *exc) -> None:
        if self.saved is not None:
            os.open, os.scandir = self.saved


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=1.0, help="how long to fuzz (default 1)")
    ap.add_argument("--batch", type=int, default=200, help="examples per Hypothesis run")
    ap.add_argument(
        "--last-case",
        default=os.path.join(tempfile.gettempdir(), "fvr_fuzz_last_case.txt"),
        help="file that always describes the input being loaded (to find native crashes)",
    )
    ap.add_argument(
        "--native-stderr",
        action="store_true",
        help="keep the C++ libraries' messages on stderr (silenced by default; bugs go to stdout)",
    )
    args = ap.parse_args(argv)
    global LAST_CASE
    LAST_CASE = Path(args.last_case) if args.last_case else None
    limit_memory()
    if not args.native_stderr:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
    deadline = time.monotonic() + 60 * args.minutes
    counts: dict[str, int] = {}
    bugs: list[str] = []
    seen_bug_keys: set[str] = set()
    base = Path(tempfile.mkdtemp(prefix="fvr_fuzz_"))
    seeds()
    tried = 0

    @settings(
        max_examples=args.batch,
        deadline=None,
        database=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @given(case=all_cases())
    def one(case: Case) -> None:
        nonlocal tried
        if time.monotonic() > deadline:
            return
        tried += 1
        try:
            outcome = run_case(case, base)
        except LoaderBug as bug:
            key = str(bug).splitlines()[0][:120]
            outcome = "BUG"
            if key not in seen_bug_keys:
                seen_bug_keys.add(key)
                text = f"--- BUG #{len(bugs) + 1}: {bug}\n{case.describe()}"
                bugs.append(text)
                print(text, flush=True)
        counts[outcome] = counts.get(outcome, 0) + 1

    t0 = time.monotonic()
    while time.monotonic() < deadline:
        one()
        print(
            f"[{time.monotonic() - t0:7.1f} s] inputs tried: {tried}  outcomes: {dict(sorted(counts.items()))}",
            flush=True,
        )
    shutil.rmtree(base, ignore_errors=True)
    print(
        f"DONE: {tried} inputs tried in {time.monotonic() - t0:.0f} s; {len(bugs)} distinct bug(s); "
        f"outcomes: {dict(sorted(counts.items()))}"
    )
    return 1 if bugs else 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())
