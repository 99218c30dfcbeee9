"""``load_volume``: one entry point that picks the reader from the file (or folder) and checks everything."""

from __future__ import annotations

import glob as _glob
import os
import stat
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..volume import Volume
from ._common import (
    CROP_HINT,
    SPACING_HINT,
    ReadPlan,
    Task,
    check_memory,
    check_regular_file,
    default_max_bytes,
    downsample_hint,
    finalize,
    fmt_int,
    list_folder,
    make_selection,
    normalize_crop,
    normalize_downsample,
    normalize_spacing,
    open_regular,
    special_kind,
    stat_path,
    use_given_spacing,
)
from ._dicom import plan_dicom_file, plan_dicom_files, scan_folder_files, sniff
from ._errors import (
    CorruptFileError,
    NotARegularFileError,
    RawParamsRequiredError,
    UnsupportedFormatError,
    VolumeLoadWarning,
    VolumeNotFoundError,
    VolumeTooLargeError,
)
from ._itk import plan_metaimage
from ._nifti import plan_nifti
from ._nrrd import is_nrrd, plan_nrrd
from ._numpy import plan_numpy
from ._raw import RawParams, expand_single, guess_raw_params, natural_key, parse_name, plan_raw

PathLike = str | os.PathLike

_NIFTI_EXT = (".nii", ".nii.gz", ".hdr", ".img", ".img.gz")
_RAW_EXT = (".raw", ".bin", ".dat", ".vol", ".img8", ".img16")


def _lower_name(p: Path) -> str:
    return p.name.lower()


def _read_head(p: Path, n: int = 352) -> bytes:
    with open_regular(p) as fh:
        try:
            return fh.read(n)
        except OSError as exc:
            raise CorruptFileError(f"{p.name}: cannot be read ({exc.strerror or exc})", p) from None


def _is_nifti_magic(head: bytes) -> bool:
    if len(head) >= 348:
        for order in ("<", ">"):
            n = int.from_bytes(head[:4], "little" if order == "<" else "big")
            if n in (348, 540) and head[344:348] in (b"n+1\0", b"ni1\0", b"n+2\0", b"ni2\0"):
                return True
            if n in (540,) and head[4:8] in (b"n+2\0", b"ni2\0"):
                return True
    return False


def _looks_like_text(head: bytes) -> bool:
    """True when the first bytes are printable text (README, checksums, ...)."""
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = head[:-4].decode("utf-8", "strict") if _utf8_prefix(head[:-4]) else ""
    return bool(text) and all(c.isprintable() or c in "\r\n\t\f" for c in text)


def _utf8_prefix(b: bytes) -> bool:
    try:
        b.decode("utf-8")
        return True
    except UnicodeDecodeError:
        return False


def _refuse_blank(s: str, what: str = "") -> None:
    """An empty (or blank) path would open the current folder: refuse it."""
    if not s.strip():
        raise ValueError(
            f"`path`{what} is {'empty' if not s else 'blank (only spaces)'} ({s!r}); give a file, a folder, a list of "
            "files or a glob pattern (use '.' for the current folder)"
        )


def _expand_paths(path: object, notes: list[str] | None = None) -> list[Path] | Path:
    """A single Path, or the list of files of a list/tuple or a glob pattern; warnings (matches of a pattern
    left out) are appended to ``notes``."""
    if isinstance(path, (str, os.PathLike)):
        s = os.fspath(path)
        if isinstance(s, bytes):
            raise TypeError("`path` must be a str or os.PathLike giving text, not bytes")
        _refuse_blank(s)
        p = Path(s).expanduser()
        if not os.path.exists(p) and any(c in s for c in "*?["):
            found = sorted((Path(m) for m in _glob.glob(os.path.expanduser(s))), key=natural_key)
            matches = [m for m in found if os.path.isfile(m)]
            odd = [f"{m.name} ({special_kind(m)})" for m in found if special_kind(m)]
            if odd:  # FIFOs, devices, sockets: never opened, but named
                listed = ", ".join(odd[:4]) + (", ..." if len(odd) > 4 else "")
                if not matches:
                    raise NotARegularFileError(
                        f"{p.name}: the pattern {s} matches no regular file, only {listed}, which are not opened "
                        "(reading them could block for ever); copy the data into regular files and give those",
                        p,
                        kind="",
                    )
                if notes is not None:
                    notes.append(
                        f"{p.name}: {len(odd)} match{'es' if len(odd) > 1 else ''} of the pattern {s} "
                        f"{'are' if len(odd) > 1 else 'is'} not a regular file and {'were' if len(odd) > 1 else 'was'}"
                        f" left out without being opened: {listed}"
                    )
            if not matches:
                raise VolumeNotFoundError(f"{p.name}: no file matches the pattern {s}; check the pattern", p)
            return matches if len(matches) > 1 else matches[0]
        return p
    if isinstance(path, Sequence) and not isinstance(path, (bytes, bytearray)):
        items = list(path)
        if not items:
            raise ValueError("`path` is an empty list; give a file, a folder, a list of files or a glob pattern")
        out = []
        for it in items:
            if not isinstance(it, (str, os.PathLike)):
                raise TypeError(f"`path` list items must be str or os.PathLike, got {type(it).__name__}")
            if isinstance(os.fspath(it), bytes):
                raise TypeError("`path` list items must be str or os.PathLike giving text, not bytes")
            _refuse_blank(os.fspath(it), " list item")
            out.append(Path(os.fspath(it)).expanduser())
        return out if len(out) > 1 else out[0]
    raise TypeError(f"`path` must be a str, os.PathLike or a list of them, got {type(path).__name__}")


def _plan_file(p: Path, raw: RawParams | None, series_uid: str | None, task: Task) -> ReadPlan:
    name = p.name
    # a FIFO, device or socket is never opened; a file that may not be read says so
    empty = check_regular_file(p) == 0
    if empty:
        raise CorruptFileError(
            f"{name}: the file is empty (0 bytes); there is no volume in it (a download or copy that did not finish?)",
            p,
        )
    if raw is not None:
        files = expand_single(p, raw)
        return plan_raw(files, raw, name if len(files) == 1 else f"{p.parent.name}/{name} (+{len(files) - 1} slices)")
    low = _lower_name(p)
    head = _read_head(p)
    if is_nrrd(head) or (low.endswith((".nrrd", ".nhdr")) and head.startswith(b"NRRD")):
        return plan_nrrd(p, name)
    if low.endswith((".nrrd", ".nhdr")):
        raise CorruptFileError(
            f"{name}: is named like an NRRD file but does not start with the NRRD magic line (NRRD0004 ...); the "
            "file is damaged or not NRRD",
            p,
        )
    if low.endswith((".mha", ".mhd")):
        return plan_metaimage(p, name)
    if low.endswith((".npy", ".npz")) or head.startswith(b"\x93NUMPY"):
        return plan_numpy(p, name)
    if low.endswith(_NIFTI_EXT) or _is_nifti_magic(head):
        return plan_nifti(p, name)
    is_dicomdir = low.startswith("dicomdir")
    if sniff(p) or low.endswith((".dcm", ".dicom", ".ima")) or is_dicomdir:
        return plan_dicom_file(p, name, series_uid, task)
    guess = guess_raw_params(p)
    if guess is not None:
        plan = plan_raw([p], guess, name)
        plan.meta["raw_params_guessed_from_name"] = True
        if "spacing" not in parse_name(p.name):
            plan.spacing_in_file = False
            plan.spacing_warnings.append(
                f"{name}: the layout was read from the file name, which gives no voxel size: 1 mm isotropic spacing "
                f"was assumed; give the real spacing with {SPACING_HINT}"
            )
        return plan
    # no reader claims it: perhaps a raw file described by a header next to it
    hint = parse_name(p.name)
    try:
        size = p.stat().st_size
    except OSError:
        size = -1
    hint["file_bytes"] = size
    headers = [
        h
        for h in sorted(p.parent.glob(_glob.escape(p.stem) + ".*"))
        if h != p and h.suffix.lower() in (".mhd", ".nhdr", ".hdr")
    ]
    if headers:
        raise RawParamsRequiredError(
            f"{name}: is the data file of {headers[0].name} (a header-less file); open {headers[0].name} instead",
            p,
            hint=hint,
            header=headers[0],
        )
    if "shape" in hint:
        shp = hint["shape"]
        n = int(np.prod(shp))
        dt = hint.get("dtype")
        exp = f"{fmt_int(n * np.dtype(dt).itemsize)} bytes for {dt}" if dt else f"a multiple of {fmt_int(n)} bytes"
        raise RawParamsRequiredError(
            f"{name}: the name suggests {shp[0]}x{shp[1]}x{shp[2]} voxels ({exp}) but the file has {fmt_int(size)} "
            "bytes; give the raw parameters (shape, dtype, byte order, header offset) explicitly",
            p,
            hint=hint,
        )
    if head and _looks_like_text(head) and not low.endswith(_RAW_EXT):
        raise UnsupportedFormatError(
            f"{name}: is a text file, not a volume; open an image file (NRRD, NIfTI, MetaImage, DICOM, NumPy or raw)",
            p,
        )
    if low.endswith(_RAW_EXT) or "." not in p.name[1:] or p.suffix[1:].isdigit():
        raise RawParamsRequiredError(
            f"{name}: looks like a header-less raw file ({fmt_int(size)} bytes) and its name does not give the shape "
            "(like tooth_103x94x161_uint8.raw); give the raw parameters (shape, dtype, byte order, header offset)",
            p,
            hint=hint,
        )
    raise UnsupportedFormatError(
        f"{name}: is not a volume format this program reads (NRRD, NIfTI, MetaImage, DICOM, NumPy, headerless raw); "
        "if it is a headerless raw volume, give the raw parameters (shape, dtype, byte order)",
        p,
    )


def _plan_files(files: list[Path], raw: RawParams | None, series_uid: str | None, task: Task) -> ReadPlan:
    for f in files:
        st = stat_path(f)
        if stat.S_ISDIR(st.st_mode):
            raise UnsupportedFormatError(f"{f.name}: is a folder; give a list of files, or the folder alone", f)
        check_regular_file(f, what="give a list of regular files")
    name = f"{files[0].name} .. {files[-1].name} ({len(files)} files)"
    if raw is None:
        if sniff(files[0]) or files[0].suffix.lower() in (".dcm", ".dicom", ".ima"):
            return plan_dicom_files(files, files[0].parent, name, series_uid, task)
        raise RawParamsRequiredError(
            f"{name}: several files were given but they are not DICOM; if they are headerless raw slices, give the "
            "raw parameters (shape of the whole stack, dtype, byte order)",
            files[0],
            hint={"n_files": len(files)},
        )
    return plan_raw(files, raw, name)


def _plan_folder(p: Path, raw: RawParams | None, series_uid: str | None, task: Task) -> ReadPlan:
    if raw is not None:
        listing = list_folder(p, recursive=False)
        files = sorted(listing.files, key=natural_key)
        if not files:
            skipped = f"; {listing.reason()}" if listing.skipped else ""
            raise VolumeNotFoundError(f"{p.name}: the folder holds no files{skipped}", p)
        plan = plan_raw(files, raw, f"{p.name} ({len(files)} files)")
        if listing.skipped:
            plan.warnings.append(listing.note(plan.name))
        return plan
    return plan_dicom_files(scan_folder_files(p), p, p.name, series_uid, task)


def load_volume(
    path: PathLike | Sequence[PathLike],
    *,
    raw: RawParams | None = None,
    series_uid: str | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancel: Callable[[], bool] | None = None,
    max_bytes: int | None = None,
    downsample: int | tuple[int, int, int] = 1,
    crop: tuple | None = None,
    spacing: tuple[float, float, float] | None = None,
) -> Volume:
    """Load a 3-D volume from a file, a folder (DICOM series, or raw slices with ``raw``) or a list of files.

    The reader is chosen from the file's magic bytes and name: NRRD (``.nrrd``/``.nhdr``, incl. multi-file
    data), NIfTI (``.nii``, ``.nii.gz``), MetaImage (``.mha``/``.mhd``), DICOM (folder, DICOMDIR, a slice of a
    series, multi-frame file), NumPy (``.npy``/``.npz``), or headerless raw (``raw`` given, or guessed from a
    name such as ``tooth_103x94x161_uint8.raw``).

    Parameters
    ----------
    path : path-like, or a sequence of them
        File, folder, glob pattern (``"CThead.*"``) or list of slice files.
    raw : RawParams, optional
        Read the file(s) as headerless raw data with these parameters. For slices in separate files, give the
        shape of the whole stack and pass all files (list, glob, folder) or only the first (numbered) one.
        ``spacing``, when given, replaces ``raw.spacing``.
    series_uid : str, optional
        Which DICOM series to open when the folder holds several (see :func:`list_dicom_series`).
    progress : callable(fraction, message), optional
        Called during the load with a fraction in [0, 1].
    cancel : callable() -> bool, optional
        Polled during the load; returning True stops it with :class:`LoadCancelled`.
    max_bytes : int, optional
        Memory the decoded volume may use; estimated from the header before reading. Default: half of the
        available memory (``MemAvailable``).
    downsample : int or (int, int, int), optional
        Keep every n-th voxel along each axis (spacing multiplied by n).
    crop : ((i0, i1), (j0, j1), (k0, k1)), optional
        Half-open index ranges (of the full-resolution volume) to keep; None for a whole axis.
    spacing : (float, float, float), optional
        Voxel size in mm along the array's i, j, k axes (the order of ``Volume.data``), replacing the file's
        (or ``raw.spacing``): for files that store none (NumPy ``.npy``/``.npz``, which otherwise load with
        1 mm and a warning) or a wrong one. It is the full-resolution spacing: ``downsample`` multiplies it.
        The file's direction and origin are kept; the file's warnings about its spacing are dropped, and
        ``meta["spacing_from"]`` and ``meta["file_spacing"]`` (None when the file stores none) record it.
        Each value must be finite and within 1e-6..1e6 mm.

    Returns
    -------
    Volume
        Data in (i, j, k) order with LPS geometry; ``meta`` tells the format, header fields, warnings.

    Raises
    ------
    VolumeLoadError
        (a ValueError) or one of its subclasses for every file that cannot be opened: UnsupportedFormatError,
        CorruptFileError, SizeMismatchError, NotAVolumeError, EmptyVolumeError, RawParamsRequiredError,
        MultipleSeriesError, InconsistentSeriesError, VolumeTooLargeError, InvalidSelectionError,
        VolumeNotFoundError, VolumePermissionError (a file or folder that may not be read), NotARegularFileError
        (a named pipe, device or socket: never opened); LoadCancelled when cancelled.
    TypeError
        For arguments of the wrong type.
    ValueError
        For an empty (or blank) ``path``: it would mean the current folder; give ``'.'`` for that.
    """
    # ------------------------------------------------------------------------------- validate arguments
    if raw is not None and not isinstance(raw, RawParams):
        raise TypeError(f"`raw` must be a RawParams, got {type(raw).__name__}")
    if series_uid is not None and not isinstance(series_uid, str):
        raise TypeError(f"`series_uid` must be a str, got {type(series_uid).__name__}")
    for cb, nm in ((progress, "progress"), (cancel, "cancel")):
        if cb is not None and not callable(cb):
            raise TypeError(f"`{nm}` must be callable")
    if max_bytes is not None:
        if isinstance(max_bytes, bool) or not isinstance(max_bytes, (int, np.integer)):
            raise TypeError(f"`max_bytes` must be an integer number of bytes, got {max_bytes!r}")
        if max_bytes <= 0:
            raise ValueError(f"`max_bytes` must be positive, got {max_bytes}")
    step = normalize_downsample(downsample)
    crop_n = normalize_crop(crop)
    spacing_n = normalize_spacing(spacing)
    path_notes: list[str] = []
    target = _expand_paths(path, path_notes)

    first = target[0] if isinstance(target, list) else target
    task = Task(first.name, progress, cancel, first)
    task.report(0.0, f"Opening {first.name}", force=True)
    # ------------------------------------------------------------------------------------------- plan
    if isinstance(target, list):
        plan = _plan_files(target, raw, series_uid, task)
    elif stat.S_ISDIR(stat_path(target).st_mode):
        plan = _plan_folder(target, raw, series_uid, task)
    else:
        plan = _plan_file(target, raw, series_uid, task)
    plan.warnings.extend(path_notes)
    if spacing_n is not None:
        use_given_spacing(plan, spacing_n)
    sel = make_selection(plan.name, plan.shape, crop_n, step, plan.path)
    limit = int(max_bytes) if max_bytes is not None else default_max_bytes()
    check_memory(plan, sel, limit, crop_n)
    # ------------------------------------------------------------------------------------------- read
    task.report(0.0, f"Reading {plan.name}")
    try:
        data = plan.read(sel, task)
    except MemoryError:
        raise VolumeTooLargeError(
            f"{plan.name}: ran out of memory while reading; load every 2nd voxel along each axis "
            f"({downsample_hint(2)}) or a part of it ({CROP_HINT})",
            plan.path,
            needed_bytes=plan.needed_bytes(sel),
            available_bytes=limit or 0,
            suggested_downsample=2,
        ) from None
    vol = finalize(plan, sel, data, plan.path)
    for w in vol.meta.get("warnings", []):
        warnings.warn(w, VolumeLoadWarning, stacklevel=2)
    task.stage(0.0, 1.0)
    task.report(1.0, f"Loaded {plan.name}", force=True)
    return vol
