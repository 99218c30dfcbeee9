"""VolumeInstaller: what happens when new spectra are in use (the model's volume, transfer function and view),
and the progress of a load in the status bar while they are built."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
from PySide6.QtCore import QObject, QSettings, Qt, Signal
from PySide6.QtWidgets import QLabel, QProgressBar, QPushButton

from fvr_core import TransferFunction, default_threshold, named_view
from fvr_core.effects import Effects

from .canvas import ImageCanvas
from .effects_model import EffectsModel
from .jobs import PrepareJob, VolumeInfo
from .model import Framing, ViewModel
from .panels import PanelSync
from .recent import RecentFiles
from .scheduler import RenderScheduler
from .service import RenderService

__all__ = ["VolumeInstaller", "PrepareProgress", "default_transfer"]


def default_transfer(info: VolumeInfo) -> TransferFunction:
    """The transfer function a volume opens with: ``fvr_core.default_threshold`` (as ``fvr render``)."""
    return TransferFunction.threshold(default_threshold(info.values, info.hist, info.floor, info.units))


class VolumeInstaller(QObject):
    """Puts a newly built volume into the model: the transfer function, view and effects this file was last shown
    with (Open recent's memory; a file never opened before gets the modality's default transfer function and
    keeps the effects shown), or the command line's; the view is kept on a rebuild; auto window and zoom to fit.

    Signals
    -------
    volume_loaded(object)
        VolumeInfo of a newly installed volume (after the model, the view and the title follow it).
    """

    volume_loaded = Signal(object)

    def __init__(
        self,
        model: ViewModel,
        service: RenderService,
        scheduler: RenderScheduler,
        panels: PanelSync,
        canvas: ImageCanvas,
        recent: RecentFiles,
        settings: QSettings,
        scripted: bool,
        show_error: Callable[..., None],
        status: Callable[[str, int], None],
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self._model, self._scheduler, self._panels, self._canvas = model, scheduler, panels, canvas
        self._recent, self._settings, self._scripted = recent, settings, scripted
        self._show_error, self._status = show_error, status
        self.keep_rotation = False  # the next volume keeps the view (a rebuild of the same volume)
        #: the volume being (or last) installed is the one shown before, rebuilt or cropped (not a new file)
        self.same_volume = False
        self.refit = False  # the next volume is zoomed to fit even when it keeps the view (a new crop)
        self.pending_state: dict | None = None  # transfer / view to apply to the next volume (launcher)
        self._current_job: PrepareJob | None = None
        self.loaded_job: PrepareJob | None = None  # the load of the volume shown: a rebuild repeats it
        self._started_jobs: dict[int, PrepareJob] = {}
        self._effects: EffectsModel | None = None
        self._installing = False  # within _on_volume_changed: the state is half the old file's
        service.prepare_started.connect(self._on_prepare_started)
        service.volume_changed.connect(self._on_volume_changed)
        service.volume_released.connect(self._on_volume_released)
        model.transfer_change_finished.connect(self._remember_view)
        model.rotation_change_finished.connect(self._remember_view)
        canvas.framing_change_finished.connect(self._remember_view)

    def follow_effects(self, effects: EffectsModel) -> None:
        """Remember each file's effects too (each finished change), and restore them when it is opened again."""
        self._effects = effects
        effects.changed.connect(lambda _e, finished: finished and not self._installing and self._remember_view())

    def set_pending_state(
        self,
        mode: str | None = None,
        lo: float | None = None,
        hi: float | None = None,
        soft: float | None = None,
        rotation: np.ndarray | None = None,
    ) -> None:
        """Transfer-function fields and/or a rotation for the next volume installed (the command line);
        fields not given keep the volume's default."""
        d: dict = {k: v for k, v in (("mode", mode), ("lo", lo), ("hi", hi), ("soft", soft)) if v is not None}
        if rotation is not None:
            d["rotation"] = np.asarray(rotation, dtype=float)
        self.pending_state = d or None

    def _on_prepare_started(self, job: PrepareJob) -> None:
        self._current_job = job
        # the job a finished volume came from (by its VolumeInfo.job_id: the next job may have started already);
        # the last four, replaced whole
        self._started_jobs = {**{k: v for k, v in self._started_jobs.items() if k != job.job_id}, job.job_id: job}
        while len(self._started_jobs) > 4:
            del self._started_jobs[next(iter(self._started_jobs))]

    def _on_volume_changed(self, info: VolumeInfo) -> None:
        self._installing = True
        try:
            self._install(info)
        finally:
            self._installing = False

    def _install(self, info: VolumeInfo) -> None:
        job = self._started_jobs.get(info.job_id, self._current_job)
        if job is not None and info.crop_dropped:
            # a remembered crop that no longer fits was dropped (the note says so): a rebuild repeats the whole
            # volume, and Open recent forgets the crop
            job = replace(job, crop_mm=None, crop_check=None)
        self.loaded_job = job
        same_volume = self.same_volume = self.keep_rotation and self._model.info is not None
        model = self._model
        tf, remembered_rotation, framing = (model.transfer, None, None) if same_volume else self._initial_state(info)
        effects = None if same_volume else self._remembered_effects(info)
        model.set_volume(info)  # the panels take the new ranges and histogram
        self._recent.add(self.loaded_job, info)
        pending = self.pending_state or {}
        self.pending_state = None
        if any(k in pending for k in ("mode", "lo", "hi", "soft")):
            mode = pending.get("mode", tf.mode)
            lo = float(pending.get("lo", tf.lo))
            hi = pending.get("hi", tf.hi if tf.hi is not None else info.value_range[1])
            tf = TransferFunction(
                mode, lo, float(hi) if mode == "window" else None, float(pending.get("soft", tf.soft))
            )
        if not same_volume:
            # the field of view is the volume's diagonal (no view ever clips); fit the largest side instead
            extent = max(n * s for n, s in zip(info.shape, info.spacing))
            self._canvas.set_fit_zoom(min(1.6, info.field_of_view / max(extent, 1e-9)))
            model.set_display(auto_window=True)  # auto window/level on load
        model.set_transfer(tf, finished=False)
        if effects is not None and self._effects is not None:
            self._effects.restore(*effects)
        rotation = pending.get("rotation")
        if rotation is None:
            rotation = model.rotation if same_volume else remembered_rotation
        if rotation is None:
            rotation = named_view("anterior")
        model.set_rotation(rotation, finished=True)  # renders final
        if not same_volume or self.refit:
            self._scheduler.zoom_to_fit()  # the object, not the air around it (and what F goes back to)
            if framing is not None and not self.refit and "rotation" not in pending:  # as it was last shown
                self._canvas.set_framing(framing)
            self._remember_view()  # this file's framing, not the previous file's
        self.refit = False
        self._canvas.set_info_text(self._panels.info_line())
        self._status(
            f"{info.name}: {info.shape[0]}×{info.shape[1]}×{info.shape[2]} voxels, "
            f"{info.basis_description}, built in {info.preprocess_seconds:.1f} s",
            8000,
        )
        if info.warnings:
            self._show_error("Opened with warnings", "\n".join(info.warnings), warning=True)
        self.volume_loaded.emit(info)

    def _initial_state(self, info: VolumeInfo) -> tuple[TransferFunction, np.ndarray | None, Framing | None]:
        """The transfer function, rotation and framing (zoom and pan) this file was last shown with (Open recent
        remembers them per file), if they fit; else the modality's default (``default_transfer``), no rotation
        and no framing (zoom to fit)."""
        memory = self._recent.remembered(self.loaded_job, info)
        tf, rotation, framing = default_transfer(info), None, None
        try:
            d = memory.get("transfer")
            if d:
                known = TransferFunction(
                    d["mode"],
                    float(d["lo"]),
                    None if d.get("hi") is None else float(d["hi"]),
                    float(d.get("soft", 0.0)),
                )
                lo, hi = info.value_range
                if lo <= known.lo <= hi and (known.hi is None or known.hi <= hi):
                    tf = known
            r = memory.get("rotation")
            if r is not None:
                m = np.asarray(r, dtype=float).reshape(3, 3)
                if np.all(np.isfinite(m)) and np.allclose(m @ m.T, np.eye(3), atol=1e-6):
                    rotation = m
            f = memory.get("framing")
            if f is not None:
                zoom, u, v = (float(x) for x in f)
                if np.all(np.isfinite((zoom, u, v))) and zoom > 0:
                    framing = (zoom, u, v)
        except (ValueError, KeyError, TypeError):  # a damaged settings entry: the defaults
            pass
        return tf, rotation, framing

    def _remembered_effects(self, info: VolumeInfo) -> tuple[Effects, str] | None:
        """The effects this file was last shown with and their preset's name (None: none remembered, the
        effects shown stay); a damaged entry gives no effects (with a message), never an error."""
        memory = self._recent.remembered(self.loaded_job, info)
        if self._effects is None or "effects" not in memory:
            return None
        try:
            return Effects.from_dict(memory["effects"]), str(memory.get("effects_preset", ""))
        except ValueError as exc:
            self._status(
                f"The remembered colour classes, depth cue and shading of {info.name} are unusable ({exc})", 8000
            )
            return Effects(), ""

    def _remember_view(self, *_args: object) -> None:
        if self._model.info is not None and not self._scripted:
            effects = self._effects
            self._recent.remember_view(
                self._model.transfer,
                self._model.rotation,
                self._canvas.framing(),
                None if effects is None else effects.effects,
                "" if effects is None else effects.preset,
            )

    def _on_volume_released(self) -> None:
        self._model.set_volume(None)
        self._canvas.set_placeholder("Making room for the new volume…")


class PrepareProgress(QObject):
    """The status bar's progress of a load or build (label, bar, Cancel button), and its end."""

    def __init__(
        self,
        service: RenderService,
        scheduler: RenderScheduler,
        canvas: ImageCanvas,
        label: QLabel,
        bar: QProgressBar,
        cancel_button: QPushButton,
        show_error: Callable[..., None],
        status: Callable[[str, int], None],
        parent: QObject | None = None,
    ) -> None:
        super().__init__(parent)
        self._service, self._scheduler, self._canvas = service, scheduler, canvas
        self._label, self._bar, self._cancel_button = label, bar, cancel_button
        self._show_error, self._status = show_error, status
        cancel_button.clicked.connect(self.cancel)
        service.prepare_started.connect(self._on_started)
        service.prepare_progress.connect(self._on_progress)
        service.prepare_failed.connect(self._on_failed)
        service.prepare_cancelled.connect(self._on_cancelled)
        for signal in (service.series_choice_needed, service.raw_params_needed, service.too_large):
            signal.connect(self.hide)  # the opener asks the user what to do
        service.volume_changed.connect(self.hide)

    def cancel(self) -> None:
        """Cancel loading or building spectra (the renderer's cancel callback sees the flag)."""
        if self._service.preparing is not None:
            self._service.cancel_prepare()
            self._label.setText("cancelling…")

    def _on_started(self, job: PrepareJob) -> None:
        self._bar.setValue(0)
        self._label.setText(f"{job.label}: starting")
        for w in (self._label, self._bar, self._cancel_button):
            w.show()
        if self._scheduler.frame is None:
            self._canvas.set_placeholder(f"Opening {job.label}…")
        self._status(f"Opening {job.label} in the background…", 4000)

    def _on_progress(self, fraction: float, message: str) -> None:
        value = int(1000 * fraction)
        if abs(value - self._bar.value()) >= 5 or value >= 1000:
            self._bar.setValue(value)
        text = self._label.fontMetrics().elidedText(message, Qt.TextElideMode.ElideRight, 236)
        if text != self._label.text():
            self._label.setText(text)
        if self._scheduler.frame is None:
            self._canvas.set_placeholder(f"{message}… {100 * fraction:.0f} %")

    def hide(self, *_args: object) -> None:
        for w in (self._label, self._bar, self._cancel_button):
            w.hide()
        if self._scheduler.frame is None:
            self._canvas.set_placeholder("Open a volume (Ctrl+O) or drop a file here")

    def _on_failed(self, message: str) -> None:
        self.hide()
        self._show_error("Cannot open the volume", message)

    def _on_cancelled(self) -> None:
        self.hide()
        self._status("Cancelled; the current view is unchanged.", 5000)
