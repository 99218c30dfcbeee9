"""DICOM series (a folder, a DICOMDIR, or one file of a series) and multi-frame DICOM files, through pydicom.

* Slices are ordered by ImagePositionPatient projected on the slice normal (row x column direction cosines),
  not by file name or InstanceNumber; their spacing must be regular.
* i runs along a row (the column index, DICOM "Columns"), j down the columns; so ``spacing_i`` is
  PixelSpacing[1] and ``spacing_j`` PixelSpacing[0]. DICOM patient coordinates are LPS already.
* Rescale slope/intercept are applied. Integer rescales keep an integer dtype (int16 while the values fit).
* Compressed transfer syntaxes are decoded by pydicom's plugins (pylibjpeg-openjpeg for JPEG 2000); when none
  is installed for a syntax, GDCM inside SimpleITK is tried (it handles JPEG lossless and JPEG-LS too).
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._common import (
    FolderListing,
    ReadPlan,
    Selection,
    Task,
    check_regular_file,
    fmt_int,
    fmt_shape,
    geometry_from_axes,
    list_folder,
    open_regular,
    special_kind,
    stat_path,
)
from ._errors import (
    CorruptFileError,
    InconsistentSeriesError,
    InvalidSelectionError,
    MultipleSeriesError,
    NotARegularFileError,
    NotAVolumeError,
    SizeMismatchError,
    UnsupportedDataTypeError,
    UnsupportedFormatError,
    VolumePermissionError,
)
from ._quiet import native_stderr
from ._raw import square_slice

__all__ = ["DicomSeriesInfo", "list_dicom_series"]

DICOMDIR_SOP = "1.2.840.10008.1.3.10"
_MAX_SCAN = 100_000


@dataclass(frozen=True)
class DicomSeriesInfo:
    """One DICOM series found in a folder.

    Attributes
    ----------
    uid : str
        SeriesInstanceUID (pass it as ``series_uid`` to :func:`load_volume`).
    description : str
        SeriesDescription (may be empty).
    modality : str
        Modality (``'CT'``, ``'MR'``, ...).
    n_slices : int
        Number of images (or frames of a multi-frame file).
    shape : (int, int, int)
        Volume shape (i, j, k) = (Columns, Rows, n_slices).
    number : int or None
        SeriesNumber.
    problem : str
        Why the series cannot be opened as a volume (empty when it probably can).
    files : tuple of str
        The series' files.
    """

    uid: str
    description: str
    modality: str
    n_slices: int
    shape: tuple[int, int, int]
    number: int | None = None
    problem: str = ""
    files: tuple[str, ...] = field(default=(), repr=False, compare=False)

    @property
    def label(self) -> str:
        """A one-line description for a chooser, e.g. ``"#2 'CT Body' (CT, 20 slices, 512x512x20)"``."""
        num = f"#{self.number} " if self.number is not None else ""
        desc = f"'{self.description}' " if self.description else ""
        p = f"; {self.problem}" if self.problem else ""
        slices = f"{self.n_slices} slice{'s' * (self.n_slices != 1)}"
        return f"{num}{desc}({self.modality or '?'}, {slices}, {fmt_shape(self.shape)}{p})"


@dataclass
class _Image:
    path: Path
    series_uid: str
    modality: str
    description: str
    series_number: int | None
    rows: int
    cols: int
    frames: int
    samples: int
    bits_allocated: int
    bits_stored: int
    pixel_rep: int
    photometric: str
    transfer_syntax: str
    ipp: np.ndarray | None
    iop: np.ndarray | None
    pixel_spacing: tuple[float, float] | None
    slope: float
    intercept: float
    has_rescale: bool
    rescale_type: str
    instance: int | None
    slice_spacing: float | None
    float_pixels: bool
    ds: Any = field(repr=False, default=None)
    #: patient, study and series identity (keyword -> text), copied into a derived series by fvr_core.dicom_out
    identity: dict = field(repr=False, default_factory=dict)


@dataclass(frozen=True)
class _Unreadable:
    """A file that looks like DICOM (Part 10 marker or a DICOM file name) but cannot be parsed, and why."""

    path: Path
    reason: str


_DICOM_EXT = (".dcm", ".dicom", ".ima")
_NO_MARKER = "it has no 'DICM' marker at byte 128, so its start is damaged or it is not a DICOM file"


#: what a derived series (an exported rendering) copies from its source: the patient, the study, and the
#: source series for reference; all text (person names as their DICOM strings)
IDENTITY_KEYWORDS = (
    "PatientName",
    "PatientID",
    "PatientBirthDate",
    "PatientSex",
    "PatientAge",
    "StudyInstanceUID",
    "StudyDate",
    "StudyTime",
    "StudyID",
    "StudyDescription",
    "AccessionNumber",
    "ReferringPhysicianName",
    "SeriesInstanceUID",
    "SeriesDescription",
    "SeriesNumber",
    "SeriesDate",
    "Modality",
    "FrameOfReferenceUID",
    "InstitutionName",
    "BodyPartExamined",
)


def _identity(ds) -> dict:
    """The IDENTITY_KEYWORDS present in ``ds``, as text; a damaged value is left out, not fatal."""
    out = {}
    for key in IDENTITY_KEYWORDS:
        try:
            value = ds.get(key)
        except Exception:
            value = None
        if value is not None and str(value).strip():
            out[key] = str(value).strip()
    return out


class _BadValue(ValueError):
    """A header value that cannot be right (its text is the whole reason)."""


# ----------------------------------------------------------------------------------------------- headers
_GARBAGE = (
    "what follows its 'DICM' marker is not DICOM data (no file meta information, SOP class, modality or image size)"
)
#: Elements every real DICOM data set (image or not) has at least one of.
_IDENTITY = ("SOPClassUID", "SOPInstanceUID", "Modality", "StudyInstanceUID", "SeriesInstanceUID", "Rows")


def _garbage(ds, meta) -> bool:
    """True when a Part 10 file parsed into nothing DICOM-like: no transfer syntax in its file meta information
    and none of the elements every data set has (a valid preamble and marker in front of damaged bytes)."""
    try:
        if meta is not None and "TransferSyntaxUID" in meta:
            return False
        return not any(k in ds for k in _IDENTITY)
    except Exception:
        return True


def _reason(exc: BaseException) -> str:
    """A short reason for a pydicom exception (a bad element length named by its tag and keyword)."""
    if isinstance(exc, _BadValue):
        return str(exc)
    text = " ".join(str(exc).split())
    m = re.search(r"length (\d+).*?parse \(([0-9A-Fa-f]{4}),([0-9A-Fa-f]{4})\) according to VR '(\w+)'", text)
    if m:
        from pydicom.datadict import keyword_for_tag

        kw = keyword_for_tag(int(m[2] + m[3], 16))
        return f"its element ({m[2]},{m[3]}){' ' + kw if kw else ''} has an invalid length ({m[1]} bytes, VR {m[4]})"
    text = re.split(r"\s*(?:To replace this error|Use force=True)", text)[0].strip()
    return f"{type(exc).__name__}: {text}"[:200] if text else type(exc).__name__


def _num(v, default=None, cast=float):
    try:
        if v is None or v == "":
            return default
        return cast(v)
    except (TypeError, ValueError, OverflowError):
        return default


def _vec(v, n):
    try:
        a = np.asarray([float(x) for x in v], dtype=float)
    except (TypeError, ValueError):
        return None
    return a if a.size == n and np.all(np.isfinite(a)) else None


def _head(path: Path) -> bytes:
    """The first 132 bytes of ``path`` (b'' when it cannot be read; never opens a FIFO or device)."""
    try:
        return _head_or_raise(path)
    except (OSError, ValueError):
        return b""


def _head_or_raise(path: Path) -> bytes:
    """The first 132 bytes of a regular file; raises the loaders' errors (permission denied, not a file, ...)."""
    try:
        with open_regular(path, what="give the folder of the series, or one of its DICOM files") as fh:
            return fh.read(132)
    except VolumePermissionError:
        raise
    except NotARegularFileError:
        raise
    except OSError as exc:  # a read error (EIO, ...)
        raise CorruptFileError(f"{path.name}: cannot be read ({exc.strerror or exc})", path) from None


def sniff(path: Path) -> bool:
    """True when ``path`` starts like a DICOM Part 10 file (``DICM`` at byte 128)."""
    pre = _head(path)
    return len(pre) == 132 and pre[128:132] == b"DICM"


# first bytes of a DICOM file without the Part 10 preamble: a group 0x0008 (or 0x0002) element, LE or BE
_BARE_STARTS = (b"\x08\x00", b"\x02\x00", b"\x00\x08", b"\x00\x02")


def _dcmread(path: Path, *, force: bool, pixels: bool = False):
    import pydicom

    return pydicom.dcmread(str(path), stop_before_pixels=not pixels, force=force, defer_size="2 MB")


def _header(path: Path, *, strict: bool) -> _Image | _Unreadable | str | None:
    """Parse a file's DICOM header.

    Returns an :class:`_Image`, ``'dicomdir'``, ``'noimage'`` (DICOM without pixels), an :class:`_Unreadable`
    (a file that looks like DICOM but cannot be parsed), or None (not DICOM). With ``strict`` a Part 10 file
    that cannot be parsed raises :class:`CorruptFileError`.
    """
    from pydicom.errors import InvalidDicomError

    try:
        head = _head_or_raise(path)
    except VolumePermissionError:
        if strict:
            raise
        return _Unreadable(path, "permission denied: give your user read permission on it")
    except (NotARegularFileError, CorruptFileError) as exc:
        if strict:
            raise
        return _Unreadable(path, str(exc).split(": ", 1)[-1])
    part10 = len(head) == 132 and head[128:132] == b"DICM"
    dicom_name = path.name.lower().endswith(_DICOM_EXT)
    if not part10 and head[:2] not in _BARE_STARTS:
        # neither Part 10 nor a bare (ACR-NEMA style) data set: not DICOM, or a DICOM file with a damaged start
        return _Unreadable(path, _NO_MARKER) if dicom_name and head else None
    try:
        ds = _dcmread(path, force=not part10)
    except InvalidDicomError:
        return _Unreadable(path, _NO_MARKER) if dicom_name else None
    except Exception as exc:
        if part10 and strict:
            raise CorruptFileError(
                f"{path.name}: its DICOM header cannot be read ({_reason(exc)}); the file is damaged", path
            ) from None
        return _Unreadable(path, _reason(exc)) if part10 or dicom_name else None
    try:
        meta = getattr(ds, "file_meta", None)
        msop = str(getattr(meta, "MediaStorageSOPClassUID", "") or "")
        if msop == DICOMDIR_SOP or "DirectoryRecordSequence" in ds:
            return "dicomdir"
        if not part10 and not ("SOPClassUID" in ds or "Modality" in ds):
            return None  # force-read garbage
        rows = _num(ds.get("Rows"), None, int)
        cols = _num(ds.get("Columns"), None, int)
        for key, n in (("Rows", rows), ("Columns", cols)):
            v = ds.get(key)
            if part10 and v not in (None, "") and not (n and n > 0):
                raise _BadValue(f"its {key} value {str(v)[:40]} is not a positive whole number")
        if not rows or not cols:
            if part10 and _garbage(ds, meta):
                if strict:
                    raise CorruptFileError(
                        f"{path.name}: {_GARBAGE}; the file is damaged: replace it with an intact copy", path
                    )
                return _Unreadable(path, _GARBAGE)
            return "noimage"
        if not part10 and "PixelData" not in ds and "FloatPixelData" not in ds and ds.get("BitsAllocated") is None:
            return None
        frames = _num(ds.get("NumberOfFrames"), 1, int) or 1
        ts = str(getattr(meta, "TransferSyntaxUID", "") or "1.2.840.10008.1.2")
        slope = _num(ds.get("RescaleSlope"), None)
        inter = _num(ds.get("RescaleIntercept"), None)
        rtype = str(ds.get("RescaleType", "") or "")
        ps = _vec(ds.get("PixelSpacing") or [], 2)
        if ps is None:
            ps = _vec(ds.get("ImagerPixelSpacing") or [], 2)
        img = _Image(
            path=path,
            series_uid=str(ds.get("SeriesInstanceUID", "") or ""),
            modality=str(ds.get("Modality", "") or "").upper(),
            description=str(ds.get("SeriesDescription", "") or ""),
            series_number=_num(ds.get("SeriesNumber"), None, int),
            rows=int(rows),
            cols=int(cols),
            frames=int(frames),
            samples=_num(ds.get("SamplesPerPixel"), 1, int) or 1,
            bits_allocated=_num(ds.get("BitsAllocated"), 16, int) or 16,
            bits_stored=_num(ds.get("BitsStored"), None, int) or _num(ds.get("BitsAllocated"), 16, int) or 16,
            pixel_rep=_num(ds.get("PixelRepresentation"), 0, int) or 0,
            photometric=str(ds.get("PhotometricInterpretation", "") or ""),
            transfer_syntax=ts,
            ipp=_vec(ds.get("ImagePositionPatient") or [], 3),
            iop=_vec(ds.get("ImageOrientationPatient") or [], 6),
            pixel_spacing=None if ps is None else (float(ps[0]), float(ps[1])),
            slope=1.0 if slope is None or slope == 0 else slope,
            intercept=0.0 if inter is None else inter,
            has_rescale=slope is not None or inter is not None,
            rescale_type=rtype.upper(),
            instance=_num(ds.get("InstanceNumber"), None, int),
            slice_spacing=_num(ds.get("SpacingBetweenSlices"), None) or _num(ds.get("SliceThickness"), None),
            float_pixels="FloatPixelData" in ds or "DoubleFloatPixelData" in ds,
            ds=ds if frames > 1 else None,
            identity=_identity(ds),
        )
    except CorruptFileError:
        raise
    except Exception as exc:
        if part10 and strict:
            raise CorruptFileError(
                f"{path.name}: its DICOM header holds invalid values ({_reason(exc)}); the file is damaged", path
            ) from None
        return _Unreadable(path, _reason(exc)) if part10 or dicom_name else None
    return img


def _walk(folder: Path, recursive: bool) -> FolderListing:
    """The regular files in ``folder``; FIFOs, devices, sockets and unreadable folders are skipped and named."""
    return list_folder(folder, recursive=recursive, limit=_MAX_SCAN)


def scan_folder_files(folder: Path) -> FolderListing:
    """The regular files under ``folder`` (recursively, hidden ones skipped) in sorted order, and the entries
    skipped without being opened."""
    return _walk(folder, True)


@dataclass
class _Scan:
    images: list[_Image]
    n_files: int
    n_noimage: int
    n_dicomdir: int
    other: list[Path]
    unreadable: list[_Unreadable] = field(default_factory=list)

    def suspects(self, imgs: Sequence[_Image]) -> list[_Unreadable]:
        """Files not taken for DICOM whose size equals that of an image of ``imgs`` (slices with a damaged start?)."""
        sizes = {_size(im.path) for im in imgs}
        return [_Unreadable(p, _NO_MARKER) for p in self.other if _size(p) in sizes]


def _scan_files(files: list[Path], task: Task | None, *, strict: bool = False) -> _Scan:
    images: list[_Image] = []
    n_noimage = n_dir = 0
    other: list[Path] = []
    unreadable: list[_Unreadable] = []
    for n, p in enumerate(files):
        if task is not None and n % 8 == 0:
            task.report(n / max(len(files), 1), f"Scanning DICOM files ({n} of {len(files)})")
        h = _header(p, strict=strict)
        if isinstance(h, _Image):
            images.append(h)
        elif isinstance(h, _Unreadable):
            unreadable.append(h)
        elif h == "noimage":
            n_noimage += 1
        elif h == "dicomdir":
            n_dir += 1
        else:
            other.append(p)
    return _Scan(images, len(files), n_noimage, n_dir, other, unreadable)


def _unreadable_text(files: Sequence[_Unreadable]) -> str:
    """``'a.dcm could not be read (why)'`` or ``'3 files could not be read (a.dcm: why; ...)'``."""
    if len(files) == 1:
        return f"{files[0].path.name} could not be read ({files[0].reason})"
    listed = "; ".join(f"{u.path.name}: {u.reason}" for u in files[:4]) + ("; ..." if len(files) > 4 else "")
    return f"{len(files)} files could not be read ({listed})"


def _group(images: list[_Image], where: str) -> dict[str, list[_Image]]:
    groups: dict[str, list[_Image]] = {}
    for im in images:
        groups.setdefault(im.series_uid or f"(no SeriesInstanceUID in {where})", []).append(im)
    return groups


def _problem(imgs: list[_Image]) -> str:
    """Why a series cannot be a volume ('' when it probably can)."""
    if len(imgs) == 1:
        return "" if imgs[0].frames > 1 else "a single 2-D image"
    if any(im.frames > 1 for im in imgs):
        return "multi-frame files together with other images"
    if len({(im.rows, im.cols) for im in imgs}) > 1:
        return "images of different sizes"
    iops = [im.iop for im in imgs if im.iop is not None]
    if iops and any(np.max(np.abs(o - iops[0])) > 1e-3 for o in iops):
        return "images of different orientations (e.g. a localizer)"
    return ""


def _info(uid: str, imgs: list[_Image]) -> DicomSeriesInfo:
    first = imgs[0]
    n = first.frames if len(imgs) == 1 else len(imgs)
    return DicomSeriesInfo(
        uid=uid,
        description=first.description,
        modality=first.modality,
        n_slices=n,
        shape=(first.cols, first.rows, n),
        number=first.series_number,
        problem=_problem(imgs),
        files=tuple(str(im.path) for im in imgs),
    )


def _sort_infos(infos: list[DicomSeriesInfo]) -> list[DicomSeriesInfo]:
    return sorted(infos, key=lambda s: (s.number is None, s.number or 0, s.description, s.uid))


def dicomdir_files(path: Path) -> FolderListing:
    """Regular files referenced by the image records of a DICOMDIR; referenced FIFOs, devices and sockets are
    skipped (never opened) and named."""
    try:
        ds = _dcmread(path, force=True, pixels=True)
        records = ds.DirectoryRecordSequence
    except Exception as exc:
        raise CorruptFileError(
            f"{path.name}: this DICOMDIR cannot be read ({type(exc).__name__}: {exc}); open the folder of the "
            "series instead",
            path,
        ) from None
    out = FolderListing([])
    for rec in records:
        ref = rec.get("ReferencedFileID")
        if not ref:
            continue
        parts = [ref] if isinstance(ref, str) else list(ref)
        try:
            p = path.parent.joinpath(*[str(x) for x in parts])
            if p.is_file():
                out.files.append(p)
            elif special_kind(p):
                out.skipped.append(f"{p.relative_to(path.parent)} ({special_kind(p)})")
        except (ValueError, OSError):  # a damaged record (NUL characters, absurd names)
            continue
    return out


def list_dicom_series(folder: str | os.PathLike) -> list[DicomSeriesInfo]:
    """List the DICOM series in a folder (searched recursively) or referenced by a DICOMDIR file.

    Parameters
    ----------
    folder : path-like
        A folder, or a DICOMDIR file.

    Returns
    -------
    list of DicomSeriesInfo
        Sorted by SeriesNumber; empty when there are no DICOM images.
    """
    p = Path(folder)
    if not str(folder).strip():
        raise ValueError(
            f"`folder` is empty ({str(folder)!r}); give a folder or a DICOMDIR file ('.' for the current one)"
        )
    is_dir = stat.S_ISDIR(stat_path(p).st_mode)
    if not is_dir:
        check_regular_file(p, what="give a folder or a DICOMDIR file")
    files = (_walk(p, True) if is_dir else dicomdir_files(p)).files
    scan = _scan_files(files, None)
    return _sort_infos([_info(uid, imgs) for uid, imgs in _group(scan.images, p.name).items()])


# ------------------------------------------------------------------------------------------- choosing
def plan_dicom_files(
    files: list[Path] | FolderListing,
    where: Path,
    name: str,
    series_uid: str | None,
    task: Task,
    *,
    from_dicomdir: bool = False,
) -> ReadPlan:
    """Plan the read of the series ``series_uid`` (or the only volume-like one) among ``files`` (a list, or a
    folder listing whose skipped entries are named in the error or a warning)."""
    skipped_note = skipped_reason = ""
    if isinstance(files, FolderListing):
        skipped_note, skipped_reason = files.note(name), files.reason()
        files = files.files
    task.stage(0.0, 0.15)
    scan = _scan_files(files, task)
    task.stage(0.15, 1.0)
    groups = _group(scan.images, where.name)
    if not groups:
        if scan.unreadable:
            raise CorruptFileError(
                f"{name}: holds no readable DICOM image: {_unreadable_text(scan.unreadable)}; replace the damaged "
                "files with intact copies",
                scan.unreadable[0].path,
            )
        if scan.n_noimage:
            raise NotAVolumeError(
                f"{name}: holds {scan.n_noimage} DICOM file(s) but none is an image (no rows, columns or pixel data: "
                "reports, structured data or a DICOMDIR); open the folder of an image series",
                where,
            )
        what = (
            "lists no image files"
            if from_dicomdir
            else f"holds no DICOM images ({fmt_int(scan.n_files)} files looked at)"
        )
        if skipped_reason:
            what += f"; {skipped_reason}"
        hint = ""
        vols = [p for p in scan.other if _known_volume_name(p.name)]
        if vols:
            hint = f"; it holds {vols[0].name}: open that file"
        elif scan.other and len({_size(p) for p in scan.other}) == 1:
            hint = "; if its files are headerless raw slices, give the raw parameters (shape, dtype, byte order)"
        from ._errors import RawParamsRequiredError

        if "raw parameters" in hint:
            sz = _size(scan.other[0])
            raise RawParamsRequiredError(
                f"{name}: {what}{hint} (each file has {fmt_int(sz)} bytes{_square_hint(sz)})",
                where,
                hint={"n_files": len(scan.other), "file_bytes": sz},
            )
        raise UnsupportedFormatError(f"{name}: {what}{hint}", where)
    infos = _sort_infos([_info(uid, imgs) for uid, imgs in groups.items()])
    if series_uid is not None:
        if series_uid not in groups:
            listed = "; ".join(f"{s.uid} {s.label}" for s in infos[:8])
            raise InvalidSelectionError(f"{name}: has no DICOM series with UID {series_uid}; it holds: {listed}", where)
        uid = series_uid
    else:
        usable = [s for s in infos if not s.problem]
        if len(usable) > 1:
            listed = "; ".join(f"{s.label} UID {s.uid}" for s in usable[:8]) + (" ..." if len(usable) > 8 else "")
            uid = usable[0].uid
            raise MultipleSeriesError(
                f"{name}: holds {len(usable)} DICOM series that could be volumes: {listed}; choose one by its UID, "
                f"e.g. series_uid='{uid}' in Python, --series {uid} with fvr render",
                where,
                series=infos,
            )
        if len(usable) == 1:
            uid = usable[0].uid
        elif len(infos) == 1:
            uid = infos[0].uid
        else:
            listed = "; ".join(s.label for s in infos[:8])
            raise NotAVolumeError(
                f"{name}: none of its {len(infos)} DICOM series is a 3-D volume ({listed}); open a folder with a "
                "stack of slices",
                where,
            )
    imgs = groups[uid]
    if len(infos) > 1:  # say which series of the folder this is (title, messages, recent files)
        chosen = next(s for s in infos if s.uid == uid)
        label = chosen.description.strip() or (f"series {chosen.number}" if chosen.number is not None else uid)
        name = f"{name} · {label}"
    plan = plan_series(imgs, name, where, task, skipped=scan.unreadable, suspects=scan.suspects(imgs))
    if skipped_note:
        plan.warnings.append(skipped_note)
    others = [s.label for s in infos if s.uid != uid]
    if others:
        plan.meta["other_series"] = others
    plan.meta["series_uid"] = uid
    return plan


def plan_dicom_file(path: Path, name: str, series_uid: str | None, task: Task) -> ReadPlan:
    """A single DICOM file: a multi-frame volume, a DICOMDIR, or one slice of a series in its folder."""
    h = _header(path, strict=True)
    if h == "dicomdir":
        files = dicomdir_files(path)
        return plan_dicom_files(files, path, name, series_uid, task, from_dicomdir=True)
    if h == "noimage":
        raise NotAVolumeError(
            f"{name}: is a DICOM file without an image (no rows, columns or pixel data); open an image series", path
        )
    if isinstance(h, _Unreadable):
        raise UnsupportedFormatError(
            f"{name}: is not a DICOM file pydicom can read ({h.reason}); replace it with an intact copy, or open "
            "the folder of its series",
            path,
        )
    if not isinstance(h, _Image):
        raise UnsupportedFormatError(f"{name}: is not a DICOM file pydicom can read", path)
    if h.frames > 1:
        if series_uid is not None and series_uid != h.series_uid:
            raise InvalidSelectionError(f"{name}: belongs to series {h.series_uid}, not {series_uid}", path)
        return plan_series([h], name, path, task)
    # a single slice: open its series when the other slices are next to it
    task.stage(0.0, 0.15)
    listing = _walk(path.parent, False)
    sib = _scan_files([p for p in listing.files if p != path], task)
    task.stage(0.15, 1.0)
    same = [im for im in sib.images if im.series_uid == h.series_uid and h.series_uid]
    if same:
        imgs = [h] + same
        plan = plan_series(
            imgs, path.parent.name, path.parent, task, skipped=sib.unreadable, suspects=sib.suspects(imgs)
        )
        if listing.skipped:
            plan.warnings.append(listing.note(path.parent.name))
        plan.meta["opened_from_file"] = str(path)
        return plan
    raise NotAVolumeError(
        f"{name}: is a single 2-D DICOM image ({h.cols}x{h.rows}), not a volume, and no other slice of its series "
        "is in the same folder; open the folder that holds the whole series",
        path,
    )


def _known_volume_name(n: str) -> bool:
    n = n.lower()
    return n.endswith((".nrrd", ".nhdr", ".nii", ".nii.gz", ".mha", ".mhd", ".npy", ".npz"))


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except OSError:
        return -1


def _square_hint(size: int) -> str:
    square = square_slice(size)
    return "" if square is None else f", e.g. {square[0]}x{square[0]} {8 * square[1]}-bit per slice"


# ------------------------------------------------------------------------------------------- geometry
def _stored_dtype(im: _Image, name: str, path: Path) -> np.dtype:
    if im.samples != 1:
        raise UnsupportedDataTypeError(
            f"{name}: holds colour images ({im.samples} samples per pixel, {im.photometric}); only grey-value "
            "volumes can be rendered",
            path,
        )
    if im.float_pixels:
        return np.dtype(np.float32 if im.bits_allocated == 32 else np.float64)
    if im.bits_allocated not in (1, 8, 16, 32):
        raise UnsupportedDataTypeError(f"{name}: holds {im.bits_allocated}-bit pixels, which are not supported", path)
    size = max(im.bits_allocated, 8) // 8
    return np.dtype(f"{'i' if im.pixel_rep == 1 else 'u'}{size}")


def _out_dtype(stored: np.dtype, slopes: list[float], inters: list[float]) -> np.dtype:
    if all(s == 1 for s in slopes) and all(b == 0 for b in inters):
        return stored
    if stored.kind == "f" or not all(float(s).is_integer() and float(b).is_integer() for s, b in zip(slopes, inters)):
        return np.dtype(np.float32)
    return np.dtype(np.int16) if stored.itemsize <= 2 else np.dtype(np.int32)


def _check_decoder(ts: str, name: str, path: Path) -> str:
    """``'pydicom'`` or ``'gdcm'``: who can decode transfer syntax ``ts``; raise when nobody can."""
    from pydicom.pixels import get_decoder
    from pydicom.uid import UID

    uid = UID(ts)
    try:
        if get_decoder(uid).is_available:
            return "pydicom"
    except NotImplementedError:
        pass
    if _gdcm_available():
        return "gdcm"
    raise UnsupportedFormatError(
        f"{name}: its pixel data use the transfer syntax '{uid.name}' ({ts}), which no installed decoder handles; "
        "install one (e.g. pylibjpeg-libjpeg or python-gdcm) or convert the files to uncompressed DICOM "
        "(gdcmconv --raw, dcmdjpeg)",
        path,
    )


def _gdcm_available() -> bool:
    try:
        import SimpleITK as sitk

        return "GDCMImageIO" in sitk.ImageFileReader().GetRegisteredImageIOs()
    except (ImportError, AttributeError, RuntimeError):
        return False


def _row_col(iop: np.ndarray | None, name: str, notes: list[str], warns: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Unit row and column directions from ImageOrientationPatient; L and P (axial) when it is missing or zero."""
    axial = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    if iop is None:
        notes.append("no ImageOrientationPatient: axes L, P, S assumed")
        return axial
    nr, nc = float(np.linalg.norm(iop[:3])), float(np.linalg.norm(iop[3:]))
    if nr < 1e-6 or nc < 1e-6:
        values = "\\".join(f"{v:g}" for v in iop)
        warns.append(
            f"{name}: its ImageOrientationPatient ({values}) is invalid (a direction of length 0); an axial "
            "orientation (rows along L, columns along P) was assumed, so the volume may be shown rotated: fix the "
            "header's ImageOrientationPatient"
        )
        notes.append("invalid ImageOrientationPatient: axes L, P, S assumed")
        return axial
    return iop[:3] / nr, iop[3:] / nc


def plan_series(
    imgs: list[_Image],
    name: str,
    where: Path,
    task: Task,
    *,
    skipped: Sequence[_Unreadable] = (),
    suspects: Sequence[_Unreadable] = (),
) -> ReadPlan:
    """Check a series' geometry and plan reading its pixels.

    ``skipped``: files next to the series that look like DICOM but could not be read (named in the errors a
    missing slice causes, else in a warning); ``suspects``: other unreadable files of a slice's size (named in
    those errors only).
    """
    first = imgs[0]
    if len(imgs) == 1 and first.frames > 1:
        return _plan_multiframe(first, name, task)
    if len(imgs) == 1:
        lost = f" ({_unreadable_text([*skipped, *suspects])})" if skipped or suspects else ""
        raise NotAVolumeError(
            f"{name}: its series holds a single 2-D image ({first.cols}x{first.rows}){lost}, not a volume; open a "
            "series with several slices",
            first.path,
        )
    prob = _problem(imgs)
    if prob:
        raise InconsistentSeriesError(
            f"{name}: the series {first.description or first.series_uid} mixes {prob[:1].lower() + prob[1:]}, so "
            "its images do not form one volume; choose another series",
            where,
        )
    stored = _stored_dtype(first, name, first.path)
    for im in imgs:
        _check_pixel_bytes(im, name)
    for im in imgs[1:]:
        if _stored_dtype(im, name, im.path) != stored:
            raise InconsistentSeriesError(f"{name}: its images store pixels of different types; not one volume", where)
    notes: list[str] = []
    warns: list[str] = []
    spacing_warns: list[str] = []  # dropped when the caller gives the spacing
    row, col = _row_col(first.iop, name, notes, warns)
    normal = np.cross(row, col)
    if np.linalg.norm(normal) < 1e-6:
        raise CorruptFileError(
            f"{name}: its ImageOrientationPatient rows and columns are parallel; the header is damaged", where
        )
    normal /= np.linalg.norm(normal)
    have_pos = [im.ipp is not None for im in imgs]
    if all(have_pos):
        proj = np.array([float(im.ipp @ normal) for im in imgs])
        order = sorted(range(len(imgs)), key=lambda n: (proj[n], imgs[n].instance or 0))
        imgs = [imgs[n] for n in order]
        pos = np.array([im.ipp for im in imgs])
        p = proj[order]
        gaps = np.diff(p)
        if np.any(np.abs(gaps) < 1e-4):
            dup = int(np.sum(np.abs(gaps) < 1e-4))
            raise InconsistentSeriesError(
                f"{name}: {dup + 1} or more of its {len(imgs)} images lie at the same position (several echoes, "
                "phases or time points?), so they do not form one volume; split the series by acquisition first",
                where,
            )
        step = (pos[-1] - pos[0]) / (len(imgs) - 1)
        dk = float(np.linalg.norm(step))
        dev = np.linalg.norm(pos - (pos[0] + np.arange(len(imgs))[:, None] * step), axis=1)
        if np.max(dev) > max(0.05, 0.1 * dk):
            irregular = f"gaps from {np.min(gaps):.3g} to {np.max(gaps):.3g} mm between {len(imgs)} slices"
            missing = [*skipped, *suspects]
            if missing:
                one = len(missing) == 1
                raise InconsistentSeriesError(
                    f"{name}: {_unreadable_text(missing)}, and without {'it' if one else 'them'} the slice spacing is "
                    f"irregular ({irregular}); replace {'it with an intact copy' if one else 'them with intact copies'}"
                    " (or remove the file if it is not a slice of this series)",
                    missing[0].path,
                )
            raise InconsistentSeriesError(
                f"{name}: its slice spacing is irregular ({irregular}: missing slices or several stacks?), so the "
                "slices do not form a regular volume; open a complete series",
                where,
            )
        kdir = step / dk
        origin = pos[0]
        if abs(float(kdir @ normal)) < 0.9999:
            notes.append("slices are sheared (gantry tilt): the k axis is not perpendicular to them")
    else:
        if any(have_pos):
            raise InconsistentSeriesError(
                f"{name}: only some of its images have ImagePositionPatient; not one volume", where
            )
        imgs = sorted(imgs, key=lambda im: (im.instance or 0, str(im.path)))
        dk = first.slice_spacing or 1.0
        kdir = normal
        origin = np.zeros(3)
        warns.append(
            f"{name}: its images have no ImagePositionPatient; slices ordered by InstanceNumber, {dk:g} mm apart"
        )
    if first.pixel_spacing is None:
        si = sj = 1.0
        spacing_warns.append(f"{name}: its images have no PixelSpacing; 1 mm pixels assumed")
    else:
        sj, si = first.pixel_spacing
    axes = np.stack([row * si, col * sj, kdir * dk], axis=1)
    spacing, direction = geometry_from_axes(name, axes, where)
    if skipped:
        warns.append(
            f"{name}: {_unreadable_text(skipped)} and {'was' if len(skipped) == 1 else 'were'} left out; the volume "
            f"holds the other {len(imgs)} slices: replace the damaged file(s) with intact copies (or remove them)"
        )
    slopes = [im.slope for im in imgs]
    inters = [im.intercept for im in imgs]
    out_dtype = _out_dtype(stored, slopes, inters)
    tss = {im.transfer_syntax for im in imgs}
    decoders = {ts: _check_decoder(ts, name, first.path) for ts in tss}
    shape = (first.cols, first.rows, len(imgs))
    modality = "MR" if first.modality in ("MR", "MRI") else first.modality
    units = ""
    if modality == "CT" and first.has_rescale and first.rescale_type in ("", "HU"):
        units = "HU"

    def read(sel: Selection, task: Task) -> np.ndarray:
        return _read_slices(imgs, sel, out_dtype, decoders, name, task)

    return ReadPlan(
        path=where,
        name=name,
        shape=shape,
        dtype=out_dtype,
        read=read,
        spacing=spacing,
        origin=origin,
        direction=direction,
        modality=modality,
        units=units,
        units_known=True,
        format="DICOM",
        meta={
            "format": "DICOM",
            "series_description": first.description,
            "series_number": first.series_number,
            "dicom_identity": dict(first.identity),
            "transfer_syntaxes": sorted(tss),
            "rescale": (slopes[0], inters[0]),
            "rescale_type": first.rescale_type,
            "files": (
                [str(im.path) for im in imgs] if len(imgs) <= 16 else [str(imgs[0].path), "...", str(imgs[-1].path)]
            ),
            "geometry_notes": notes,
            "photometric": first.photometric,
        },
        warnings=warns,
        spacing_warnings=spacing_warns,
        extra_bytes=lambda sel: 0,  # slice by slice
    )


def _decode(
    path: Path, decoder: str, name: str, ts: str, rows: int, cols: int, index: int | None = None
) -> tuple[np.ndarray, bool]:
    """Pixel values of a frame as stored (``rescaled=False``), or as GDCM rescaled them (``True``)."""
    if decoder == "gdcm":
        import SimpleITK as sitk

        try:
            r = sitk.ImageFileReader()
            r.SetImageIO("GDCMImageIO")
            r.SetFileName(str(path))
            with native_stderr():  # GDCM's warnings would reach the terminal
                arr = sitk.GetArrayFromImage(r.Execute())
        except RuntimeError as exc:
            from ._itk import itk_reason

            raise CorruptFileError(
                f"{name}: the pixel data of {path.name} cannot be decoded ({itk_reason(exc)})", path
            ) from None
        arr = arr.reshape(-1, rows, cols)
        return arr[0 if index is None else index], True
    from pydicom.pixels import pixel_array

    try:
        arr = pixel_array(str(path), index=index)
    except (NotImplementedError, RuntimeError) as exc:
        raise UnsupportedFormatError(
            f"{name}: the pixel data of {path.name} cannot be decoded ({exc}); convert the files to uncompressed "
            "DICOM (gdcmconv --raw)",
            path,
        ) from None
    except Exception as exc:
        raise CorruptFileError(
            f"{name}: the pixel data of {path.name} are damaged or truncated ({type(exc).__name__}: {exc})", path
        ) from None
    if arr.shape != (rows, cols):
        raise CorruptFileError(
            f"{name}: {path.name} decodes to {arr.shape} pixels instead of {rows}x{cols}; the file is damaged", path
        )
    return arr, False


_I64 = np.iinfo(np.int64)


def _max_value() -> float:
    """The largest magnitude of a value the renderer accepts (its value guard); 32-bit float range without it."""
    try:
        from ..renderer import MAX_ABS_VALUE

        return float(MAX_ABS_VALUE)
    except (ImportError, AttributeError, TypeError, ValueError):  # pragma: no cover - the guard moved
        return float(np.finfo(np.float32).max)


def _rescale(plane: np.ndarray, slope: float, inter: float, name: str, path: Path) -> np.ndarray:
    """``plane * slope + intercept``: exactly in int64 when whole-number tags map the plane's actual range
    into int64, else in float64; refuses results that are not finite or beyond the renderer's value guard."""
    if plane.size == 0:
        return plane
    lo, hi = plane.min(), plane.max()
    whole = plane.dtype.kind in "iu" and float(slope).is_integer() and float(inter).is_integer()
    if whole:
        s, b = int(slope), int(inter)
        ends = (int(lo) * s + b, int(hi) * s + b)  # Python integers: exact, they cannot wrap
        if _I64.min <= s <= _I64.max and _I64.min <= b <= _I64.max and _I64.min <= min(ends) and max(ends) <= _I64.max:
            return plane.astype(np.int64) * np.int64(s) + np.int64(b)
    with np.errstate(over="ignore", invalid="ignore"):
        ends_f = (float(lo) * slope + inter, float(hi) * slope + inter)
        limit = _max_value()
        finite = all(np.isfinite(ends_f))
        if not finite or max(abs(e) for e in ends_f) > limit:
            into = (
                f"{min(ends_f):.3g}..{max(ends_f):.3g}, beyond the +-{limit:.3g} the renderer accepts"
                if finite
                else "values that are not finite numbers"
            )
            raise CorruptFileError(
                f"{name}: {path.name} has RescaleSlope {slope:g} and RescaleIntercept {inter:g}, which turn its stored "
                f"values {lo}..{hi} into {into}; the rescale tags are damaged: fix RescaleSlope (0028,1053) and "
                "RescaleIntercept (0028,1052)",
                path,
            )
        return plane.astype(np.float64) * slope + inter


def _store(
    out: np.ndarray, kk: int, plane: np.ndarray, slope: float, inter: float, rescaled: bool, name: str, path: Path
) -> np.ndarray:
    """Put rescaled ``plane`` (i, j) into ``out[:, :, kk]``; widens ``out`` when the values do not fit."""
    if not rescaled and (slope != 1 or inter != 0):
        vals = _rescale(plane, slope, inter, name, path)
    else:
        vals = plane
    if out.dtype.kind in "iu" and vals.size:
        lo, hi = vals.min(), vals.max()
        info = np.iinfo(out.dtype)
        if lo < info.min or hi > info.max:
            wider = np.int32 if lo >= np.iinfo(np.int32).min and hi <= np.iinfo(np.int32).max else np.float64
            out = out.astype(wider, order="F")
    out[:, :, kk] = vals
    return out


def _read_slices(
    imgs: list[_Image], sel: Selection, out_dtype: np.dtype, decoders: dict, name: str, task: Task
) -> np.ndarray:
    isl, jsl, _ = sel.slices()
    ks = sel.axis_indices(2)
    out = np.empty(sel.out_shape, dtype=out_dtype, order="F")
    for kk, k in enumerate(ks):
        task.report(kk / len(ks), f"Reading slice {kk + 1} of {len(ks)}")
        im = imgs[k]
        arr, rescaled = _decode(im.path, decoders[im.transfer_syntax], name, im.transfer_syntax, im.rows, im.cols)
        if arr.ndim != 2 or arr.shape != (im.rows, im.cols):
            raise CorruptFileError(f"{name}: {im.path.name} has {arr.shape} pixels, not {im.rows}x{im.cols}", im.path)
        out = _store(out, kk, arr[jsl, isl].T, im.slope, im.intercept, rescaled, name, im.path)
    task.report(1.0, f"Read {len(ks)} slices")
    return out


# ----------------------------------------------------------------------------------------- multi-frame
def _fg(ds, seq: str, attr: str, frame: int):
    """An attribute from per-frame functional groups, else shared ones, else the top level."""
    for groups, idx in (
        (ds.get("PerFrameFunctionalGroupsSequence"), frame),
        (ds.get("SharedFunctionalGroupsSequence"), 0),
    ):
        try:
            item = groups[idx]
            sub = item.get(seq)
            if sub:
                v = sub[0].get(attr)
                if v is not None:
                    return v
        except (IndexError, TypeError, AttributeError, KeyError):
            continue
    return ds.get(attr)


_UNCOMPRESSED = {"1.2.840.10008.1.2", "1.2.840.10008.1.2.1", "1.2.840.10008.1.2.2"}


def _check_pixel_bytes(im: _Image, name: str) -> None:
    """Refuse headers whose Rows x Columns x NumberOfFrames cannot fit in the file (damaged or truncated)."""
    try:
        size = im.path.stat().st_size
    except OSError:
        return
    bits = max(im.bits_allocated, 1)
    need = im.rows * im.cols * im.frames * im.samples * bits // 8
    if im.transfer_syntax in _UNCOMPRESSED and need > size:
        raise SizeMismatchError(
            f"{name}: {im.path.name} declares {im.frames} frame(s) of {im.cols}x{im.rows} {bits}-bit pixels "
            f"({fmt_int(need)} bytes) but the file has only {fmt_int(size)} bytes; it is truncated or its header is "
            "damaged",
            im.path,
            expected=need,
            actual=size,
        )
    if im.frames > size:
        raise CorruptFileError(
            f"{name}: {im.path.name} declares {fmt_int(im.frames)} frames, more than its {fmt_int(size)} bytes can "
            "hold; its NumberOfFrames is damaged",
            im.path,
        )


def _plan_multiframe(im: _Image, name: str, task: Task) -> ReadPlan:
    ds = im.ds
    n = im.frames
    stored = _stored_dtype(im, name, im.path)
    _check_pixel_bytes(im, name)
    try:
        per_frame = ds.get("PerFrameFunctionalGroupsSequence")
        n_items = None if per_frame is None else len(per_frame)
    except Exception:
        n_items = None
    if n_items not in (None, 0, n):
        raise CorruptFileError(
            f"{name}: declares {n} frames but describes {n_items} in its per-frame functional groups; the file is "
            "damaged",
            im.path,
        )
    notes: list[str] = []
    warns: list[str] = []
    spacing_warns: list[str] = []  # dropped when the caller gives the spacing
    iop = _vec(_fg(ds, "PlaneOrientationSequence", "ImageOrientationPatient", 0) or [], 6)
    ps = _vec(_fg(ds, "PixelMeasuresSequence", "PixelSpacing", 0) or [], 2)
    positions = [_vec(_fg(ds, "PlanePositionSequence", "ImagePositionPatient", f) or [], 3) for f in range(n)]
    slopes = [_num(_fg(ds, "PixelValueTransformationSequence", "RescaleSlope", f), 1.0) or 1.0 for f in range(n)]
    inters = [_num(_fg(ds, "PixelValueTransformationSequence", "RescaleIntercept", f), 0.0) for f in range(n)]
    rtype = str(_fg(ds, "PixelValueTransformationSequence", "RescaleType", 0) or "").upper()
    has_rescale = _fg(ds, "PixelValueTransformationSequence", "RescaleIntercept", 0) is not None
    row, col = _row_col(iop, name, notes, warns)
    normal = np.cross(row, col)
    if np.linalg.norm(normal) < 1e-6:
        raise CorruptFileError(
            f"{name}: its ImageOrientationPatient rows and columns are parallel; the header is damaged", im.path
        )
    normal /= np.linalg.norm(normal)
    if all(p is not None for p in positions):
        proj = np.array([float(p @ normal) for p in positions])
        order = [int(x) for x in np.argsort(proj, kind="stable")]
        pos = np.array([positions[f] for f in order])
        gaps = np.diff(proj[order])
        if np.any(np.abs(gaps) < 1e-4):
            raise InconsistentSeriesError(
                f"{name}: several of its {n} frames lie at the same position (a time series or several echoes?), "
                "so they do not form one volume",
                im.path,
            )
        step = (pos[-1] - pos[0]) / (n - 1)
        dk = float(np.linalg.norm(step))
        dev = np.linalg.norm(pos - (pos[0] + np.arange(n)[:, None] * step), axis=1)
        if np.max(dev) > max(0.05, 0.1 * dk):
            raise InconsistentSeriesError(
                f"{name}: its frames are irregularly spaced (gaps {np.min(gaps):.3g} to {np.max(gaps):.3g} mm); not "
                "a regular volume",
                im.path,
            )
        kdir, origin = step / dk, pos[0]
    else:
        order = list(range(n))
        dk = (
            _num(_fg(ds, "PixelMeasuresSequence", "SpacingBetweenSlices", 0), None)
            or _num(_fg(ds, "PixelMeasuresSequence", "SliceThickness", 0), None)
            or 1.0
        )
        kdir, origin = normal, np.zeros(3)
        warns.append(
            f"{name}: its frames have no ImagePositionPatient; frames kept in file order, {dk:g} mm apart, origin 0"
        )
    if ps is None:
        si = sj = 1.0
        spacing_warns.append(f"{name}: it has no PixelSpacing; 1 mm pixels assumed")
    else:
        sj, si = float(ps[0]), float(ps[1])
    spacing, direction = geometry_from_axes(name, np.stack([row * si, col * sj, kdir * dk], axis=1), im.path)
    out_dtype = _out_dtype(stored, slopes, inters)
    decoder = _check_decoder(im.transfer_syntax, name, im.path)
    modality = "MR" if im.modality in ("MR", "MRI") else im.modality
    units = "HU" if modality == "CT" and has_rescale and rtype in ("", "HU") else ""
    shape = (im.cols, im.rows, n)

    def read(sel: Selection, task: Task) -> np.ndarray:
        isl, jsl, _ = sel.slices()
        ks = sel.axis_indices(2)
        out = np.empty(sel.out_shape, dtype=out_dtype, order="F")
        frames = [order[k] for k in ks]
        if decoder == "gdcm":
            planes = None
        else:
            from pydicom.pixels import iter_pixels

            try:
                planes = iter_pixels(str(im.path), indices=frames)
            except Exception as exc:
                raise CorruptFileError(
                    f"{name}: its pixel data cannot be read ({type(exc).__name__}: {exc})", im.path
                ) from None
        for kk, f in enumerate(frames):
            task.report(kk / len(frames), f"Reading frame {kk + 1} of {len(frames)}")
            if planes is None:
                arr, rescaled = _decode(im.path, "gdcm", name, im.transfer_syntax, im.rows, im.cols, index=f)
            else:
                try:
                    arr, rescaled = next(planes), False
                except StopIteration:
                    raise CorruptFileError(f"{name}: holds fewer frames than NumberOfFrames ({n})", im.path) from None
                except Exception as exc:
                    raise CorruptFileError(
                        f"{name}: its pixel data are damaged or truncated ({type(exc).__name__}: {exc})", im.path
                    ) from None
            if arr.shape != (im.rows, im.cols):
                raise CorruptFileError(f"{name}: a frame has {arr.shape} pixels, not {im.rows}x{im.cols}", im.path)
            out = _store(out, kk, arr[jsl, isl].T, slopes[f], inters[f], rescaled, name, im.path)
        task.report(1.0, f"Read {len(frames)} frames")
        return out

    return ReadPlan(
        path=im.path,
        name=name,
        shape=shape,
        dtype=out_dtype,
        read=read,
        spacing=spacing,
        origin=origin,
        direction=direction,
        modality=modality,
        units=units,
        units_known=True,
        format="DICOM multi-frame",
        meta={
            "format": "DICOM multi-frame",
            "series_description": im.description,
            "series_number": im.series_number,
            "dicom_identity": dict(im.identity),
            "series_uid": im.series_uid,
            "transfer_syntaxes": [im.transfer_syntax],
            "rescale": (slopes[0], inters[0]),
            "rescale_type": rtype,
            "geometry_notes": notes,
        },
        warnings=warns,
        spacing_warnings=spacing_warns,
        extra_bytes=lambda sel: 0,  # frame by frame
    )
