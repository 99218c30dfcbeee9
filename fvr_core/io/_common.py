"""Shared machinery of the readers: read plans, crop/downsample selections, progress and cancel, memory
limits, value checks (non-finite, constant) and the CT/HU heuristic."""

from __future__ import annotations

import errno
import math
import numbers
import os
import re
import stat
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._memory import available_memory
from .._text import ordinal
from ..volume import MAX_SPACING_MM, MIN_SPACING_MM, Volume
from ._errors import (
    CorruptFileError,
    EmptyVolumeError,
    InvalidSelectionError,
    LoadCancelled,
    NotARegularFileError,
    NotAVolumeError,
    UnsupportedDataTypeError,
    VolumeNotFoundError,
    VolumePermissionError,
    VolumeTooLargeError,
)

#: Fraction of the available memory (``MemAvailable`` in /proc/meminfo) a load may use when ``max_bytes`` is
#: not given. The renderer needs several times the volume's size for its spectra; that is its own budget.
DEFAULT_MEMORY_FRACTION = 0.5

#: Most voxels a volume may have along one axis (guards against absurd headers).
MAX_AXIS = 1 << 20

GiB = float(1 << 30)


def fmt_int(n: int) -> str:
    """``1558802`` -> ``'1,558,802'``."""
    return f"{int(n):,}"


def fmt_shape(shape: Sequence[int]) -> str:
    """``(103, 94, 161)`` -> ``'103x94x161'``."""
    return "x".join(str(int(s)) for s in shape)


#: How to load a part of a volume, in Python and on the command line (for messages).
CROP_HINT = "crop=((i0, i1), (j0, j1), (k0, k1)) in Python, --crop I0 I1 J0 J1 K0 K1 with fvr render"


def downsample_hint(n: int) -> str:
    """How to load every n-th voxel, in Python and on the command line (for messages)."""
    return f"downsample={n} in Python, --downsample {n} with fvr render"


#: How to give the voxel spacing, in Python and on the command line (for messages).
SPACING_HINT = "load_volume(path, spacing=(si, sj, sk)) in Python, --spacing SI SJ SK on the command line"


def fmt_gib(n: float) -> str:
    """Bytes as GiB with 2 decimals (3 significant digits for small values)."""
    g = n / GiB
    return f"{g:.2f} GiB" if g >= 0.1 else f"{g:.3g} GiB"


# ------------------------------------------------------------------------------------- only regular files
def file_kind(mode: int) -> str:
    """What a file of ``st_mode`` is, in words: ``'a regular file'``, ``'a named pipe (FIFO)'``, ..."""
    if stat.S_ISREG(mode):
        return "a regular file"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def special_kind(path: Path) -> str:
    """``''`` when ``path`` is a regular file, a folder or missing; else what it is (``'a named pipe (FIFO)'``).

    For folder scans: an entry that is neither a file nor a folder is skipped (and named), never opened."""
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return ""
    return "" if stat.S_ISREG(mode) or stat.S_ISDIR(mode) else file_kind(mode)


def permission_denied(path: Path, label: str = "", *, folder: bool = False) -> VolumePermissionError:
    """The one message for a file (or folder) that exists but may not be read."""
    what = "folder" if folder else "file"
    fix = "r-x" if folder else "read"
    return VolumePermissionError(
        f"{label or path.name}: the {what} {path} cannot be read (permission denied); give your user {fix} "
        f"permission on it (e.g. chmod a+{'rx' if folder else 'r'}) or copy it somewhere you can read",
        path,
    )


def _refuse_special(path: Path, mode: int, label: str, what: str) -> NotARegularFileError:
    kind = file_kind(mode)
    why = "" if stat.S_ISDIR(mode) else " (reading it could block for ever or never end)"
    return NotARegularFileError(
        f"{label or path.name}: {path} is {kind}, not a regular file, so it is not opened{why}; {what}",
        path,
        kind=kind,
    )


#: The fix said when a path to open is not a regular file.
COPY_FIX = "copy the data into a regular file and open that"


def open_regular(path: Path, label: str = "", *, what: str = COPY_FIX):
    """Open ``path`` for binary reading, only when it is a regular file; the one place of that rule.

    The file is opened without blocking (``O_NONBLOCK``: opening a named pipe would wait for a writer) and
    checked with ``fstat`` on the open descriptor, so a FIFO, device or socket is never read. Raises
    :class:`VolumeNotFoundError` (missing), :class:`VolumePermissionError` (may not be read),
    :class:`NotARegularFileError` (a FIFO, device, socket or folder) or :class:`CorruptFileError` (another
    error of the operating system); each names ``label`` (default: the file name) and ``path``. ``what`` is
    the fix said when the path is not a regular file.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    try:
        st = os.stat(path)  # a device could act on open (a tape rewinds): look before opening
        if not stat.S_ISREG(st.st_mode):
            raise _refuse_special(path, st.st_mode, label, what)
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise VolumeNotFoundError(f"{label or path.name}: the file {path} does not exist", path) from None
    except PermissionError:
        raise permission_denied(path, label) from None
    except NotARegularFileError:
        raise
    except (OSError, ValueError) as exc:  # ValueError: a NUL character in the name
        if isinstance(exc, OSError) and exc.errno == errno.ELOOP:
            reason = "a loop of symbolic links"
        else:
            reason = getattr(exc, "strerror", None) or str(exc)
        raise CorruptFileError(f"{label or path.name}: the file {path} cannot be opened ({reason})", path) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):  # replaced between stat and open
            raise _refuse_special(path, st.st_mode, label, what)
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def check_regular_file(path: Path, label: str = "", *, what: str = COPY_FIX) -> int:
    """Check that ``path`` is a regular file that may be read, before a library (nibabel, SimpleITK, pydicom,
    NumPy) opens it by name; returns its size in bytes. Raises like :func:`open_regular`."""
    with open_regular(path, label, what=what) as fh:
        return os.fstat(fh.fileno()).st_size


def stat_path(p: Path) -> os.stat_result:
    """``os.stat(p)``, with "does not exist" and "permission denied" as the loaders' errors."""
    try:
        return os.stat(p)
    except (FileNotFoundError, NotADirectoryError):
        raise VolumeNotFoundError(f"{p.name}: the file or folder {p} does not exist", p) from None
    except PermissionError:
        raise VolumePermissionError(
            f"{p.name or p}: {p} cannot be reached (permission denied on a folder above it); give your user r-x "
            "permission on the folders of its path (e.g. chmod a+rx FOLDER) or copy it somewhere you can read",
            p,
        ) from None
    except (OSError, ValueError) as exc:  # ELOOP, ENAMETOOLONG, a NUL character
        raise VolumeNotFoundError(
            f"{p.name or p}: the path {p} cannot be used ({getattr(exc, 'strerror', None) or exc})", p
        ) from None


@dataclass
class FolderListing:
    """The regular files of a folder scan, and the entries skipped without being opened (``'name (why)'``)."""

    files: list[Path]
    skipped: list[str] = field(default_factory=list)

    def reason(self) -> str:
        """What was skipped and why, in words ('' when nothing was)."""
        if not self.skipped:
            return ""
        n = len(self.skipped)
        listed = ", ".join(self.skipped[:4]) + (", ..." if n > 4 else "")
        return (
            f"{n} entr{'y was' if n == 1 else 'ies were'} skipped without being opened because "
            f"{'it is not a regular file' if n == 1 else 'they are not regular files'} or cannot be read: {listed}"
        )

    def note(self, name: str) -> str:
        """A one-line warning naming the skipped entries ('' when none)."""
        return f"{name}: {self.reason()}" if self.skipped else ""


def list_folder(folder: Path, *, recursive: bool, label: str = "", limit: int = 100_000) -> FolderListing:
    """The regular files in ``folder`` (sub-folders too with ``recursive``), hidden names skipped, sorted.

    Nothing is opened: named pipes, devices, sockets and broken links are skipped and named in
    ``skipped``, as are sub-folders that may not be read. A ``folder`` that may not be read raises
    :class:`VolumePermissionError`.
    """
    try:
        with os.scandir(folder):
            pass
    except PermissionError:
        raise permission_denied(folder, label, folder=True) from None
    except FileNotFoundError:
        raise VolumeNotFoundError(f"{label or folder.name}: the folder {folder} does not exist", folder) from None
    except OSError as exc:
        raise CorruptFileError(
            f"{label or folder.name}: the folder {folder} cannot be read ({exc.strerror or exc})", folder
        ) from None
    out = FolderListing([])

    def entry(p: Path) -> None:
        try:
            mode = os.stat(p).st_mode
        except PermissionError:
            out.skipped.append(f"{p.relative_to(folder)} (permission denied)")
            return
        except (OSError, ValueError):
            out.skipped.append(f"{p.relative_to(folder)} (a broken link or an unreadable entry)")
            return
        if stat.S_ISREG(mode):
            out.files.append(p)
        elif not stat.S_ISDIR(mode):
            out.skipped.append(f"{p.relative_to(folder)} ({file_kind(mode)})")

    def walk_error(exc: OSError) -> None:
        where = Path(exc.filename) if exc.filename else folder
        why = "permission denied" if isinstance(exc, PermissionError) else (exc.strerror or str(exc))
        try:
            rel = where.relative_to(folder)
        except ValueError:
            rel = where
        out.skipped.append(f"{rel}{os.sep} (a folder that cannot be read: {why})")

    if recursive:
        for root, dirs, files in os.walk(folder, onerror=walk_error):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            for f in sorted(files):
                if not f.startswith("."):
                    entry(Path(root) / f)
            if len(out.files) > limit:
                break
    else:
        with os.scandir(folder) as it:
            names = sorted(e.name for e in it if not e.name.startswith("."))
        for f in names:
            entry(folder / f)  # folders are left out; stat errors are named, not raised
    return out


# ------------------------------------------------------------------------------------------------ selection
@dataclass(frozen=True)
class Selection:
    """Which voxels to read: per axis a half-open ``[start, stop)`` range and a stride ``step``."""

    start: tuple[int, int, int]
    stop: tuple[int, int, int]
    step: tuple[int, int, int]

    @classmethod
    def full(cls, shape: Sequence[int]) -> Selection:
        return cls((0, 0, 0), tuple(int(s) for s in shape), (1, 1, 1))  # type: ignore[arg-type]

    def slices(self) -> tuple[slice, slice, slice]:
        return tuple(slice(a, b, s) for a, b, s in zip(self.start, self.stop, self.step))  # type: ignore[return-value]

    @property
    def out_shape(self) -> tuple[int, int, int]:
        return tuple(len(range(a, b, s)) for a, b, s in zip(self.start, self.stop, self.step))  # type: ignore

    @property
    def n_out(self) -> int:
        return int(np.prod(self.out_shape, dtype=object))

    def is_full(self, shape: Sequence[int]) -> bool:
        return self.start == (0, 0, 0) and tuple(self.stop) == tuple(shape) and self.step == (1, 1, 1)

    def axis_indices(self, axis: int) -> range:
        return range(self.start[axis], self.stop[axis], self.step[axis])


def normalize_downsample(downsample: object) -> tuple[int, int, int]:
    """Validate ``downsample`` (an int >= 1 or three of them) at the public entry point."""
    vals = downsample if isinstance(downsample, (tuple, list)) else (downsample,) * 3
    if len(vals) != 3:
        raise ValueError(f"`downsample` must be an integer >= 1 or three of them, got {downsample!r}")
    out = []
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"`downsample` must be an integer >= 1 or three of them, got {downsample!r}")
        if v < 1:
            raise ValueError(f"`downsample` must be >= 1, got {downsample!r}")
        out.append(int(v))
    return tuple(out)  # type: ignore[return-value]


def parse_spacing(spacing: object) -> tuple[float, float, float]:
    """Three voxel sizes in mm from a sequence of three numbers, each finite and within the range a
    :class:`~fvr_core.volume.Volume` accepts (``MIN_SPACING_MM`` .. ``MAX_SPACING_MM``).

    The one check of a spacing that a user gives (``load_volume(spacing=...)``, ``RawParams.spacing``,
    ``--spacing``, ``--raw-spacing``). Raises TypeError (not a sequence of numbers) or ValueError (not three,
    not finite, not positive, out of range) whose message is only the reason (``'0 is not positive'``): the
    caller names its argument and the fix.
    """
    if isinstance(spacing, (str, bytes)) or not isinstance(spacing, (Sequence, np.ndarray)):
        raise TypeError("it is not a sequence of three numbers")
    vals = list(spacing)
    if len(vals) != 3:
        raise ValueError(f"it has {len(vals)} number{'' if len(vals) == 1 else 's'}, not 3")
    out = []
    for v in vals:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
            raise TypeError(f"{v!r} is not a number")
        f = float(v)
        if not math.isfinite(f):
            raise ValueError(f"{f:g} is not a finite number")
        if f <= 0:
            raise ValueError(f"{f:g} is not positive")
        if not MIN_SPACING_MM <= f <= MAX_SPACING_MM:
            raise ValueError(f"{f:g} mm is outside {MIN_SPACING_MM:g}..{MAX_SPACING_MM:g} mm (1 nm to 1 km)")
        out.append(f)
    return tuple(out)  # type: ignore[return-value]


def normalize_spacing(spacing: object) -> tuple[float, float, float] | None:
    """Validate ``spacing`` (None, or three voxel sizes in mm along i, j, k) at the public entry point."""
    if spacing is None:
        return None
    try:
        return parse_spacing(spacing)
    except (TypeError, ValueError) as exc:
        raise type(exc)(
            f"`spacing` must be three voxel sizes in mm along the array's i, j, k axes, like "
            f"spacing=(0.5, 0.5, 2.0); got {spacing!r}: {exc}"
        ) from None


def normalize_crop(crop: object) -> tuple[tuple[int, int] | None, ...] | None:
    """Validate the form of ``crop`` (three ``(start, stop)`` pairs or None) at the public entry point."""
    if crop is None:
        return None
    if not isinstance(crop, (tuple, list)) or len(crop) != 3:
        raise TypeError(f"`crop` must be ((i0, i1), (j0, j1), (k0, k1)), got {crop!r}")
    out: list[tuple[int, int] | None] = []
    for pair in crop:
        if pair is None:
            out.append(None)
            continue
        if not isinstance(pair, (tuple, list)) or len(pair) != 2:
            raise TypeError(f"`crop` must be ((i0, i1), (j0, j1), (k0, k1)), got {crop!r}")
        a, b = pair
        for v in (a, b):
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer))):
                raise TypeError(f"`crop` bounds must be integers (or None), got {crop!r}")
        out.append((a, b))
    return tuple(out)


def make_selection(
    name: str, shape: Sequence[int], crop: tuple | None, step: tuple[int, int, int], path: Path | None = None
) -> Selection:
    """The :class:`Selection` for ``crop`` and ``downsample`` on a volume of ``shape``; errors name the file."""
    start, stop = [0, 0, 0], [int(s) for s in shape]
    if crop is not None:
        for ax, pair in enumerate(crop):
            if pair is None:
                continue
            a = 0 if pair[0] is None else int(pair[0])
            b = int(shape[ax]) if pair[1] is None else int(pair[1])
            if not 0 <= a < b <= shape[ax]:
                raise InvalidSelectionError(
                    f"{name}: crop {tuple(crop)} does not fit the volume of {fmt_shape(shape)} voxels "
                    f"(axis {'ijk'[ax]} allows 0 <= start < stop <= {shape[ax]}); choose a range inside it",
                    path,
                )
            start[ax], stop[ax] = a, b
    sel = Selection(tuple(start), tuple(stop), tuple(step))  # type: ignore[arg-type]
    if min(sel.out_shape) < 2:
        raise InvalidSelectionError(
            f"{name}: crop {crop} with downsample {step} leaves {fmt_shape(sel.out_shape)} voxels; a volume "
            "needs at least 2 along each axis: use a larger region or a smaller downsample factor",
            path,
        )
    return sel


# ---------------------------------------------------------------------------------------- progress, cancel
class Task:
    """Progress reporting and cancellation for one load (``progress(fraction, message)``, ``cancel()``)."""

    def __init__(
        self,
        name: str,
        progress: Callable[[float, str], None] | None,
        cancel: Callable[[], bool] | None,
        path: Path | None = None,
    ) -> None:
        self.name = name
        self.path = path
        self._progress = progress
        self._cancel = cancel
        self._lo, self._hi = 0.0, 1.0
        self._last = -1.0

    def check(self) -> None:
        """Raise :class:`LoadCancelled` when ``cancel()`` says so."""
        if self._cancel is not None and self._cancel():
            raise LoadCancelled(f"{self.name}: loading was cancelled", self.path)

    def stage(self, lo: float, hi: float) -> None:
        """Map the fractions of the following :meth:`report` calls into ``[lo, hi]`` of the whole load."""
        self._lo, self._hi = float(lo), float(hi)

    def report(self, fraction: float, message: str, *, force: bool = False) -> None:
        """Report progress (throttled to steps of 1 %) and check for cancellation."""
        self.check()
        if self._progress is None:
            return
        f = self._lo + (self._hi - self._lo) * min(max(float(fraction), 0.0), 1.0)
        if force or f >= self._last + 0.01 or f >= 1.0 > self._last:
            self._last = f
            self._progress(f, message)


# --------------------------------------------------------------------------------------------- read plans
@dataclass
class ReadPlan:
    """What a reader learned from the header, and how to read the voxels.

    ``read(selection, task)`` returns the ``(Ni, Nj, Nk)`` array of the selected voxels, of dtype ``dtype``.
    ``units_known`` means the file states its value units (DICOM), so the HU heuristic is not used.
    ``extra_bytes(selection)`` estimates the transient memory the read needs beyond its output (full-size
    temporary copies; streaming buffers of a few MiB are not counted).
    Geometry is in LPS millimetres for the full-resolution grid. ``spacing_in_file`` is False when the file
    stores no spacing (``spacing`` is then assumed); ``spacing_warnings`` are warnings about ``spacing`` (assumed,
    repaired, contradicted), dropped when the caller gives the spacing (:func:`use_given_spacing`).
    """

    path: Path
    name: str
    shape: tuple[int, int, int]
    dtype: np.dtype
    read: Callable[[Selection, Task], np.ndarray]
    spacing: np.ndarray = field(default_factory=lambda: np.ones(3))
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    direction: np.ndarray = field(default_factory=lambda: np.eye(3))
    modality: str = ""
    units: str = ""
    ct_hint: bool = False
    units_known: bool = False
    format: str = ""
    meta: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    spacing_in_file: bool = True
    spacing_warnings: list[str] = field(default_factory=list)
    extra_bytes: Callable[[Selection], int] = field(default=lambda sel: 0)

    def needed_bytes(self, sel: Selection) -> int:
        return int(sel.n_out * np.dtype(self.dtype).itemsize + int(self.extra_bytes(sel)))


def use_given_spacing(plan: ReadPlan, spacing: tuple[float, float, float]) -> None:
    """Replace the spacing of ``plan`` (full resolution, i, j, k) by the caller's; direction and origin stay.

    The file's warnings about its spacing no longer apply and are dropped; ``meta`` records where the spacing
    came from (``spacing_from``) and what the file said (``file_spacing``, None when it stores none).
    """
    file_spacing = tuple(float(s) for s in plan.spacing) if plan.spacing_in_file else None
    plan.spacing = np.asarray(spacing, dtype=float)
    plan.spacing_warnings = []
    plan.meta["spacing_from"] = "given by the caller (spacing=...), not the file"
    plan.meta["file_spacing"] = file_spacing


def default_max_bytes() -> int | None:
    """The memory limit used when ``max_bytes`` is not given: a fraction of the available memory."""
    avail = available_memory()
    return None if avail is None else int(avail * DEFAULT_MEMORY_FRACTION)


def check_memory(plan: ReadPlan, sel: Selection, max_bytes: int | None, crop: tuple | None) -> None:
    """Raise :class:`VolumeTooLargeError` when the read would need more than ``max_bytes``."""
    if max_bytes is None:
        return
    needed = plan.needed_bytes(sel)
    if needed <= max_bytes:
        return
    suggestion = None
    for f in range(2, 17):
        step = tuple(s * f for s in sel.step)
        s2 = Selection(sel.start, sel.stop, step)  # type: ignore[arg-type]
        if min(s2.out_shape) >= 2 and plan.needed_bytes(s2) <= max_bytes:
            suggestion = f
            break
    what = f"{fmt_shape(sel.out_shape)} {np.dtype(plan.dtype).name}"
    if suggestion is not None:  # a multiple of the step asked for; the message names the step to ask for
        s2 = Selection(sel.start, sel.stop, tuple(s * suggestion for s in sel.step))  # type: ignore[arg-type]
        total = max(s2.step)
        fix = (
            f"load every {ordinal(total)} voxel along each axis ({downsample_hint(total)}; needs "
            f"{fmt_gib(plan.needed_bytes(s2))}) or a part of it ({CROP_HINT})"
        )
    else:
        fix = f"load a smaller part of it ({CROP_HINT})"
    raise VolumeTooLargeError(
        f"{plan.name}: the volume ({what}) needs {fmt_gib(needed)} of memory to load but only "
        f"{fmt_gib(max_bytes)} are available; {fix}",
        plan.path,
        needed_bytes=needed,
        available_bytes=max_bytes,
        suggested_downsample=suggestion,
    )


# ----------------------------------------------------------------------------------------------- dtypes
def volume_dtype(dtype: np.dtype, name: str, path: Path | None = None) -> np.dtype:
    """Native-order dtype a volume stores for file values of ``dtype`` (bool -> uint8, float16 -> float32).

    Raises :class:`UnsupportedDataTypeError` for complex, structured (RGB), string or object data.
    """
    dtype = np.dtype(dtype)
    if dtype.fields is not None or dtype.subdtype is not None:
        raise UnsupportedDataTypeError(
            f"{name}: holds {dtype} records per voxel (colour or vector data); only scalar volumes can be rendered: "
            "convert it to a single grey value per voxel",
            path,
        )
    if dtype.kind == "b":
        return np.dtype(np.uint8)
    if dtype.kind == "c":
        raise UnsupportedDataTypeError(
            f"{name}: holds complex values ({dtype}); convert it to magnitudes (real values) first", path
        )
    if dtype.kind not in "iuf":
        raise UnsupportedDataTypeError(
            f"{name}: holds values of type {dtype}, which are not numbers; save the volume as integers or floats",
            path,
        )
    if dtype.kind == "f" and dtype.itemsize < 4:
        return np.dtype(np.float32)
    if dtype.kind == "f" and dtype.itemsize > 8:
        return np.dtype(np.float64)
    return dtype.newbyteorder("=")


# ------------------------------------------------------------------------------------------- axes / shape
def squeeze_to_3d(
    name: str,
    shape: Sequence[int],
    path: Path | None = None,
    *,
    droppable: Sequence[bool] | None = None,
    what: str = "",
) -> list[int]:
    """Indices of the 3 axes kept from ``shape``: singleton axes are dropped until 3 remain.

    ``droppable[a]`` marks axes that may go first (non-spatial ones). Raises :class:`NotAVolumeError` when the
    data is 1-D or 2-D, or has more than 3 axes longer than 1.
    """
    shape = [int(s) for s in shape]
    nd = len(shape)
    desc = f"{nd}-D data of {fmt_shape(shape)} values" + (f" ({what})" if what else "")
    if nd < 3:
        kind = "a 1-D signal" if nd <= 1 else "a 2-D image"
        raise NotAVolumeError(
            f"{name}: holds {desc}, {kind}, not a 3-D volume; open a 3-D scan (this viewer renders volumes only)",
            path,
        )
    keep = list(range(nd))
    drop_first = list(droppable) if droppable is not None else [False] * nd
    while len(keep) > 3:
        cands = [a for a in keep if shape[a] == 1 and drop_first[a]] or [a for a in reversed(keep) if shape[a] == 1]
        if not cands:
            break
        keep.remove(cands[0])
    if len(keep) > 3:
        big = [a for a in keep if shape[a] > 1]
        raise NotAVolumeError(
            f"{name}: holds {desc} with {len(big)} axes longer than 1 (e.g. a time series or multi-channel data), "
            "not a single 3-D volume; extract one 3-D volume from it first",
            path,
        )
    return keep


def check_min_size(name: str, shape: Sequence[int], path: Path | None = None, original: str = "") -> None:
    """Refuse volumes with fewer than 2 voxels along an axis (a single slice is a 2-D image)."""
    if min(shape) >= 2:
        return
    if sum(1 for s in shape if s >= 2) == 2:
        kind = "a single 2-D slice"
    elif max(shape) >= 2:
        kind = "a 1-D line of values"
    else:
        kind = "a single voxel"
    extra = f" ({original})" if original else ""
    raise NotAVolumeError(
        f"{name}: holds {fmt_shape(shape)} voxels{extra}, {kind}, not a 3-D volume; a volume needs at least "
        "2 voxels along each axis: open the whole scan",
        path,
    )


# -------------------------------------------------------------------------------------- post-processing
def replace_nonfinite(
    data: np.ndarray, name: str, warnings_out: list[str], meta: dict, path: Path | None
) -> np.ndarray:
    """Replace NaN by the smallest finite value, +Inf by the largest and -Inf by the smallest (in place).

    The rule keeps the volume renderable: NaN voxels (usually "no data") become background. A volume with no
    finite value at all is refused with :class:`EmptyVolumeError`.
    """
    if data.dtype.kind != "f":
        return data
    finite = np.isfinite(data)
    n_bad = int(data.size - np.count_nonzero(finite))
    if n_bad == 0:
        return data
    if n_bad == data.size:
        raise EmptyVolumeError(
            f"{name}: none of its {fmt_int(data.size)} values is a finite number (all NaN or Inf); nothing to render",
            path,
        )
    lo = float(np.min(data, where=finite, initial=np.inf))
    hi = float(np.max(data, where=finite, initial=-np.inf))
    n_nan = int(np.count_nonzero(np.isnan(data)))
    if not data.flags.writeable:
        data = data.copy()
    np.nan_to_num(data, copy=False, nan=lo, posinf=hi, neginf=lo)
    msg = (
        f"{name}: {fmt_int(n_bad)} of {fmt_int(data.size)} values were not finite ({fmt_int(n_nan)} NaN, "
        f"{fmt_int(n_bad - n_nan)} Inf); NaN and -Inf were replaced by the smallest finite value ({lo:g}) and +Inf "
        f"by the largest ({hi:g})"
    )
    warnings_out.append(msg)
    meta["nonfinite_replaced"] = n_bad
    return data


def value_range(data: np.ndarray) -> tuple[float, float]:
    return float(np.min(data)), float(np.max(data))


_CT_TOKENS = {"ct", "cta", "hu", "cbct", "ctvol"}
_MR_TOKENS = {"mr", "mri", "t1", "t2", "t1w", "t2w", "flair", "dwi", "pd", "bold", "mprage"}


def name_tokens(text: str) -> set[str]:
    return {t for t in re.split(r"[^a-z0-9]+", text.lower()) if t}


def modality_from_text(text: str) -> str:
    """``'CT'`` or ``'MR'`` when a word of ``text`` (file name, description) says so, else ``''``."""
    toks = name_tokens(text)
    if toks & _CT_TOKENS:
        return "CT"
    if toks & _MR_TOKENS:
        return "MR"
    return ""


def looks_like_hu(dtype: np.dtype, lo: float, hi: float) -> bool:
    """The documented HU heuristic: signed-integer or float values whose minimum is air or scanner padding.

    CT in Hounsfield units has air at -1000 (stored minimum usually -1024, or padding down to -3072 outside the
    field of view) and bone/contrast above +100. Values are taken as HU when the dtype is signed or float,
    ``-3072 <= min <= -900`` and ``max >= 100``.
    """
    return np.dtype(dtype).kind in "if" and -3072.0 <= lo <= -900.0 and hi >= 100.0


def finalize(plan: ReadPlan, sel: Selection, data: np.ndarray, path: Path | None) -> Volume:
    """Check the values, decide units/modality and build the :class:`Volume` for ``sel`` of ``plan``."""
    name = plan.name
    meta = dict(plan.meta)
    warns = list(plan.warnings) + list(plan.spacing_warnings)
    data = replace_nonfinite(data, name, warns, meta, path)
    lo, hi = value_range(data)
    if lo == hi:
        where = "" if sel.is_full(plan.shape) else " in the selected region"
        raise EmptyVolumeError(
            f"{name}: all {fmt_int(data.size)} voxels{where} have the same value ({lo:g}); nothing to render",
            path,
        )
    modality, units = plan.modality, plan.units
    if not units and not plan.units_known and modality in ("", "CT") and looks_like_hu(data.dtype, lo, hi):
        units = "HU"
        modality = "CT"
        meta["units_from"] = "value-range heuristic (min in [-3072, -900], max >= 100)"
    if not modality and plan.ct_hint:
        modality = "CT"
    spacing = np.asarray(plan.spacing, float)
    direction = np.asarray(plan.direction, float)
    start = np.asarray(sel.start, float)
    origin = np.asarray(plan.origin, float) + direction @ (spacing * start)
    out_spacing = spacing * np.asarray(sel.step, float)
    meta.setdefault("format", plan.format)
    meta["file_shape"] = tuple(int(s) for s in plan.shape)
    if not sel.is_full(plan.shape):
        meta["selection"] = {"start": sel.start, "stop": sel.stop, "step": sel.step}
    meta["value_range"] = (lo, hi)
    if warns:
        meta["warnings"] = warns
    try:
        return Volume(
            data=data,
            spacing=tuple(out_spacing),
            origin=tuple(origin),
            direction=direction,
            units=units,
            modality=modality,
            name=name,
            meta=meta,
        )
    except (ValueError, TypeError) as exc:
        raise CorruptFileError(
            f"{name}: its geometry is unusable ({exc}); check the spacing, origin and direction in its header",
            path,
        ) from None


def geometry_from_axes(name: str, axes: np.ndarray, path: Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(spacing, direction)`` from a 3x3 matrix whose columns are the index axes' world steps (mm)."""
    axes = np.asarray(axes, dtype=float)
    if axes.shape != (3, 3) or not np.all(np.isfinite(axes)):
        raise CorruptFileError(f"{name}: its axis directions are not finite numbers; fix the header", path)
    spacing = np.linalg.norm(axes, axis=0)
    if np.any(spacing <= 0) or not np.all(np.isfinite(spacing)):
        bad = "ijk"[int(np.argmin(spacing))]
        raise CorruptFileError(
            f"{name}: the step along axis {bad} is zero, so voxel positions are undefined; fix the spacing or "
            "direction in the header",
            path,
        )
    direction = axes / spacing
    if abs(np.linalg.det(direction)) < 1e-6:
        raise CorruptFileError(
            f"{name}: its three axis directions are (nearly) parallel, so they do not span 3-D space; fix the "
            "direction (or affine) in the header",
            path,
        )
    return spacing, direction


def check_axis_sizes(name: str, shape: Sequence[int], path: Path | None = None) -> None:
    for s in shape:
        if s > MAX_AXIS:
            raise CorruptFileError(
                f"{name}: its header claims {fmt_shape(shape)} voxels, more than {fmt_int(MAX_AXIS)} along an axis; "
                "the header is probably damaged",
                path,
            )


def ceil_div(a: int, b: int) -> int:
    return -(-a // b)


def isfinite_all(x: Sequence[float]) -> bool:
    return all(math.isfinite(float(v)) for v in x)
