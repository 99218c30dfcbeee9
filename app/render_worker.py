"""RenderWorker: owns the FourierRenderer and renders requests, refinements and turntables in its own thread."""

from __future__ import annotations

import math
import os
import threading

import numpy as np
from PySide6.QtCore import QObject, Signal, Slot

from fvr_core import FourierRenderer, ImageGeometry, PreprocessCancelled, RenderRequest, View, available_memory
from fvr_core.display import auto_window
from fvr_core.display import to_uint8 as window_to_uint8
from fvr_core.effects import EffectsFrame, EffectsRequest, EffectsView
from fvr_core.views import axis_angle_quaternion, quaternion_to_matrix

from .jobs import (
    ExportJob,
    FailureKind,
    TurntableJob,
    VolumeInfo,
    lower_thread_priority,
    user_message,
)
from .movie import write_movie

__all__ = ["RenderWorker", "render_threads", "TURNTABLE_PLANES_BYTES"]

#: most bytes of class images an effects turntable holds at once: its frames are rendered in runs that fit
#: (each transfer function refined once per run), at most a quarter of the free memory
TURNTABLE_PLANES_BYTES = 512 * 2**20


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
    failed(int, str, object)
        The request with this id could not be rendered: the message (reads well alone) and a FailureKind
        (REFINE when the refinement of its transfer function failed).
    diagnostics_ready(int, object)
        For a request id: a dict with ``effective_weight`` ((values, w_t) when the transfer changed) and, for
        final frames, ``image_relative_error`` and ``paper_bound``.
    installed(int, object)
        New spectra (prepare job id, VolumeInfo) are in use from now on.
    released()
        The renderer was dropped to make room for new spectra.
    turntable_progress(int, int)
        Steps done, steps in all (frames; with colour classes, each class's image of a frame).
    turntable_finished(str, object)
        The movie's path, and the renderer's refined transfer function now (an effects turntable refines).
    turntable_failed(str, object)
        Message: the turntable could not be rendered or written; the refined transfer function now.
    turntable_cancelled(object)
        The user cancelled the turntable (nothing was written); the refined transfer function now.
    refine_cancelled(int)
        The refinement for this request id was interrupted by a newer request (nothing was rendered).
    export_progress(float, str), export_finished(object, object), export_failed(str), export_cancelled()
        An image export: refinement progress; the paths written and the renderer's refined transfer function
        now; the message; cancelled (nothing written).
    """

    frame_ready = Signal(object)
    failed = Signal(int, str, object)
    diagnostics_ready = Signal(int, object)
    installed = Signal(int, object)
    released = Signal()
    turntable_progress = Signal(int, int)
    turntable_finished = Signal(str, object)
    turntable_failed = Signal(str, object)
    turntable_cancelled = Signal(object)
    refine_cancelled = Signal(int)
    export_progress = Signal(float, str)
    export_finished = Signal(object, object)
    export_failed = Signal(str)
    export_cancelled = Signal()

    def __init__(self, threads: int | None = None) -> None:
        super().__init__()
        self._threads = threads
        self._threads_set = False
        self._renderer: FourierRenderer | None = None
        self._view: View | None = None  # the view of the last frame (the renderer keeps its images)
        self._effects: EffectsView | None = None  # colour classes, depth cue, shading (fvr_core.effects)

    @Slot(object, bool)
    def render(self, request: RenderRequest, estimate: bool = True) -> None:
        """Render one request and emit frame_ready or failed, then the diagnostics (the error estimate only
        for final frames with ``estimate``)."""
        renderer = self._renderer
        if renderer is None:
            self.failed.emit(request.id, "no volume is loaded yet", FailureKind.RENDER)
            return
        self._limit_threads()
        effects = isinstance(request, EffectsRequest) and request.effects.active
        try:
            if effects:
                frame = self._effects_of(renderer).render(request)  # type: ignore[arg-type]
            else:
                frame = self._view_of(renderer, request).render(request.transfer, request.antialias, request.id)
        except Exception as exc:
            self.failed.emit(request.id, user_message(exc), FailureKind.RENDER)
            return
        self._emit_frame(renderer, request, frame, estimate)

    def _effects_of(self, renderer: FourierRenderer) -> EffectsView:
        if self._effects is None or self._effects.renderer is not renderer:
            self._effects = EffectsView(renderer)
        return self._effects

    def _emit_frame(self, renderer: FourierRenderer, request: RenderRequest, frame, estimate: bool) -> None:
        """The diagnostics of ``frame``, then the frame."""
        try:
            # no caching across requests here: the GUI may drop a request's diagnostics as stale, and then the
            # next request needs its own (the weight costs ~0.1 ms, the estimate a few ms per final frame)
            values, wt = renderer.effective_weight(request.transfer)
            diag: dict = {"effective_weight": (np.array(values), np.array(wt)), "transfer": request.transfer}
            if request.quality == "final" and estimate:
                if isinstance(request, EffectsRequest) and request.effects.active:
                    diag.update(self._effects_of(renderer).estimate(request, frame))  # type: ignore[arg-type]
                else:
                    diag.update(renderer.error_estimate(request.rotation, request.transfer, frame))
        except Exception as exc:
            diag = {"error": user_message(exc)}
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
            self.failed.emit(request.id, "no volume is loaded yet", FailureKind.RENDER)
            return
        self._limit_threads()
        if isinstance(request, EffectsRequest) and request.effects.active:
            self._settle_effects(renderer, request, interrupt)
            return
        if renderer.refined_transfer != request.transfer:
            try:
                renderer.refine(request.transfer, cancel=interrupt.is_set)
            except PreprocessCancelled:
                self.refine_cancelled.emit(request.id)
                return
            except Exception as exc:
                self.failed.emit(request.id, f"could not refine the image: {user_message(exc)}", FailureKind.REFINE)
                return
        if interrupt.is_set():
            self.refine_cancelled.emit(request.id)  # refined, but a newer request is waiting: serve it first
            return
        self.render(request)
        # the refined frame sliced only its exact spectrum: make the view's M images now, while the user looks,
        # so that the first threshold change here only reweights (stopped at once by any newer request)
        try:
            renderer.prepare_view(request.rotation, request.quality, request.image_size, interrupt=interrupt.is_set)
        except Exception:
            pass

    def _settle_effects(self, renderer: FourierRenderer, request: EffectsRequest, interrupt: threading.Event) -> None:
        """The exact frame of an effects request: each of its transfer functions refined in turn."""
        try:
            frame = self._effects_of(renderer).render(request, settle=interrupt.is_set)
        except PreprocessCancelled:
            self.refine_cancelled.emit(request.id)
            return
        except Exception as exc:
            self.failed.emit(request.id, f"could not refine the image: {user_message(exc)}", FailureKind.REFINE)
            return
        if interrupt.is_set():
            self.refine_cancelled.emit(request.id)
            return
        self._emit_frame(renderer, request, frame, True)

    def _view_of(self, renderer: FourierRenderer, request: RenderRequest) -> View:
        """The View the request is drawn on: the one held if it is the same view (its further transfer
        functions are weighted sums of its images), else a new one, held from now on."""
        view = renderer.view(request.rotation, request.quality, request.image_size)
        held = self._view
        if held is not None and held.renderer is renderer and held.key == view.key:
            return held
        self._view = view
        return view

    def _limit_threads(self) -> None:
        """Once, in the render thread: a lower priority than the GUI, and $FVR_RENDER_THREADS if set."""
        if self._threads_set:
            return
        self._threads_set = True
        lower_thread_priority()
        if not self._threads:
            return
        try:
            import numba

            numba.set_num_threads(max(1, min(self._threads, numba.config.NUMBA_NUM_THREADS)))
        except (ImportError, ValueError):
            pass

    @Slot(int, object, object)
    def install(self, job_id: int, renderer: FourierRenderer, info: VolumeInfo) -> None:
        """Use new spectra from now on (the old ones are freed)."""
        if self._threads:
            renderer.threads = self._threads  # FFT threads of rendering and refinement
        self._view = None  # it holds the old renderer
        self._effects = None
        self._renderer = renderer  # the old one is freed here (no reference cycles; see main_window's collector)
        self.installed.emit(job_id, info)

    @Slot(object)
    def release(self, done: threading.Event) -> None:
        """Drop the renderer (to free memory for a new one) and set ``done``."""
        self._view = None  # it holds the renderer
        self._effects = None
        self._renderer = None
        self.released.emit()
        done.set()

    @Slot(object)
    def render_turntable(self, job: TurntableJob) -> None:
        """Render ``job.n_frames`` frames about the view's vertical axis and write them (GIF or MP4, sidecar); with
        active ``job.effects`` their frames (:meth:`_effects_turntable`), RGB for colour classes."""
        renderer = self._renderer
        if renderer is None:
            self.turntable_failed.emit("no volume is loaded yet", None)
            return
        self._limit_threads()
        effects = job.effects is not None and job.effects.active
        try:
            geometries = self._turntable_geometries(renderer, job)
            if effects:
                frames = self._effects_turntable(renderer, job, geometries)
            else:
                frames = self._grey_turntable(renderer, job, geometries)
            images, window, exact = [], job.window, True
            for frame in frames:
                if frame is None:
                    self.turntable_cancelled.emit(renderer.refined_transfer)
                    return
                if window is None:  # one window for all frames (a colour frame's image: its brightest channel)
                    window = auto_window(frame.image)
                shown = frame.rgb if isinstance(frame, EffectsFrame) and frame.rgb is not None else frame.image
                images.append(window_to_uint8(shown, window, job.invert))
                exact = exact and (frame.exact if isinstance(frame, EffectsFrame) else True)
            assert window is not None
            record = dict(job.record or {})
            record.setdefault("display", {})["window"] = [float(window[0]), float(window[1])]  # type: ignore[index]
            if effects:
                record["exact"] = bool(exact)
            write_movie(job.path, np.stack(images), job.fps, record)
        except OSError as exc:
            self.turntable_failed.emit(
                f"could not write the animation to {job.path}: {exc.strerror or exc}", renderer.refined_transfer
            )
            return
        except Exception as exc:
            self.turntable_failed.emit(f"could not write the animation: {user_message(exc)}", renderer.refined_transfer)
            return
        self.turntable_finished.emit(job.path, renderer.refined_transfer)

    @staticmethod
    def _turntable_geometries(renderer: FourierRenderer, job: TurntableJob) -> list[ImageGeometry]:
        """Each frame's image geometry: the view turned by k / n of a turn about its vertical axis (image 'down'
        in world) through the volume centre; the export's region turned with it when the job has one, else the
        whole field of view at ``job.image_size``."""
        axis = np.asarray(job.rotation)[:, 1]
        out = []
        for k in range(job.n_frames):
            turn = quaternion_to_matrix(axis_angle_quaternion(axis, 2.0 * math.pi * k / job.n_frames))
            rotation = turn @ job.rotation
            if job.shape is None or job.centre is None or job.pixel_size is None:
                out.append(renderer.geometry(rotation, "final", job.image_size))
                continue
            pivot = np.asarray(job.centre if job.pivot is None else job.pivot, dtype=float)
            centre = pivot + turn @ (np.asarray(job.centre, dtype=float) - pivot)
            rows, cols = job.shape
            square = renderer.geometry(rotation, "final", max(rows, cols), job.pixel_size, centre)
            out.append(ImageGeometry(square.rotation, square.centre, square.pixel_size, (rows, cols)))
        return out

    def _grey_turntable(self, renderer: FourierRenderer, job: TurntableJob, geometries: list[ImageGeometry]):
        """The grey frames one by one (None once cancelled), progress told after each."""
        for k, geo in enumerate(geometries):
            if job.cancel.is_set():
                yield None
                return
            yield View(renderer, geo, "final").render(job.transfer, antialias=job.antialias)
            self.turntable_progress.emit(k + 1, len(geometries))

    def _effects_turntable(self, renderer: FourierRenderer, job: TurntableJob, geometries: list[ImageGeometry]):
        """The effects frames (None once cancelled) from :meth:`EffectsView.render_many`, in runs of frames whose
        class images fit in memory (each transfer function refined once per run), each transfer function settled
        when ``job.refine`` (the basis's images where a refinement fails, the sidecar then says not exact)."""
        assert job.effects is not None
        n_tf = max(1, len(job.effects.classes))
        rows, cols = geometries[0].shape
        room = available_memory()
        budget = min(TURNTABLE_PLANES_BYTES, 0.25 * room) if room is not None else TURNTABLE_PLANES_BYTES
        # a finished frame holds its class images, its RGB image and its grey one: float32 planes each
        run = max(1, int(budget // (4.0 * (n_tf + 4) * rows * cols)))
        request = EffectsRequest(job.rotation, job.transfer, "final", None, job.antialias, effects=job.effects)
        view = EffectsView(renderer)  # its own: the class images kept for the screen's view stay as they are
        n, settle = len(geometries), job.refine
        units = n * n_tf  # progress: one unit per transfer function's image of a frame

        for start in range(0, n, run):
            chunk = geometries[start : start + run]

            def progress(fraction: float, _message: str, start: int = start, size: int = len(chunk)) -> None:
                self.turntable_progress.emit(int(round(n_tf * start + fraction * n_tf * size)), units)

            try:
                frames = view.render_many(request, chunk, settle, job.cancel.is_set, progress)
            except PreprocessCancelled:
                yield None
                return
            except MemoryError:
                raise
            except Exception:
                if not settle:
                    raise
                settle = False  # a refinement failed: the basis's images from here on, not exact
                try:
                    frames = view.render_many(request, chunk, False, job.cancel.is_set, progress)
                except PreprocessCancelled:
                    yield None
                    return
            yield from frames

    @Slot(object)
    def render_export(self, job: ExportJob) -> None:
        """Refine ``job.transfer`` (exact; if ``job.refine``), render the job's region at its pixels and write it
        (``job.write``); when the refinement fails the image is the basis's, and ``write`` is told it is not exact.
        With active ``job.effects`` the region's EffectsFrame is rendered instead (:meth:`_export_effects`)."""
        renderer = self._renderer
        if renderer is None:
            self.export_failed.emit("no volume is loaded yet")
            return
        self._limit_threads()
        try:
            if job.effects is not None and job.effects.active:
                done = self._export_effects(renderer, job)
                if done is None:
                    self.export_cancelled.emit()
                    return
                frame, exact = done
            else:
                exact = renderer.refined_transfer == job.transfer
                if not exact and job.refine:
                    try:
                        renderer.refine(
                            job.transfer,
                            progress=lambda f, m: self.export_progress.emit(0.9 * f, m),
                            cancel=job.cancel.is_set,
                        )
                        exact = True
                    except PreprocessCancelled:
                        self.export_cancelled.emit()
                        return
                    except Exception:
                        exact = False
                if job.cancel.is_set():
                    self.export_cancelled.emit()
                    return
                self.export_progress.emit(0.9, "rendering the export")
                geo = self._export_geometry(renderer, job, 1 if exact else 1.5 * renderer.basis.n_spectra)
                frame = View(renderer, geo, "final").render(job.transfer, antialias=job.antialias)
            self.export_progress.emit(0.97, "writing the export")
            written = job.write(frame, exact)
        except OSError as exc:
            self.export_failed.emit(f"could not write {job.path}: {exc.strerror or exc}")
            return
        except Exception as exc:
            self.export_failed.emit(user_message(exc))
            return
        self.export_finished.emit(written, renderer.refined_transfer)

    @staticmethod
    def _export_geometry(renderer: FourierRenderer, job: ExportJob, images: float) -> ImageGeometry:
        """The export's region as an ImageGeometry; MemoryError naming the fix when ``images`` complex images of
        its working size would not fit in the free memory."""
        rows, cols = job.shape
        # the renderer checks the rotation and that the pixels' line integrals fit float32 images
        square = renderer.geometry(job.rotation, "final", max(rows, cols), job.pixel_size, job.centre)
        geo = ImageGeometry(square.rotation, square.centre, square.pixel_size, (rows, cols))
        work = renderer.working_geometry(geo)  # larger than geo where it must hold the whole projection
        # an inexact image slices all M spectra: M complex images of the working size and their int16 copy
        need = images * 8.0 * work.shape[0] * work.shape[1]
        room = available_memory()
        if room is not None and need > 0.8 * room:
            raise MemoryError(
                f"the export needs {need / 2**30:.1f} GiB for its {work.shape[1]} x "
                f"{work.shape[0]} working image but {room / 2**30:.1f} GiB are free; choose a "
                "coarser export resolution (File > Export resolution) or zoom out"
            )
        return geo

    def _export_effects(self, renderer: FourierRenderer, job: ExportJob) -> tuple[EffectsFrame, bool] | None:
        """The EffectsFrame of ``job.effects`` on the job's region, each transfer function settled first when
        ``job.refine`` (the basis's images where settling fails), or None when cancelled."""
        assert job.effects is not None
        # the classes' images start from the basis (M images of the working size) before they are settled
        geo = self._export_geometry(renderer, job, 1.5 * renderer.basis.n_spectra + len(job.effects.classes))
        request = EffectsRequest(job.rotation, job.transfer, "final", None, job.antialias, effects=job.effects)
        view = EffectsView(renderer)  # its own: the class images kept for the screen's view stay as they are

        def progress(fraction: float, message: str) -> None:
            self.export_progress.emit(0.9 * fraction, message)

        self.export_progress.emit(0.0, "rendering the export")
        frame = None
        if job.refine:
            try:
                frame = view.render(request, settle=job.cancel.is_set, geometry=geo, progress=progress)
            except PreprocessCancelled:
                return None
            except MemoryError:
                raise
            except Exception:
                frame = None  # the basis's images, not exact (the sidecar says so)
        if job.cancel.is_set():
            return None
        if frame is None:
            frame = view.render(request, geometry=geo)
        return frame, frame.exact
