"""ControlsPanel: transfer-function controls (data units), spectra settings, error estimate and display window.

The panel is bound to the ViewModel: edits call the model's setters, and the model's changes are shown (with
the widgets' signals blocked) unless the widgets show them already.
"""

from __future__ import annotations

import math

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSlider,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from fvr_core import BASES, TransferFunction, memory_estimate

from .display_box import DisplayBox
from .jobs import VolumeInfo
from .model import DisplaySettings, ViewModel
from .widgets import NumberSpinBox, error_colour, signals_blocked

__all__ = ["ControlsPanel", "ValueSlider", "signals_blocked"]

_MODES = (
    ("above", "Keep above τ  (value ≥ τ)"),
    ("below", "Keep below τ  (value < τ)"),
    ("window", "Window  (lo ≤ value ≤ hi)"),
)


class ValueSlider(QWidget):
    """A slider and a spin box for one value in data units, kept in step.

    Signals
    -------
    value_changed(float)
        During a slider drag.
    value_change_finished(float)
        After a release, a key press or a typed value.
    """

    value_changed = Signal(float)
    value_change_finished = Signal(float)

    STEPS = 4000

    def __init__(self, tooltip: str, name: str, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setRange(0, self.STEPS)
        self.slider.setToolTip(tooltip)
        self.spin = NumberSpinBox(name, "the volume's values")
        self.spin.setToolTip(tooltip)
        self.spin.setMinimumWidth(96)
        self.spin.setAccelerated(True)
        self._lo, self._step = 0.0, 1.0
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.slider, 1)
        layout.addWidget(self.spin)
        self.slider.valueChanged.connect(self._on_slider_value_changed)
        self.slider.sliderReleased.connect(lambda: self.value_change_finished.emit(self.value()))
        self.spin.valueChanged.connect(self._on_spin_value_changed)

    def set_range(self, lo: float, hi: float, integer: bool, suffix: str = "") -> None:
        """Value range; integer data gets unit steps where the range allows."""
        span = max(hi - lo, 1e-9)
        steps = int(round(span)) if integer and span <= self.STEPS else self.STEPS
        self._lo, self._step = lo, span / max(steps, 1)
        decimals = 0 if integer or span >= 200 else max(1, min(6, int(2 - math.floor(math.log10(span / 100)))))
        with signals_blocked(self.slider, self.spin):
            self.slider.setRange(0, max(steps, 1))
            self.slider.setPageStep(max(1, steps // 20))
            self.spin.setDecimals(decimals)
            self.spin.setRange(lo, hi)
            self.spin.setSingleStep(max(self._step, 10**-decimals) if integer else span / 200)
            self.spin.setSuffix(f" {suffix}" if suffix else "")

    def value(self) -> float:
        return float(self.spin.value())

    def set_value(self, value: float) -> None:
        """Show a value (no signals)."""
        with signals_blocked(self.slider, self.spin):
            self.spin.setValue(value)
            self.slider.setValue(int(round((value - self._lo) / self._step)))

    def _on_slider_value_changed(self, position: int) -> None:
        value = self._lo + position * self._step  # the spin box rounds it to its decimals (0 on integer data)
        with signals_blocked(self.spin):
            self.spin.setValue(value)
        if self.slider.isSliderDown():
            self.value_changed.emit(self.value())
        else:
            self.value_change_finished.emit(self.value())

    def _on_spin_value_changed(self, value: float) -> None:
        with signals_blocked(self.slider):
            self.slider.setValue(int(round((value - self._lo) / self._step)))
        self.value_change_finished.emit(float(value))


class ControlsPanel(QWidget):
    """The side panel's controls, bound to a ViewModel (transfer function, display settings, the volume).

    Signals
    -------
    rebuild_requested(str, int)
        Basis name and number of complex spectra (terms + 1) to build (the 'Rebuild spectra' button).
    notice(str)
        A message for the status bar (a typed value was out of range and was clamped).
    """

    rebuild_requested = Signal(str, int)
    notice = Signal(str)

    def __init__(self, model: ViewModel, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._model = model
        self._info: VolumeInfo | None = None
        self._units = ""

        # ---- transfer function
        tf_box = QGroupBox("Transfer function")
        self.mode = QComboBox()
        for key, text in _MODES:
            self.mode.addItem(text, key)
        self.mode.setToolTip(
            "Which values are rendered: above the threshold τ (the paper's mode), below "
            "it, or inside a window [lo, hi]  (Ctrl+1/2/3)"
        )
        self.threshold = ValueSlider(
            "Threshold τ in data units: voxels at or above it are rendered (Up/Down, PgUp/PgDn on the slider)", "τ"
        )
        self.window_hi = ValueSlider("Upper edge of the value window in data units", "the window's upper edge")
        self.soft = NumberSpinBox("the soft edge", "the widths the volume's value range allows")
        self.soft.setToolTip(
            "Width of a soft (raised-cosine) edge in data units; 0 is a hard step. A soft "
            "edge needs fewer terms for the same accuracy."
        )
        self._hi_label = QLabel("hi")
        form = QFormLayout(tf_box)
        form.addRow("Mode", self.mode)
        self._lo_label = QLabel("τ")
        form.addRow(self._lo_label, self.threshold)
        form.addRow(self._hi_label, self.window_hi)
        form.addRow("Soft edge", self.soft)

        # ---- error estimate
        err_box = QGroupBox("Accuracy")
        self.error_dot = QLabel()
        self.error_dot.setFixedSize(14, 14)
        self.error_label = QLabel("image error: –")
        self.bound_label = QLabel("paper bound: –")
        for w in (self.error_dot, self.error_label):
            w.setToolTip(
                "Estimated relative difference between this image and the exact projection averaged over "
                "each pixel, from the transfer function's truncation, the slice interpolation and the "
                "pixels' ringing and resolution (green < 5 %, amber < 15 %, red above)."
            )
        self.bound_label.setToolTip(
            "The paper's worst-case relative residual for a hard threshold with this many Fourier terms"
        )
        grid = QGridLayout(err_box)
        grid.addWidget(self.error_dot, 0, 0)
        grid.addWidget(self.error_label, 0, 1)
        grid.addWidget(self.bound_label, 1, 1)
        grid.setColumnStretch(1, 1)
        self.set_error(None)

        # ---- spectra
        sp_box = QGroupBox("Spectra")
        self.terms = QSpinBox()
        self.terms.setRange(0, 31)
        self.terms.setValue(8)
        self.terms.setToolTip(
            "Terms t: the volume is expanded over t + 1 complex spectra (memory grows "
            "linearly with t + 1), as in `fvr render --terms`"
        )
        self.basis = QComboBox()
        for name in BASES:
            self.basis.addItem({"svd": "SVD (adaptive)", "fourier": "Fourier (paper)"}.get(name, name), name)
        self.basis.setToolTip(
            "Value basis: SVD adapts to the volume's histogram (most accurate on CT); Fourier is the paper's series"
        )
        self.rebuild = QPushButton("Rebuild spectra")
        self.rebuild.setToolTip(
            "Build new spectra with these settings in the background; the current view stays usable meanwhile"
        )
        self.memory_label = QLabel("")
        self.memory_label.setStyleSheet("color: gray")
        self.spectra_label = QLabel("")
        self.spectra_label.setWordWrap(True)
        self.spectra_label.setStyleSheet("color: gray")
        sp_form = QFormLayout(sp_box)
        sp_form.addRow("Terms t", self.terms)
        sp_form.addRow("Basis", self.basis)
        row = QHBoxLayout()
        row.addWidget(self.rebuild)
        row.addWidget(self.memory_label, 1)
        sp_form.addRow(row)
        sp_form.addRow(self.spectra_label)

        # ---- display (level/width in a readable unit; the auto-window button is the window's action)
        self.display_box = disp_box = DisplayBox(model)
        self.invert, self.level, self.width = disp_box.invert, disp_box.level, disp_box.width

        layout = QVBoxLayout(self)
        layout.setContentsMargins(4, 4, 4, 4)
        for box in (tf_box, err_box, sp_box, disp_box):
            layout.addWidget(box)
        layout.addStretch(1)

        # ---- wiring: widget edits -> signals
        self.mode.currentIndexChanged.connect(self._on_mode_changed)
        self.threshold.value_changed.connect(lambda _: self._emit_transfer(False))
        self.threshold.value_change_finished.connect(lambda _: self._emit_transfer(True))
        self.window_hi.value_changed.connect(lambda _: self._emit_transfer(False))
        self.window_hi.value_change_finished.connect(lambda _: self._emit_transfer(True))
        self.soft.valueChanged.connect(lambda _: self._emit_transfer(True))
        self.rebuild.clicked.connect(
            lambda: self.rebuild_requested.emit(str(self.basis.currentData()), int(self.terms.value()) + 1)
        )
        self.terms.valueChanged.connect(self._update_rebuild)
        self.basis.currentIndexChanged.connect(self._update_rebuild)
        for box in (self.threshold.spin, self.window_hi.spin, self.soft, self.level, self.width):
            box.clamped.connect(self.notice)
        self._update_mode_widgets("above")
        self.set_volume(None)
        # ---- model -> widgets (the display numbers follow lazily, with the frames: see PanelSync)
        model.volume_changed.connect(self.set_volume)
        model.transfer_changed.connect(self._on_model_transfer_changed)
        model.transfer_change_finished.connect(self._on_model_transfer_changed)
        self.set_transfer(model.transfer)
        self.set_display(model.display)

    # ------------------------------------------------------------------------------ widgets -> model
    def current_transfer(self) -> TransferFunction:
        """The transfer function the widgets show."""
        mode = str(self.mode.currentData())
        lo = self.threshold.value()
        hi = self.window_hi.value() if mode == "window" else None
        if hi is not None and hi < lo:
            lo, hi = hi, lo
        return TransferFunction(mode, lo, hi, float(self.soft.value()))  # type: ignore[arg-type]

    def _emit_transfer(self, finished: bool) -> None:
        self._model.set_transfer(self.current_transfer(), finished=finished)

    def _on_mode_changed(self, _index: int) -> None:
        mode = str(self.mode.currentData())
        self._update_mode_widgets(mode)
        self._model.set_mode(mode, hi=self.window_hi.value())

    def _on_model_transfer_changed(self, transfer: TransferFunction) -> None:
        mode = str(self.mode.currentData())
        shown = (
            mode,
            self.threshold.value(),
            self.window_hi.value() if mode == "window" else None,
            float(self.soft.value()),
        )
        if shown != (transfer.mode, transfer.lo, transfer.hi, transfer.soft):  # not just what the widgets sent
            self.set_transfer(transfer)

    def _update_mode_widgets(self, mode: str) -> None:
        window = mode == "window"
        self.window_hi.setVisible(window)
        self._hi_label.setVisible(window)
        self._lo_label.setText("lo" if window else "τ")

    def _update_rebuild(self, *_args) -> None:
        info = self._info
        if info is None:
            self.rebuild.setEnabled(False)
            self.memory_label.setText("")
            return
        m = int(self.terms.value()) + 1
        basis = str(self.basis.currentData())
        need = memory_estimate(info.shape, m, exact_edges=basis == "svd")
        self.memory_label.setText(f"needs {need / 2**30:.2f} GiB")
        self.rebuild.setEnabled(m != info.n_spectra or basis != info.basis)

    # ------------------------------------------------------------------------------- model -> widgets
    def set_volume(self, info: VolumeInfo | None) -> None:
        """Configure ranges for a new volume (None: nothing loaded)."""
        self._info = info
        enabled = info is not None
        for w in (self.mode, self.threshold, self.window_hi, self.soft):
            w.setEnabled(enabled)
        if info is None:
            self.spectra_label.setText("")
            self._update_rebuild()
            return
        lo, hi = info.value_range
        integer = info.integer_values
        self._units = info.units
        self.threshold.set_range(lo, hi, integer, info.units)
        self.window_hi.set_range(lo, hi, integer, info.units)
        with signals_blocked(self.soft, self.terms, self.basis):
            self.soft.setRange(0.0, hi - lo)
            self.soft.setDecimals(0 if integer or hi - lo >= 200 else 3)
            self.soft.setSingleStep(max((hi - lo) / 200.0, 1e-3))
            self.soft.setSuffix(f" {info.units}" if info.units else "")
            self.terms.setValue(info.n_spectra - 1)
            self.basis.setCurrentIndex(max(0, self.basis.findData(info.basis)))
        self.spectra_label.setText(
            f"{info.basis_description}, {info.nbytes / 2**30:.2f} GiB, built in {info.preprocess_seconds:.1f} s"
        )
        self._update_rebuild()
        self.set_transfer(self._model.transfer)  # the sliders' new ranges

    def set_transfer(self, transfer: TransferFunction) -> None:
        """Show a transfer function (no signals)."""
        with signals_blocked(self.mode, self.soft):
            self.mode.setCurrentIndex(max(0, self.mode.findData(transfer.mode)))
            self.soft.setValue(transfer.soft)
        self._update_mode_widgets(transfer.mode)
        self.threshold.set_value(transfer.lo)
        if transfer.hi is not None:
            self.window_hi.set_value(transfer.hi)

    def set_display(self, display: DisplaySettings) -> None:
        """Show the display settings (no signals)."""
        self.display_box.set_display(display)

    def set_error(self, estimate: dict | None) -> None:
        """Show an error estimate dict (image_relative_error, paper_bound) or clear it."""
        if not estimate or "image_relative_error" not in estimate:
            self.error_dot.setStyleSheet("background: #777; border-radius: 7px;")
            self.error_label.setText("image error: –")
            self.bound_label.setText("paper bound: –")
            return
        err = float(estimate["image_relative_error"])
        if estimate.get("kept_fraction") == 0.0 or math.isnan(err):  # the exact image is empty: no relative error
            self.error_dot.setStyleSheet("background: #777; border-radius: 7px;")
            self.error_label.setText("image error: – (nothing kept)")
        else:
            colour = error_colour(err)
            self.error_dot.setStyleSheet(f"background: {colour}; border-radius: 7px;")
            text = "∞" if not math.isfinite(err) else f"{100 * err:.2f} %"
            self.error_label.setText(f"image error ≈ <b style='color:{colour}'>{text}</b>")
        self.bound_label.setText(f"paper bound (hard step): {100 * float(estimate['paper_bound']):.1f} %")
