"""What the workers are asked and tell: VolumeInfo, PrepareJob, TurntableJob, the failure kinds, and the helpers
both worker threads share (their CPU priority, the GIL's switch interval, user-readable messages). No Qt here."""

from __future__ import annotations

import enum
import itertools
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from fvr_core import NotEnoughMemoryError, TransferFunction
from fvr_core.effects import Effects

__all__ = [
    "VolumeInfo",
    "PrepareJob",
    "TurntableJob",
    "ExportJob",
    "FailureKind",
    "lower_thread_priority",
    "share_the_gil_often",
    "user_message",
    "BACKGROUND_NICE",
    "PREPARE_NICE",
]

_job_ids = itertools.count(1)


@dataclass(frozen=True, eq=False)
class VolumeInfo:
    """What the GUI needs to know about the volume whose spectra the render worker holds (copies only)."""

    name: str
    path: str | None
    kind: str  # settings key, e.g. 'CT-HU'
    shape: tuple[int, int, int]
    spacing: tuple[float, float, float]
    units: str
    modality: str
    value_range: tuple[float, float]
    floor: float
    values: np.ndarray  # value grid nodes (histogram x)
    hist: np.ndarray  # voxel counts per node
    basis: str
    basis_description: str
    n_spectra: int
    image_size: int
    field_of_view: float  # mm
    nbytes: int
    load_seconds: float
    preprocess_seconds: float
    job_id: int = 0
    warnings: tuple[str, ...] = ()  # what the loader repaired or assumed
    content: np.ndarray | None = None  # (8, 3) world corners of the box holding the object (not the air)
    center: np.ndarray | None = None  # world position of the volume centre (the image centre)
    dicom: dict | None = None  # a DICOM source's patient/study/series identity (keyword -> text), else None
    orientation_known: bool = True  # False: no patient letters (headerless raw read without an orientation)
    crop: dict | None = None  # fvr_core.crop.crop_record: the file's voxels kept, when not the whole file
    crop_dropped: bool = False  # the job's remembered crop no longer fit the file: dropped (``warnings`` says why)
    affine: np.ndarray | None = None  # (4, 4) index -> world (LPS, mm) of the volume shown
    full_box_mm: np.ndarray | None = None  # (3, 2) world bounds of the voxel centres of the volume before the crop
    coarse: np.ndarray | None = None  # every coarse_step-th voxel of the volume shown (the 3-D pane's surface)
    coarse_step: int = 1

    def record(self) -> dict:
        """The ``volume`` entry of every sidecar the viewer writes (images, turntables)."""
        return {
            "name": self.name,
            "path": self.path,
            "shape": list(self.shape),
            "spacing_mm": list(self.spacing),
            "units": self.units,
            "modality": self.modality,
            "crop": self.crop,
        }

    @property
    def integer_values(self) -> bool:
        """Whether the values are whole numbers on a unit grid (integer data such as CT in HU): thresholds
        set with the mouse or keys are then whole numbers too."""
        step = float(self.values[1] - self.values[0]) if len(self.values) > 1 else 1.0
        return all(abs(v - round(v)) < 1e-9 for v in (step, float(self.value_range[0])))


@dataclass(frozen=True, eq=False)
class PrepareJob:
    """A request to load a volume (or take one) and build its spectra in the background.

    ``source`` is a path, a Volume or a callable returning one (run in the worker thread).
    ``cancel`` is the flag the renderer's cancel callback reads; set it from any thread.
    """

    source: Any
    basis: str = "svd"
    n_spectra: int = 9
    image_size: int = 256
    raw: Any | None = None
    series_uid: str | None = None
    downsample: int = 1
    spacing: tuple[float, float, float] | None = None  # the caller's voxel size (mm, i j k), replacing the file's
    exact_edges: bool = True  # the SVD basis's exact edges (off only to fit memory)
    crop_mm: Any | None = None  # (3, 2) world (LPS, mm) box of the loaded volume's voxels to keep (None: all)
    #: the crop_record ``crop_mm`` gave when it was remembered (Open recent): a box that gives another one now (the
    #: file changed: its shape, spacing or position) or lies outside is dropped with a note, the whole volume opens
    crop_check: dict | None = None
    label: str = ""
    cancel: threading.Event = field(default_factory=threading.Event)
    job_id: int = field(default_factory=lambda: next(_job_ids))

    def again(self, **changes: Any) -> PrepareJob:
        """The same load (source, raw layout, series, downsample, spacing) as a new job, with ``changes`` (e.g.
        other spectra settings): a new job id and cancel flag."""
        keep = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("cancel", "job_id")}
        return PrepareJob(**{**keep, **changes})

    @property
    def path(self) -> str | None:
        return self.source if isinstance(self.source, str) else None


@dataclass(frozen=True, eq=False)
class TurntableJob:
    """N final-quality frames around the view's vertical axis (through ``pivot``, the volume centre), written as
    an animated GIF or an MP4 with its sidecar (``record``, app.movie). With ``shape`` the frames are the image
    export's region: ``centre`` (world mm), ``pixel_size`` mm and (rows, cols), turned with the view; without it
    the whole field of view at ``image_size``. With active ``effects`` (colour classes, depth cue, shading) each
    frame is their EffectsFrame at that rotation (RGB for classes), every transfer function settled (exact)
    when ``refine``, as the image export's (ExportJob)."""

    path: str
    rotation: np.ndarray
    transfer: TransferFunction
    n_frames: int = 36
    fps: float = 12.0
    window: tuple[float, float] | None = None  # None: one auto window for all frames
    invert: bool = False
    image_size: int | None = None
    antialias: bool = False
    cancel: threading.Event = field(default_factory=threading.Event)
    centre: np.ndarray | None = None
    pivot: np.ndarray | None = None
    pixel_size: float | None = None
    shape: tuple[int, int] | None = None
    record: dict | None = None
    effects: Effects | None = None
    refine: bool = True


@dataclass(frozen=True, eq=False)
class ExportJob:
    """One image of ``transfer`` on a region of the view (rotation, world centre, pixel size, (rows, cols)),
    made exact first when ``refine`` (the renderer's refinement), then handed to ``write(frame, exact)``, which
    writes the files in the render thread and returns their paths. With active ``effects`` (colour classes,
    depth cue, shading) the image is their :class:`~fvr_core.effects.EffectsFrame` on that region, every
    transfer function of it settled (exact) when ``refine``."""

    path: str
    rotation: np.ndarray
    centre: np.ndarray
    pixel_size: float
    shape: tuple[int, int]
    transfer: TransferFunction
    write: Callable[[Any, bool], list]
    antialias: bool = False
    refine: bool = True
    cancel: threading.Event = field(default_factory=threading.Event)
    effects: Effects | None = None


class FailureKind(enum.Enum):
    """What a failed render request was: a frame, or the refinement of its transfer function (which the window
    then turns off: it would fail again)."""

    RENDER = "render"
    REFINE = "refine"


BACKGROUND_NICE = 5
#: the preparation thread (loading, building spectra) runs lower still: when it and the render thread both
#: want the 2 cores, frames get about 90 % of them (CFS weights of nice 5 and 15), so the view stays live
#: while a volume is built or rebuilt
PREPARE_NICE = 15


def lower_thread_priority(nice: int = BACKGROUND_NICE) -> None:
    """Give the calling (worker) thread a lower CPU priority than the GUI thread (Linux: per-thread nice).

    Threads it starts later (numba's pool, FFTW's threads) inherit it. Where unsupported this does nothing.
    """
    try:
        tid = threading.get_native_id()
        if os.getpriority(os.PRIO_PROCESS, tid) < nice:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
    except (AttributeError, OSError, PermissionError):
        pass


#: the longest a thread keeps the GIL while another waits for it (CPython's default is 5 ms)
GIL_SWITCH_INTERVAL_S = 0.002


def share_the_gil_often(interval: float = GIL_SWITCH_INTERVAL_S) -> None:
    """Make the Python threads of this process hand the GIL over after ``interval`` seconds (never longer than
    it is now): the GUI thread then waits at most about that long for a worker running Python code.

    Measured here (2 cores): Pillow encoding a 12-frame turntable GIF (568 x 580) in the render thread, in 2 ms
    calls, kept a 1 ms loop in the main thread from the GIL for 35-56 ms at the default 5 ms interval, and for
    4-6 ms at 2 ms (and 1 ms); in the viewer that was the turntable's one stall over 50 ms.
    """
    if sys.getswitchinterval() > interval:
        sys.setswitchinterval(interval)


def user_message(exc: BaseException) -> str:
    """The message of a failure as the user reads it (never empty)."""
    text = str(exc).strip()
    if isinstance(exc, MemoryError) and not text:
        return "not enough memory for this operation; use fewer terms or a smaller volume"
    if isinstance(exc, NotEnoughMemoryError):
        return text
    return text or type(exc).__name__
