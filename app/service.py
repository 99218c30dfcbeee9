"""RenderService: the GUI thread's front of the two worker threads (the only place that creates threads).

It coalesces render requests (one in flight, one pending, latest wins) and filters stale frames. The two sides
talk only through queued signals; a FourierRenderer is built in the prepare thread and then handed over to the
render thread, which alone uses it. Building new spectra (another volume, other terms or basis) therefore never
stops the current view from rendering.
"""

from __future__ import annotations

import threading

from PySide6.QtCore import QObject, QThread, Signal, Slot

from fvr_core import Frame, RenderRequest, TransferFunction
from fvr_core.effects import EffectsFrame

from .jobs import ExportJob, FailureKind, PrepareJob, TurntableJob, VolumeInfo, share_the_gil_often
from .prepare_worker import PrepareWorker
from .render_worker import RenderWorker, render_threads

__all__ = ["RenderService"]


class RenderService(QObject):
    """The GUI thread's side of the workers: coalesces requests and filters stale frames.

    One request is in flight at a time and at most one waits; a new request replaces the waiting one
    (latest wins). Frames of requests made before the current volume was installed are dropped.

    Signals
    -------
    frame_ready(object)
        A Frame to show (never stale).
    render_failed(int, str, object)
        Request id, message and FailureKind.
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
    turntable_progress(int, int), turntable_finished(str), turntable_failed(str), turntable_cancelled()
        Forwarded from RenderWorker (the refined transfer function it reports is kept here).
    export_progress(float, str), export_finished(object), export_failed(str), export_cancelled()
        An image export's progress, the paths written, the failure's message, its cancellation.
    """

    frame_ready = Signal(object)
    render_failed = Signal(int, str, object)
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
    turntable_cancelled = Signal()
    export_progress = Signal(float, str)
    export_finished = Signal(object)
    export_failed = Signal(str)
    export_cancelled = Signal()

    _render_requested = Signal(object, bool)
    _refine_requested = Signal(object, object)
    _prepare_requested = Signal(object)
    _turntable_requested = Signal(object)
    _export_requested = Signal(object)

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
        self._export: ExportJob | None = None
        self.info: VolumeInfo | None = None
        self._interrupt = threading.Event()
        self._refine_ids: set[int] = set()
        self._no_estimate_ids: set[int] = set()
        self.refined_transfer: TransferFunction | None = None  # exact in the current spectra
        self.stale_dropped = 0  # frames dropped because a newer volume was installed

        share_the_gil_often()  # the GUI thread shares the GIL with the worker threads made here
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
        self._export_requested.connect(rw.render_export)
        rw.export_progress.connect(self.export_progress)
        rw.export_finished.connect(self._on_export_finished)
        rw.export_failed.connect(lambda message: self._end_export(self.export_failed, message))
        rw.export_cancelled.connect(lambda: self._end_export(self.export_cancelled))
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
        rw.turntable_cancelled.connect(self._on_turntable_cancelled)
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
        self._refine_requested.emit(request, self._interrupt)
        return True

    def is_refined(self, frame: Frame) -> bool:
        """True if ``frame`` was rendered with its transfer function refined (exact)."""
        if isinstance(frame, EffectsFrame):
            return frame.exact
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
            if rid >= self._min_valid_id:  # an effects frame refined its transfer functions in turn
                self.refined_transfer = frame.refined_after if isinstance(frame, EffectsFrame) else frame.transfer
        self._release_and_send_next()
        if rid < self._min_valid_id or rid <= self._last_shown_id:
            self.stale_dropped += 1
            return
        self._last_shown_id = rid
        self.frame_ready.emit(frame)

    @Slot(int, str, object)
    def _on_render_failed(self, request_id: int, message: str, kind: FailureKind) -> None:
        self._refine_ids.discard(request_id)
        self._release_and_send_next()
        if request_id >= self._min_valid_id:
            self.render_failed.emit(request_id, message, kind)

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
        """Render and write a turntable (GIF or MP4, grey or with effects) in the render thread (progress, then
        finished, failed or cancelled)."""
        self._turntable = job
        self._interrupt.set()  # a refinement in flight gives way (it is retried when the view settles)
        self._turntable_requested.emit(job)

    def cancel_turntable(self) -> None:
        if self._turntable is not None:
            self._turntable.cancel.set()

    # an effects turntable refines its transfer functions in turn: frames of the last one are exact afterwards,
    # and a refinement it cancelled leaves none
    @Slot(str, object)
    def _on_turntable_finished(self, path: str, refined: TransferFunction | None) -> None:
        self._turntable, self.refined_transfer = None, refined
        self.turntable_finished.emit(path)

    @Slot(str, object)
    def _on_turntable_failed(self, message: str, refined: TransferFunction | None) -> None:
        self._turntable, self.refined_transfer = None, refined
        self.turntable_failed.emit(message)

    @Slot(object)
    def _on_turntable_cancelled(self, refined: TransferFunction | None) -> None:
        self._turntable, self.refined_transfer = None, refined
        self.turntable_cancelled.emit()

    # ------------------------------------------------------------------------------------------ export
    @property
    def exporting(self) -> bool:
        return self._export is not None

    def render_export(self, job: ExportJob) -> None:
        """Render and write an export in the render thread (progress, then finished, failed or cancelled)."""
        self._export = job
        self._interrupt.set()  # a refinement in flight gives way (it is retried when the view settles)
        self._export_requested.emit(job)

    def cancel_export(self) -> None:
        if self._export is not None:
            self._export.cancel.set()

    def _end_export(self, signal: Signal, *args: object) -> None:
        self._export = None
        signal.emit(*args)

    @Slot(object, object)
    def _on_export_finished(self, paths: list, refined: TransferFunction | None) -> None:
        self.refined_transfer = refined  # the export refined its transfer function: frames of it are exact
        self._end_export(self.export_finished, paths)

    # ---------------------------------------------------------------------------------------- shutdown
    def shutdown(self) -> None:
        """Cancel background work and stop both threads (waits for them)."""
        self.cancel_prepare()
        self.cancel_turntable()
        self.cancel_export()
        self._interrupt.set()
        self._pending = None
        for thread in (self._prepare_thread, self._render_thread):
            thread.quit()
        for thread in (self._prepare_thread, self._render_thread):
            thread.wait()
        # the thread has stopped; free the spectra now (the held View holds the renderer too)
        self._render_worker._view = None
        self._render_worker._effects = None
        self._render_worker._renderer = None
        self.info = None
