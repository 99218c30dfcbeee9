"""The app's threads: RenderWorker (owns the FourierRenderer), PrepareWorker (loads and builds spectra), and
RenderService, the GUI-side front that coalesces render requests (one in flight, one pending, latest wins).

Only this module creates threads. The two sides talk only through queued signals; a FourierRenderer is built
in the prepare thread and then handed over to the render thread, which alone uses it. Building new spectra
(another volume, other terms or basis) therefore never stops the current view from rendering.
"""

from __future__ import annotations

import gc
import itertools
import math
import os
import threading
import time
import warnings
from dataclasses import dataclass, field, fields
from typing import Any, Callable

import numpy as np
from PySide6.QtCore import QObject, QThread, Signal, Slot

from fvr_core import (
    FourierRenderer,
    Frame,
    NotEnoughMemoryError,
    PreprocessCancelled,
    RenderRequest,
    TransferFunction,
    Volume,
    default_memory_limit,
    memory_estimate,
)
from fvr_core.cache import default_cache
from fvr_core.views import axis_angle_quaternion, quaternion_to_matrix

from .loading import content_corners, load_volume, volume_kind

__all__ = ["VolumeInfo", "PrepareJob", "TurntableJob", "RenderWorker", "PrepareWorker", "RenderService",
           "window_to_uint8"]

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
    label: str = ""
    cancel: threading.Event = field(default_factory=threading.Event)
    job_id: int = field(default_factory=lambda: next(_job_ids))

    def again(self, **changes: Any) -> "PrepareJob":
        """The same load (source, raw layout, series, downsample, spacing) as a new job, with ``changes`` (e.g.
        other spectra settings): a new job id and cancel flag."""
        keep = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("cancel", "job_id")}
        return PrepareJob(**{**keep, **changes})

    @property
    def path(self) -> str | None:
        return self.source if isinstance(self.source, str) else None


@dataclass(frozen=True, eq=False)
class TurntableJob:
    """N final-quality frames around the view's vertical axis, written as an animated GIF."""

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


def window_to_uint8(image: np.ndarray, window: tuple[float, float], invert: bool = False) -> np.ndarray:
    """Map image values through a (low, high) window to 8-bit grey levels, as the canvas shader does."""
    lo, hi = window
    out = np.clip((np.asarray(image, dtype=np.float32) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    if invert:
        out = 1.0 - out
    return np.rint(out * 255.0).astype(np.uint8)


def auto_window(image: np.ndarray) -> tuple[float, float]:
    """A robust (low, high) window of an image: 0 (or the minimum, if negative) to the 99.8th percentile."""
    sample = np.asarray(image, dtype=np.float32)
    if sample.size > 40_000:
        step = int(math.ceil(math.sqrt(sample.size / 40_000)))
        sample = sample[::step, ::step]
    flat = sample.ravel()
    if flat.size == 0:
        return 0.0, 1.0
    k = max(0, min(flat.size - 1, int(0.998 * (flat.size - 1))))
    hi = float(np.partition(flat, k)[k])
    lo = min(0.0, float(flat.min()))
    if not np.isfinite(hi) or hi <= lo:
        hi = lo + max(1.0, abs(lo))
    return lo, hi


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


def render_threads() -> int | None:
    """Threads for rendering from $FVR_RENDER_THREADS (None: the renderer's default, all cores).

    On a machine with very few cores, fewer render threads leave the GUI thread a core (shorter stalls) at the
    price of slower frames; measured on 2 cores, all cores gave the better balance, hence the default.
    """
    env = os.environ.get("FVR_RENDER_THREADS", "")
    return int(env) if env.isdigit() and int(env) > 0 else None


# ================================================================================== render thread
class RenderWorker(QObject):
    """Owns the FourierRenderer and renders requests in its own thread. No exception leaves a slot.

    Its thread runs at a lower CPU priority than the GUI thread; ``threads`` (default: the renderer's, all
    cores) sets the numba and FFTW threads used for rendering.

    Signals
    -------
    frame_ready(object)
        A Frame for a request (``frame.request_id`` is the request's id).
    failed(int, str)
        The request with this id could not be rendered; the message reads well alone.
    diagnostics_ready(int, object)
        For a request id: a dict with ``effective_weight`` ((values, w_t) when the transfer changed) and, for
        final frames, ``image_relative_error`` and ``paper_bound``.
    installed(int, object)
        New spectra (prepare job id, VolumeInfo) are in use from now on.
    released()
        The renderer was dropped to make room for new spectra.
    turntable_progress(int, int)
        Frames done, frames in all.
    turntable_finished(str)
        The GIF's path.
    turntable_failed(str)
        Message (also sent, with 'cancelled', when the user cancelled).
    refine_cancelled(int)
        The refinement for this request id was interrupted by a newer request (nothing was rendered).
    """

    frame_ready = Signal(object)
    failed = Signal(int, str)
    diagnostics_ready = Signal(int, object)
    installed = Signal(int, object)
    released = Signal()
    turntable_progress = Signal(int, int)
    turntable_finished = Signal(str)
    turntable_failed = Signal(str)
    refine_cancelled = Signal(int)

    def __init__(self, threads: int | None = None) -> None:
        super().__init__()
        self._threads = threads
        self._threads_set = False
        self._renderer: FourierRenderer | None = None

    @Slot(object, bool)
    def render(self, request: RenderRequest, estimate: bool = True) -> None:
        """Render one request and emit frame_ready or failed, then the diagnostics (the error estimate only
        for final frames with ``estimate``)."""
        renderer = self._renderer
        if renderer is None:
            self.failed.emit(request.id, "no volume is loaded yet")
            return
        self._limit_threads()
        try:
            frame = renderer.render_request(request)
        except Exception as exc:  # noqa: BLE001 - reported to the GUI, never raised out of a slot
            self.failed.emit(request.id, _message(exc))
            return
        try:
            # no caching across requests here: the GUI may drop a request's diagnostics as stale, and then the
            # next request needs its own (the weight costs ~0.1 ms, the estimate a few ms per final frame)
            values, wt = renderer.effective_weight(request.transfer)
            diag: dict = {"effective_weight": (np.array(values), np.array(wt)), "transfer": request.transfer}
            if request.quality == "final" and estimate:
                diag.update(renderer.error_estimate(request.rotation, request.transfer))
        except Exception as exc:  # noqa: BLE001
            diag = {"error": _message(exc)}
        # diagnostics first: queued signals keep their order, so when a final frame arrives (and the view
        # settles, and may be exported) its own error estimate is already in the window, never the last one's
        self.diagnostics_ready.emit(request.id, diag)
        self.frame_ready.emit(frame)

    @Slot(object, object)
    def refine(self, request: RenderRequest, interrupt: threading.Event) -> None:
        """Make ``request.transfer`` exact (the renderer's refinement slot), then render ``request``.

        ``interrupt`` is set by the GUI side when a newer request arrives; the refinement then stops at its
        next chunk and refine_cancelled is emitted instead of a frame.
        """
        renderer = self._renderer
        if renderer is None:
            self.failed.emit(request.id, "no volume is loaded yet")
            return
        self._limit_threads()
        if renderer.refined_transfer != request.transfer:
            try:
                renderer.refine(request.transfer, cancel=interrupt.is_set)
            except PreprocessCancelled:
                self.refine_cancelled.emit(request.id)
                return
            except Exception as exc:  # noqa: BLE001 - e.g. MemoryError for the temporary spectrum
                self.failed.emit(request.id, f"could not refine the image: {_message(exc)}")
                return
        if interrupt.is_set():
            self.refine_cancelled.emit(request.id)  # refined, but a newer request is waiting: serve it first
            return
        self.render(request)
        # the refined frame sliced only its exact spectrum: make the view's M images now, while the user looks,
        # so that the first threshold change here only reweights (stopped at once by any newer request)
        try:
            renderer.prepare_view(request.rotation, request.quality, request.image_size, interrupt=interrupt.is_set)
        except Exception:  # noqa: BLE001 - a preparation ahead of time may fail silently: the frame is shown
            pass

    def _limit_threads(self) -> None:
        """Once, in the render thread: a lower priority than the GUI, and $FVR_RENDER_THREADS if set."""
        if self._threads_set:
            return
        self._threads_set = True
        lower_thread_priority()
        if not self._threads:
            return
        try:
            import numba  # noqa: PLC0415

            numba.set_num_threads(max(1, min(self._threads, numba.config.NUMBA_NUM_THREADS)))
        except (ImportError, ValueError):
            pass

    @Slot(int, object, object)
    def install(self, job_id: int, renderer: FourierRenderer, info: VolumeInfo) -> None:
        """Use new spectra from now on (the old ones are freed)."""
        if self._threads:
            renderer.threads = self._threads  # FFT threads of rendering and refinement
        self._renderer = renderer
        gc.collect()
        self.installed.emit(job_id, info)

    @Slot(object)
    def release(self, done: threading.Event) -> None:
        """Drop the renderer (to free memory for a new one) and set ``done``."""
        self._renderer = None
        gc.collect()
        self.released.emit()
        done.set()

    @Slot(object)
    def render_turntable(self, job: TurntableJob) -> None:
        """Render ``job.n_frames`` frames about the view's vertical axis and write them as a GIF."""
        renderer = self._renderer
        if renderer is None:
            self.turntable_failed.emit("no volume is loaded yet")
            return
        try:
            import imageio.v3 as iio  # noqa: PLC0415

            axis = np.asarray(job.rotation)[:, 1]  # image 'down' in world: the vertical axis on screen
            images = []
            window = job.window
            for k in range(job.n_frames):
                if job.cancel.is_set():
                    self.turntable_failed.emit("cancelled")
                    return
                turn = quaternion_to_matrix(axis_angle_quaternion(axis, 2.0 * math.pi * k / job.n_frames))
                frame = renderer.render(turn @ job.rotation, job.transfer, "final", job.image_size,
                                        antialias=job.antialias)
                if window is None:
                    window = auto_window(frame.image)
                images.append(window_to_uint8(frame.image, window, job.invert))
                self.turntable_progress.emit(k + 1, job.n_frames)
            # encode in memory, then write with a plain file: imageio writing to the path itself leaves a plugin
            # whose __del__ retries the open after a failure ('Exception ignored in: PluginV3.__del__' on stderr)
            data = iio.imwrite("<bytes>", np.stack(images), extension=".gif",
                               duration=int(round(1000.0 / job.fps)), loop=0)
            with open(job.path, "wb") as fh:
                fh.write(data)
        except OSError as exc:
            self.turntable_failed.emit(f"could not write the animation to {job.path}: {exc.strerror or exc}")
            return
        except Exception as exc:  # noqa: BLE001
            self.turntable_failed.emit(f"could not write the animation: {_message(exc)}")
            return
        self.turntable_finished.emit(job.path)


# ================================================================================= prepare thread
class PrepareWorker(QObject):
    """Loads volumes and builds FourierRenderers in its own thread.

    Signals
    -------
    progress(int, float, str)
        Job id, fraction 0..1 (loading is 0..0.1), message.
    prepared(int, object, object)
        Job id, the new FourierRenderer, its VolumeInfo (goes to RenderWorker.install).
    failed(int, str)
        Job id and a user-readable message.
    cancelled(int)
        Job id; the user cancelled.
    series_choice_needed(int, object)
        Job id and the loader's exception: a DICOM folder holds several series; ask which.
    raw_params_needed(int, object)
        Job id and the loader's RawParamsRequiredError: a headerless file; ask for its layout.
    too_large(int, object)
        The volume or its spectra would not fit in memory (job id, the exception): offer to downsample.
    release_requested(object)
        A threading.Event: the current renderer must be dropped to fit the new spectra (RenderWorker.release).
    """

    progress = Signal(int, float, str)
    prepared = Signal(int, object, object)
    failed = Signal(int, str)
    cancelled = Signal(int)
    series_choice_needed = Signal(int, object)
    raw_params_needed = Signal(int, object)
    too_large = Signal(int, object)
    release_requested = Signal(object)

    def __init__(self) -> None:
        super().__init__()
        self.has_renderer = False  # written by the GUI thread; a hint for the memory check

    @Slot(object)
    def prepare(self, job: PrepareJob) -> None:
        """Load ``job.source`` and build its spectra; emit prepared, failed or cancelled."""
        lower_thread_priority(PREPARE_NICE)
        last = [0.0]

        def report(fraction: float, message: str) -> None:
            now = time.perf_counter()
            if now - last[0] >= 0.05 or fraction >= 1.0:
                last[0] = now
                self.progress.emit(job.job_id, float(fraction), message)

        try:
            t0 = time.perf_counter()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                volume = self._load(job, report)
            notes = [str(w.message) for w in caught]
            meta_notes = volume.meta.get("warnings", []) if isinstance(volume.meta, dict) else []
            notes += [str(n) for n in (meta_notes if isinstance(meta_notes, (list, tuple)) else [meta_notes])]
            load_s = time.perf_counter() - t0
            if job.cancel.is_set():
                raise PreprocessCancelled("cancelled")
            self._make_room(job, volume)
            renderer = FourierRenderer(
                volume, basis=job.basis, n_spectra=job.n_spectra, image_size=job.image_size,
                progress=lambda f, m: report(0.1 + 0.9 * f, m), cancel=job.cancel.is_set,
                exact_edges=job.exact_edges, cache=default_cache(),
            )
            info = VolumeInfo(
                name=volume.name or (os.path.basename(job.path) if job.path else "volume"),
                path=job.path, kind=volume_kind(volume), shape=volume.shape, spacing=volume.spacing,
                units=volume.units, modality=volume.modality, value_range=renderer.value_range,
                floor=renderer.floor, values=np.array(renderer.grid.values), hist=np.array(renderer.hist),
                basis=job.basis, basis_description=renderer.basis.describe(),
                n_spectra=renderer.basis.n_spectra, image_size=renderer.image_size,
                field_of_view=renderer.field_of_view, nbytes=renderer.nbytes, load_seconds=load_s,
                preprocess_seconds=renderer.preprocess_seconds, job_id=job.job_id,
                warnings=tuple(dict.fromkeys(notes)),
                content=content_corners(volume, renderer.floor), center=np.array(volume.center),
            )
        except PreprocessCancelled:
            self.cancelled.emit(job.job_id)
            return
        except Exception as exc:  # noqa: BLE001 - every failure becomes a message
            if job.cancel.is_set():
                self.cancelled.emit(job.job_id)
            elif type(exc).__name__ == "MultipleSeriesError":
                self.series_choice_needed.emit(job.job_id, exc)
            elif type(exc).__name__ == "RawParamsRequiredError":
                self.raw_params_needed.emit(job.job_id, exc)
            elif type(exc).__name__ in ("VolumeTooLargeError", "NotEnoughMemoryError") and job.path:
                self.too_large.emit(job.job_id, exc)
            else:
                self.failed.emit(job.job_id, _message(exc))
            return
        del volume
        self.prepared.emit(job.job_id, renderer, info)

    def _load(self, job: PrepareJob, report: Callable[[float, str], None]) -> Volume:
        src = job.source
        if isinstance(src, Volume):
            return src
        if callable(src):
            report(0.0, f"making {job.label or 'the volume'}")
            return src()
        report(0.0, f"reading {os.path.basename(str(src).rstrip(os.sep))}")
        return load_volume(str(src), raw=job.raw, series_uid=job.series_uid,
                           progress=lambda f, m: report(0.1 * f, m), cancel=job.cancel.is_set,
                           downsample=job.downsample, spacing=job.spacing)

    def _make_room(self, job: PrepareJob, volume: Volume) -> None:
        """If the new spectra do not fit next to the current ones, ask the render worker to drop them."""
        if not self.has_renderer:
            return
        need = memory_estimate(volume.shape, job.n_spectra, exact_edges=job.basis == "svd")
        if need <= default_memory_limit():
            return
        done = threading.Event()
        self.release_requested.emit(done)
        while not done.wait(0.05):
            if job.cancel.is_set():
                raise PreprocessCancelled("cancelled")
        self.has_renderer = False


def _message(exc: BaseException) -> str:
    text = str(exc).strip()
    if isinstance(exc, MemoryError) and not text:
        return "not enough memory for this operation; use fewer terms or a smaller volume"
    if isinstance(exc, NotEnoughMemoryError):
        return text
    return text or type(exc).__name__


# =================================================================================== GUI-side front
class RenderService(QObject):
    """The GUI thread's side of the workers: coalesces requests and filters stale frames.

    One request is in flight at a time and at most one waits; a new request replaces the waiting one
    (latest wins). Frames of requests made before the current volume was installed are dropped.

    Signals
    -------
    frame_ready(object)
        A Frame to show (never stale).
    render_failed(int, str)
        Request id and message.
    diagnostics_ready(object)
        Dict from RenderWorker.diagnostics_ready (current volume only).
    volume_changed(object)
        VolumeInfo of newly installed spectra.
    volume_released()
        The current spectra were dropped to make room (nothing can be rendered until the next volume_changed).
    prepare_started(object)
        The PrepareJob now running.
    prepare_progress(float, str)
        Fraction and message of the running job.
    prepare_failed(str)
        Message of a job that failed.
    prepare_cancelled()
        The running job was cancelled.
    series_choice_needed(object, object)
        The PrepareJob and the loader's MultipleSeriesError.
    raw_params_needed(object, object)
    too_large(object, object)
        (PrepareJob, exception): the volume or its spectra would not fit; the window offers to downsample.
        The PrepareJob and the loader's RawParamsRequiredError.
    refine_cancelled()
        A refinement was interrupted by a newer request (it is retried when the view settles again).
    turntable_progress(int, int), turntable_finished(str), turntable_failed(str)
        Forwarded from RenderWorker.
    """

    frame_ready = Signal(object)
    render_failed = Signal(int, str)
    diagnostics_ready = Signal(object)
    volume_changed = Signal(object)
    volume_released = Signal()
    prepare_started = Signal(object)
    prepare_progress = Signal(float, str)
    prepare_failed = Signal(str)
    prepare_cancelled = Signal()
    series_choice_needed = Signal(object, object)
    raw_params_needed = Signal(object, object)
    too_large = Signal(object, object)
    refine_cancelled = Signal()
    turntable_progress = Signal(int, int)
    turntable_finished = Signal(str)
    turntable_failed = Signal(str)

    _render_requested = Signal(object, bool)
    _refine_requested = Signal(object, object)
    _prepare_requested = Signal(object)
    _turntable_requested = Signal(object)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self._in_flight: RenderRequest | None = None
        self._pending: RenderRequest | None = None
        self._max_sent_id = 0
        self._min_valid_id = 0
        self._last_shown_id = 0
        self._job: PrepareJob | None = None
        self._next_job: PrepareJob | None = None
        self._turntable: TurntableJob | None = None
        self.info: VolumeInfo | None = None
        self._interrupt = threading.Event()
        self._refine_ids: set[int] = set()
        self._no_estimate_ids: set[int] = set()
        self.refined_transfer: TransferFunction | None = None  # exact in the current spectra
        self.stale_dropped = 0  # frames dropped because a newer volume was installed
        self.sent_ids: list[int] = []  # ids actually sent to the worker, for tests and benchmarks

        self._render_thread = QThread()
        self._render_thread.setObjectName("fvr-render")
        self._prepare_thread = QThread()
        self._prepare_thread.setObjectName("fvr-prepare")
        self._render_worker = RenderWorker(threads=render_threads())
        self._prepare_worker = PrepareWorker()
        self._render_worker.moveToThread(self._render_thread)
        self._prepare_worker.moveToThread(self._prepare_thread)

        rw, pw = self._render_worker, self._prepare_worker
        self._render_requested.connect(rw.render)
        self._refine_requested.connect(rw.refine)
        rw.refine_cancelled.connect(self._on_refine_cancelled)
        self._turntable_requested.connect(rw.render_turntable)
        self._prepare_requested.connect(pw.prepare)
        pw.prepared.connect(rw.install)  # prepare thread -> render thread, queued
        pw.release_requested.connect(rw.release)
        rw.frame_ready.connect(self._on_frame_ready)
        rw.failed.connect(self._on_render_failed)
        rw.diagnostics_ready.connect(self._on_diagnostics_ready)
        rw.installed.connect(self._on_installed)
        rw.released.connect(self._on_released)
        rw.turntable_progress.connect(self.turntable_progress)
        rw.turntable_finished.connect(self._on_turntable_finished)
        rw.turntable_failed.connect(self._on_turntable_failed)
        pw.progress.connect(self._on_prepare_progress)
        pw.failed.connect(self._on_prepare_failed)
        pw.cancelled.connect(self._on_prepare_cancelled)
        pw.series_choice_needed.connect(self._on_series_choice_needed)
        pw.raw_params_needed.connect(self._on_raw_params_needed)
        pw.too_large.connect(self._on_too_large)
        self._render_thread.start()
        self._prepare_thread.start()

    # --------------------------------------------------------------------------------------- rendering
    @property
    def has_volume(self) -> bool:
        return self.info is not None

    @property
    def idle(self) -> bool:
        """True when no render request is in flight or waiting."""
        return self._in_flight is None and self._pending is None

    def request(self, request: RenderRequest, estimate: bool = True) -> None:
        """Ask for a frame; replaces any waiting request (latest wins). ``estimate=False`` skips the error
        estimate of a final frame (a few ms in the render thread), e.g. for the middle of a drag."""
        if not estimate:
            self._no_estimate_ids.add(request.id)
        self._max_sent_id = max(self._max_sent_id, request.id)
        if self.info is None:
            self._pending = request  # rendered once a volume is installed
            return
        # a refinement, or the view preparation that follows one, must not hold up interaction: both poll this
        self._interrupt.set()
        if self._in_flight is None:
            self._send(request)
        else:
            self._pending = request

    def refine(self, request: RenderRequest) -> bool:
        """When idle, make ``request.transfer`` exact in the background and render ``request``; True if sent."""
        if self.info is None or not self.idle:
            return False
        self._interrupt.clear()
        self._refine_ids.add(request.id)
        self._max_sent_id = max(self._max_sent_id, request.id)
        self._in_flight = request
        self.sent_ids.append(request.id)
        self._refine_requested.emit(request, self._interrupt)
        return True

    def is_refined(self, frame: Frame) -> bool:
        """True if ``frame`` was rendered with its transfer function refined (exact)."""
        return self.refined_transfer is not None and frame.transfer == self.refined_transfer

    @property
    def refining(self) -> bool:
        return self._in_flight is not None and self._in_flight.id in self._refine_ids

    @Slot(int)
    def _on_refine_cancelled(self, request_id: int) -> None:
        self._refine_ids.discard(request_id)
        self._release_and_send_next()
        self.refine_cancelled.emit()

    def _send(self, request: RenderRequest) -> None:
        self._in_flight = request
        self.sent_ids.append(request.id)
        estimate = request.id not in self._no_estimate_ids
        self._no_estimate_ids.clear()
        self._render_requested.emit(request, estimate)

    def _release_and_send_next(self) -> None:
        self._in_flight, nxt, self._pending = None, self._pending, None
        if nxt is not None and self.info is not None:
            self._send(nxt)
        elif nxt is not None:
            self._pending = nxt

    @Slot(object)
    def _on_frame_ready(self, frame: Frame) -> None:
        rid = frame.request_id or 0
        if rid in self._refine_ids:
            self._refine_ids.discard(rid)
            if rid >= self._min_valid_id:
                self.refined_transfer = frame.transfer
        self._release_and_send_next()
        if rid < self._min_valid_id or rid <= self._last_shown_id:
            self.stale_dropped += 1
            return
        self._last_shown_id = rid
        self.frame_ready.emit(frame)

    @Slot(int, str)
    def _on_render_failed(self, request_id: int, message: str) -> None:
        self._refine_ids.discard(request_id)
        self._release_and_send_next()
        if request_id >= self._min_valid_id:
            self.render_failed.emit(request_id, message)

    @Slot(int, object)
    def _on_diagnostics_ready(self, request_id: int, diag: dict) -> None:
        if request_id >= self._min_valid_id:
            self.diagnostics_ready.emit(diag)

    # ------------------------------------------------------------------------------------- preparation
    @property
    def preparing(self) -> PrepareJob | None:
        """The job being prepared, or None."""
        return self._job

    def open(self, job: PrepareJob) -> None:
        """Load and build in the background; a job already running is cancelled and this one follows."""
        if self._job is not None:
            self._job.cancel.set()
            self._next_job = job
            return
        self._start(job)

    def _start(self, job: PrepareJob) -> None:
        self._job = job
        self._prepare_worker.has_renderer = self.info is not None
        self.prepare_started.emit(job)
        self._prepare_requested.emit(job)

    def cancel_prepare(self) -> None:
        """Cancel the running preparation (the renderer's cancel callback reads this flag)."""
        self._next_job = None
        if self._job is not None:
            self._job.cancel.set()

    def _finish_job(self, job_id: int) -> bool:
        """Mark a job finished; start the queued one. True if ``job_id`` was the running job."""
        current = self._job is not None and self._job.job_id == job_id
        if current:
            self._job = None
            nxt, self._next_job = self._next_job, None
            if nxt is not None:
                self._start(nxt)
        return current

    @Slot(int, float, str)
    def _on_prepare_progress(self, job_id: int, fraction: float, message: str) -> None:
        if self._job is not None and self._job.job_id == job_id and not self._job.cancel.is_set():
            self.prepare_progress.emit(fraction, message)

    @Slot(int, str)
    def _on_prepare_failed(self, job_id: int, message: str) -> None:
        replaced = self._next_job is not None
        if self._finish_job(job_id) and not replaced:
            self.prepare_failed.emit(message)

    @Slot(int)
    def _on_prepare_cancelled(self, job_id: int) -> None:
        replaced = self._next_job is not None
        if self._finish_job(job_id) and not replaced:
            self.prepare_cancelled.emit()

    def _relay(self, signal: Signal, job_id: int, exc: object) -> None:
        """Finish the job and hand it, with the exception that needs the user, to the window."""
        job = self._job
        if self._finish_job(job_id) and job is not None:
            signal.emit(job, exc)

    @Slot(int, object)
    def _on_series_choice_needed(self, job_id: int, exc: object) -> None:
        self._relay(self.series_choice_needed, job_id, exc)

    @Slot(int, object)
    def _on_raw_params_needed(self, job_id: int, exc: object) -> None:
        self._relay(self.raw_params_needed, job_id, exc)

    @Slot(int, object)
    def _on_too_large(self, job_id: int, exc: object) -> None:
        self._relay(self.too_large, job_id, exc)

    @Slot(int, object)
    def _on_installed(self, job_id: int, info: VolumeInfo) -> None:
        self.info = info
        self.refined_transfer = None
        self._min_valid_id = self._max_sent_id + 1  # requests made before this point showed the old state
        self._pending = None
        self._finish_job(job_id)
        self.volume_changed.emit(info)

    @Slot()
    def _on_released(self) -> None:
        self.info = None
        self._min_valid_id = self._max_sent_id + 1
        self._pending = None
        self.volume_released.emit()

    # --------------------------------------------------------------------------------------- turntable
    def render_turntable(self, job: TurntableJob) -> None:
        """Render and write a turntable GIF in the render thread (progress, then finished or failed)."""
        self._turntable = job
        self._turntable_requested.emit(job)

    def cancel_turntable(self) -> None:
        if self._turntable is not None:
            self._turntable.cancel.set()

    @Slot(str)
    def _on_turntable_finished(self, path: str) -> None:
        self._turntable = None
        self.turntable_finished.emit(path)

    @Slot(str)
    def _on_turntable_failed(self, message: str) -> None:
        self._turntable = None
        self.turntable_failed.emit(message)

    # ---------------------------------------------------------------------------------------- shutdown
    def shutdown(self) -> None:
        """Cancel background work and stop both threads (waits for them)."""
        self.cancel_prepare()
        self.cancel_turntable()
        self._interrupt.set()
        self._pending = None
        for thread in (self._prepare_thread, self._render_thread):
            thread.quit()
        for thread in (self._prepare_thread, self._render_thread):
            thread.wait()
        self._render_worker._renderer = None  # the thread has stopped; free the spectra now
        self.info = None
