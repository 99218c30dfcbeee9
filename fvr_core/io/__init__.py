"""Loaders of 3-D volumes (CT, MR, ...) from NRRD, NIfTI, MetaImage, DICOM, NumPy and headerless raw files.

Everything goes through :func:`load_volume`, which returns a :class:`fvr_core.volume.Volume` in (i, j, k) index
order with LPS geometry, or raises a :class:`VolumeLoadError` (a ValueError) whose message names the file, the
problem and the fix. Nothing is ever written next to the user's data.

Conventions (also see the readers' docstrings)

* NIfTI affines (RAS) and NRRD spaces other than LPS are converted to LPS; DICOM and ITK are LPS already.
* Integer data keep their dtype; DICOM rescale slope/intercept are applied (int16 while the values fit).
* Units ``"HU"``/modality ``"CT"``: from DICOM (Modality CT with a rescale), NRRD ``sample units``/``key:=value``
  hints, NIfTI descriptions, MetaImage ``Modality``; else by the heuristic of :func:`looks_like_hu`.
* Spacing: the file's, or the caller's ``spacing=(si, sj, sk)`` (mm along i, j, k) in its place. NumPy files
  store none: 1 mm isotropic with a :class:`VolumeLoadWarning` unless ``spacing`` is given.
* Non-finite values: NaN and -Inf become the smallest finite value, +Inf the largest, with a
  :class:`VolumeLoadWarning` (the text is also in ``volume.meta["warnings"]``). A volume of a single value is
  refused (:class:`EmptyVolumeError`).
"""

from ._common import DEFAULT_MEMORY_FRACTION, available_memory, looks_like_hu
from ._dicom import DicomSeriesInfo, list_dicom_series
from ._display import default_display
from ._errors import (
    CorruptFileError,
    EmptyVolumeError,
    InconsistentSeriesError,
    InvalidSelectionError,
    LoadCancelled,
    MultipleSeriesError,
    NotARegularFileError,
    NotAVolumeError,
    RawParamsRequiredError,
    SizeMismatchError,
    UnsupportedDataTypeError,
    UnsupportedFormatError,
    VolumeLoadError,
    VolumeLoadWarning,
    VolumeNotFoundError,
    VolumePermissionError,
    VolumeTooLargeError,
)
from ._loader import load_volume
from ._raw import (
    RAW_DTYPES,
    RAW_ORIENTATIONS,
    RawParams,
    check_raw_params,
    guess_raw_params,
    guess_slice_params,
    raw_files,
    raw_preview,
)

__all__ = [
    "load_volume",
    "RawParams",
    "RAW_DTYPES",
    "RAW_ORIENTATIONS",
    "guess_raw_params",
    "guess_slice_params",
    "check_raw_params",
    "raw_files",
    "raw_preview",
    "list_dicom_series",
    "DicomSeriesInfo",
    "default_display",
    "looks_like_hu",
    "available_memory",
    "DEFAULT_MEMORY_FRACTION",
    "VolumeLoadError",
    "UnsupportedFormatError",
    "UnsupportedDataTypeError",
    "CorruptFileError",
    "SizeMismatchError",
    "NotAVolumeError",
    "EmptyVolumeError",
    "RawParamsRequiredError",
    "MultipleSeriesError",
    "InconsistentSeriesError",
    "VolumeTooLargeError",
    "InvalidSelectionError",
    "VolumeNotFoundError",
    "NotARegularFileError",
    "VolumePermissionError",
    "LoadCancelled",
    "VolumeLoadWarning",
]
