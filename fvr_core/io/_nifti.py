"""NIfTI-1/2 (``.nii``, ``.nii.gz``, ``.hdr``/``.img`` pairs) through nibabel.

Geometry: nibabel's best affine (sform, else qform, else pixdim) maps (i, j, k) to RAS mm; LPS is that with the
first two rows negated. Its columns are ``direction * spacing`` (oblique and non-orthogonal ones kept).
"""

from __future__ import annotations

import gzip
import math
import os
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ._common import (
    ReadPlan,
    Selection,
    Task,
    check_min_size,
    check_regular_file,
    fmt_shape,
    geometry_from_axes,
    modality_from_text,
    permission_denied,
    squeeze_to_3d,
    volume_dtype,
)
from ._errors import CorruptFileError, NotAVolumeError, SizeMismatchError, UnsupportedFormatError
from ._quiet import nibabel_log

_RAS_TO_LPS = np.diag([-1.0, -1.0, 1.0, 1.0])
_UNIT_MM = {"meter": 1000.0, "mm": 1.0, "micron": 1e-3, "unknown": 1.0}


def _wrap_read_error(exc: BaseException, name: str, path: Path) -> Exception:
    text = str(exc)
    if isinstance(exc, (EOFError, gzip.BadGzipFile, zlib.error)) or "ompressed file ended" in text:
        return CorruptFileError(
            f"{name}: its compressed data end early or are damaged ({type(exc).__name__}: {text}); the file is "
            "truncated (an interrupted download or copy?)",
            path,
        )
    if "too small" in text or "mmap length" in text or "requested" in text or "buffer" in text:
        return SizeMismatchError(
            f"{name}: holds fewer voxel bytes than its header describes ({text}); the file is truncated", path
        )
    return CorruptFileError(
        f"{name}: its voxel data cannot be read ({type(exc).__name__}: {text}); the file is damaged", path
    )


def _n_nonfinite(a: np.ndarray) -> int:
    return 0 if a.dtype.kind in "iub" else int(a.size - np.count_nonzero(np.isfinite(a)))


def _companions(path: Path) -> list[Path]:
    """The other file of a ``.hdr``/``.img`` pair (either case), when it is there."""
    low = path.name.lower()
    for a, b in ((".hdr.gz", ".img.gz"), (".img.gz", ".hdr.gz"), (".hdr", ".img"), (".img", ".hdr")):
        if low.endswith(a):
            stem = path.name[: -len(a)]
            return [c for c in (path.with_name(stem + b), path.with_name(stem + b.upper())) if os.path.lexists(c)]
    return []


def plan_nifti(path: Path, name: str) -> ReadPlan:
    """Read the header of a NIfTI (or Analyze) image and plan the read of its voxels."""
    import nibabel as nib
    from nibabel.filebasedimages import ImageFileError

    check_regular_file(path, name)  # nibabel opens by name: never a FIFO or a device
    for other in _companions(path):
        check_regular_file(other, f"{name}: its paired file {other.name}")

    # nibabel logs its header checks to stderr; a failed check is in the exception, a repair becomes a warning
    with nibabel_log() as log:
        try:
            img: Any = nib.load(str(path), keep_file_open=True)  # a Nifti1/Nifti2/Analyze image
        except ImageFileError as exc:
            raise UnsupportedFormatError(f"{name}: is not a NIfTI image nibabel can read ({exc})", path) from None
        except PermissionError as exc:  # a file of the pair that may not be read
            where = Path(exc.filename or path)
            raise permission_denied(where, name if where == path else f"{name}: its paired file {where.name}") from None
        except FileNotFoundError as exc:
            raise CorruptFileError(
                f"{name}: a file of the image is missing ({exc.filename}); put it next to {name}", path
            ) from None
        except Exception as exc:
            raise CorruptFileError(
                f"{name}: its NIfTI header cannot be read ({type(exc).__name__}: {exc}); the file is damaged or "
                "truncated",
                path,
            ) from None
        try:
            shape = tuple(int(s) for s in img.shape)
            hdr = img.header
            file_dtype = np.dtype(img.get_data_dtype())
        except Exception as exc:
            raise CorruptFileError(f"{name}: its NIfTI header is invalid ({type(exc).__name__}: {exc})", path) from None
    warns = [
        f"{name}: its NIfTI header is damaged and was repaired while reading ({line}); re-save the file to fix it"
        for line in dict.fromkeys(log.lines)
    ]
    if len(shape) < 3:
        squeeze_to_3d(name, shape, path, what="NIfTI")  # raises: 1-D or 2-D
    if len(shape) > 3 and any(s > 1 for s in shape[3:]):
        n = math.prod(shape[3:])
        raise NotAVolumeError(
            f"{name}: is a {len(shape)}-D NIfTI image of {fmt_shape(shape)} voxels ({n} volumes or components, "
            "e.g. a time series), not a single 3-D volume; extract one volume first (e.g. with fslroi)",
            path,
        )
    shape3 = shape[:3]
    check_min_size(name, shape3, path)
    base = volume_dtype(file_dtype, name, path)
    proxy = img.dataobj
    slope = getattr(proxy, "slope", 1.0)
    inter = getattr(proxy, "inter", 0.0)
    slope = 1.0 if slope is None or not np.isfinite(slope) or slope == 0 else float(slope)
    inter = 0.0 if inter is None or not np.isfinite(inter) else float(inter)
    scaled = not (slope == 1.0 and inter == 0.0)
    int_scaled = scaled and base.kind in "iu" and float(slope).is_integer() and float(inter).is_integer()
    if int_scaled:  # an integer rescale stays integer when every stored value maps into int32
        info, i32 = np.iinfo(base), np.iinfo(np.int32)
        ends = (info.min * slope + inter, info.max * slope + inter)
        int_scaled = i32.min <= min(ends) and max(ends) <= i32.max
    if not scaled:
        out_dtype = base
    elif int_scaled:
        out_dtype = np.dtype(np.int32)  # narrowed to int16 after the read when the values fit
    else:
        out_dtype = np.dtype(np.float32)
    # ----------------------------------------------------------------------------------------- geometry
    try:
        aff = np.asarray(img.affine, dtype=float)
    except Exception as exc:
        raise CorruptFileError(f"{name}: its affine (qform/sform) is invalid ({exc}); fix the header", path) from None
    if aff.shape != (4, 4) or not np.all(np.isfinite(aff)):
        raise CorruptFileError(f"{name}: its affine (qform/sform) is not finite; fix the header", path)
    try:
        space_unit = hdr.get_xyzt_units()[0]
    except Exception:
        space_unit = "unknown"
    scale = _UNIT_MM.get(space_unit, 1.0)
    lps = _RAS_TO_LPS @ aff
    axes = lps[:3, :3] * scale
    spacing, direction = geometry_from_axes(name, axes, path)
    origin = lps[:3, 3] * scale
    # ------------------------------------------------------------------------------------ text hints
    texts = []
    for key in ("descrip", "intent_name", "aux_file", "db_name"):
        try:
            v = hdr[key]
            texts.append(bytes(np.asarray(v).tobytes()).split(b"\0")[0].decode("latin-1"))
        except (KeyError, ValueError, TypeError):
            pass
    text_hint = modality_from_text(" ".join(texts))
    name_hint = modality_from_text(path.name.replace(".nii", "").replace(".gz", ""))
    hint = text_hint or name_hint
    units = "HU" if "hu" in " ".join(texts).lower().split() else ""
    try:
        qcode, scode = int(hdr["qform_code"]), int(hdr["sform_code"])
    except (KeyError, ValueError, TypeError):
        qcode = scode = 0
    meta = {
        "format": "NIfTI",
        "nifti_description": " ".join(t for t in texts if t).strip(),
        "affine_ras": aff.tolist(),
        "affine_from": "sform" if scode > 0 else ("qform" if qcode > 0 else "pixdim"),
        "scl_slope_inter": (slope, inter),
    }

    def overflow() -> CorruptFileError:
        return CorruptFileError(
            f"{name}: its scaling (scl_slope = {slope:g}, scl_inter = {inter:g}) maps the stored values beyond "
            "the range of 32-bit floats (they overflow to infinity); the header's scaling is wrong: fix "
            "scl_slope/scl_inter (scl_slope = 0 means no scaling)",
            path,
        )

    def read(sel: Selection, task: Task) -> np.ndarray:
        isl, jsl, _ = sel.slices()
        ks = sel.axis_indices(2)
        out = np.empty(sel.out_shape, dtype=out_dtype, order="F")
        plane_bytes = shape3[0] * shape3[1] * file_dtype.itemsize
        per = max(1, (16 << 20) // max(plane_bytes * ks.step, 1))
        tail = (0,) * (len(shape) - 3)
        for c0 in range(0, len(ks), per):
            task.report(c0 / max(len(ks), 1), f"Reading {name}")
            kk = ks[c0 : c0 + per]
            index = (isl, jsl, slice(kk.start, kk.stop, kk.step)) + tail
            try:
                block = np.asarray(proxy[index])
            except Exception as exc:
                raise _wrap_read_error(exc, name, path) from None
            if int_scaled:
                block = np.rint(block)
            chunk = out[:, :, c0 : c0 + len(kk)]
            with np.errstate(over="ignore", invalid="ignore"):  # stored Inf/NaN are handled by the Inf rule
                chunk[...] = block.reshape(chunk.shape)
            if scaled and chunk.dtype.kind == "f" and _n_nonfinite(chunk) > _n_nonfinite(block):
                raise overflow()  # finite stored values made infinite by the scaling
        if int_scaled and out.size:
            lo, hi = out.min(), out.max()
            if lo >= np.iinfo(np.int16).min and hi <= np.iinfo(np.int16).max:
                out = out.astype(np.int16, order="F")
        task.report(1.0, f"Reading {name}")
        return out

    def extra(sel: Selection) -> int:  # blocks of 16 MiB, plus the int16 copy of an int32 rescale
        return sel.n_out * 2 if int_scaled else 0

    return ReadPlan(
        path=path,
        name=name,
        shape=shape3,  # type: ignore[arg-type]
        dtype=out_dtype,
        read=read,
        spacing=spacing,
        origin=origin,
        direction=direction,
        modality="MR" if hint == "MR" else ("CT" if text_hint == "CT" or units else ""),
        units=units,
        ct_hint=hint == "CT",
        format="NIfTI",
        meta=meta,
        warnings=warns,
        extra_bytes=extra,
    )
