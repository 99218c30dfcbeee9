"""Exceptions and warnings raised by the volume loaders.

Every problem with a file (or with the way the user asked to open it) is a :class:`VolumeLoadError`, a
:class:`ValueError`; its message is written to stand on its own in a GUI dialog: it names the file, says what
is wrong and how to fix it. The attribute ``path`` holds the full path of the file concerned (or ``None``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from ._dicom import DicomSeriesInfo

__all__ = [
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


class VolumeLoadError(ValueError):
    """Base class of every "this file cannot be opened (as asked)" problem.

    Parameters
    ----------
    message : str
        Complete, human-readable message (file name, problem, fix).
    path : path-like, optional
        The file or folder concerned.
    """

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.path = Path(path) if path is not None else None

    def __str__(self) -> str:
        return self.message


class VolumeNotFoundError(VolumeLoadError, FileNotFoundError):
    """The file or folder (or a data file named by a header) does not exist."""

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        VolumeLoadError.__init__(self, message, path)

    def __str__(self) -> str:
        return self.message


class VolumePermissionError(VolumeLoadError, PermissionError):
    """The file or folder (or a data file named by a header) exists but may not be read (its permissions)."""

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        VolumeLoadError.__init__(self, message, path)

    def __str__(self) -> str:
        return self.message


class NotARegularFileError(VolumeLoadError):
    """The path names a named pipe (FIFO), a device or a socket, not a file: reading it could block for ever
    or never end, so it is not opened.

    Attributes
    ----------
    kind : str
        What the path is, e.g. ``'a named pipe (FIFO)'``.
    """

    def __init__(self, message: str, path: str | Path | None = None, *, kind: str = "") -> None:
        super().__init__(message, path)
        self.kind = kind


class UnsupportedFormatError(VolumeLoadError):
    """The file is of a format, encoding or DICOM transfer syntax that no reader here handles."""


class UnsupportedDataTypeError(UnsupportedFormatError, TypeError):
    """The voxel values are of a type a volume cannot hold (complex, RGB, vectors, ...).

    It is also a :class:`TypeError`: the data type, not the value, is wrong.
    """


class CorruptFileError(VolumeLoadError):
    """The file is truncated, damaged, or its header contradicts itself."""


class SizeMismatchError(CorruptFileError):
    """The data holds a different number of bytes than its header (or the raw parameters) describe.

    Attributes
    ----------
    expected : int
        Bytes expected.
    actual : int
        Bytes found.
    """

    def __init__(self, message: str, path: str | Path | None = None, *, expected: int = 0, actual: int = 0) -> None:
        super().__init__(message, path)
        self.expected = int(expected)
        self.actual = int(actual)


class NotAVolumeError(VolumeLoadError):
    """The data is 1-D, 2-D, 4-D (or a single DICOM slice): not a 3-D scalar volume."""


class EmptyVolumeError(VolumeLoadError):
    """The volume holds a single value (or no finite value): there is nothing to render."""


class RawParamsRequiredError(VolumeLoadError):
    """A headerless raw file (or folder of raw slices) was given without :class:`RawParams`.

    Attributes
    ----------
    hint : dict
        What could be told from the name and size (may be empty); a GUI can prefill its raw dialog with it.
    header : Path or None
        A header beside the file that describes it (``.mhd``, ``.nhdr``, ``.hdr``): open that instead of asking
        for a raw layout.
    """

    def __init__(
        self,
        message: str,
        path: str | Path | None = None,
        *,
        hint: dict | None = None,
        header: str | Path | None = None,
    ) -> None:
        super().__init__(message, path)
        self.hint = dict(hint or {})
        self.header = Path(header) if header is not None else None


class MultipleSeriesError(VolumeLoadError):
    """A folder holds several DICOM series; the caller must choose one with ``series_uid``.

    Attributes
    ----------
    series : list of DicomSeriesInfo
        The series found, for a chooser dialog.
    """

    def __init__(self, message: str, path: str | Path | None = None, *, series: Sequence[Any] = ()) -> None:
        super().__init__(message, path)
        self.series: list[DicomSeriesInfo] = list(series)


class InconsistentSeriesError(VolumeLoadError):
    """The images of a DICOM series do not form one regular grid (sizes, orientations or spacing differ)."""


class VolumeTooLargeError(VolumeLoadError):
    """The decoded volume would need more memory than may be used.

    Attributes
    ----------
    needed_bytes : int
        Estimated memory needed by the load as asked.
    available_bytes : int
        The limit (``max_bytes``).
    suggested_downsample : int or None
        Smallest ``downsample`` factor that fits, or None when none up to 16 does (crop instead).
    """

    def __init__(
        self,
        message: str,
        path: str | Path | None = None,
        *,
        needed_bytes: int = 0,
        available_bytes: int = 0,
        suggested_downsample: int | None = None,
    ) -> None:
        super().__init__(message, path)
        self.needed_bytes = int(needed_bytes)
        self.available_bytes = int(available_bytes)
        self.suggested_downsample = suggested_downsample


class InvalidSelectionError(VolumeLoadError):
    """``crop`` or ``downsample`` do not fit the volume's size."""


class LoadCancelled(VolumeLoadError):
    """The ``cancel`` callback asked to stop the load.

    It derives from :class:`VolumeLoadError` so that a single ``except VolumeLoadError`` never lets it escape;
    catch it first to stay silent on a user's cancel.
    """


class VolumeLoadWarning(UserWarning):
    """Something was repaired or assumed while loading (non-finite values replaced, geometry missing, ...).

    The same text is stored in ``volume.meta["warnings"]``.
    """
