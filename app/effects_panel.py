"""EffectsPanel and EffectsController: colour classes, depth cueing and shading in the viewer, and colour export.

The panel (a dock of its own) holds the class preset choice, the depth-cue strength, the shading relief and light
angle, the accuracy of each class, and Save colour image. The controller binds it to an EffectsModel, the
histogram's class regions (app.class_regions) and the render scheduler; the frames come from
``fvr_core.effects`` in the render thread, previews while a control or region is dragged and exact once settled.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from html import escape
from pathlib import Path

from PySide6.QtCore import QObject, Qt
from PySide6.QtWidgets import (
    QComboBox,
    QDockWidget,
    QFileDialog,
    QFormLayout,
    QLabel,
    QMainWindow,
    QPushButton,
    QScrollArea,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from fvr_core import ImageGeometry
from fvr_core.display import publish_colour_image, publish_image
from fvr_core.effects import Effects, EffectsFrame

from .class_regions import ClassRegions
from .effects_model import EffectsModel
from .export import ExportRegion
from .exporting import ExportController
from .histogram import HistogramPanel
from .model import ViewModel
from .scheduler import RenderScheduler
from .service import RenderService

__all__ = ["EffectsController", "EffectsPanel", "colour_record"]

COLOUR_SUFFIXES = (".png", ".tif", ".tiff", ".npy")


def _slider(lo: int, hi: int, tip: str) -> QSlider:
    s = QSlider(Qt.Orientation.Horizontal)
    s.setRange(lo, hi)
    s.setToolTip(tip)
    return s


class EffectsPanel(QWidget):
    """The controls of an EffectsModel (bound to it: a control calls its setters, its changes are shown)."""

    def __init__(self, effects: EffectsModel, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._effects = effects
        form = QFormLayout()
        self.preset = QComboBox()
        self.preset.addItem("Off (grey X-ray)", "")
        for name in effects.presets:
            self.preset.addItem(name, name)
        self.preset.setToolTip(
            "Colour classes from resources/class_presets.json (CT in HU); drag each class's region in the histogram"
        )
        form.addRow("Colour classes", self.preset)
        self.classes_label = QLabel("")
        self.classes_label.setWordWrap(True)
        self.classes_label.setTextFormat(Qt.TextFormat.RichText)
        form.addRow(self.classes_label)
        self.depth = _slider(0, 100, "Depth cue: near parts bright, far parts dim (0: off, 100: the far side black)")
        self.depth_value = QLabel("off")
        form.addRow("Depth cue", self.depth)
        form.addRow("", self.depth_value)
        self.relief = _slider(0, 40, "Shading: relief in half pixel sizes (0: off)")
        self.light = _slider(0, 359, "Light direction in the image plane (degrees from the right towards the bottom)")
        self.light.setValue(round(effects.effects.light_deg))
        self.shade_value = QLabel("off")
        form.addRow("Shading", self.relief)
        form.addRow("Light angle", self.light)
        form.addRow("", self.shade_value)
        self.accuracy = QLabel("accuracy: –")
        self.accuracy.setWordWrap(True)
        self.accuracy.setTextFormat(Qt.TextFormat.RichText)
        self.save = QPushButton("Save image…")
        self.save.setToolTip(
            "The image shown with its effects (also File > Save image): PNG, 16-bit TIFF (per channel for colour) "
            "or NPY (one float plane per class) with a JSON sidecar"
        )
        layout = QVBoxLayout(self)
        layout.addLayout(form)
        layout.addWidget(self.accuracy)
        layout.addWidget(self.save)
        layout.addStretch(1)
        self.preset.currentIndexChanged.connect(lambda _i: effects.set_preset(self.preset.currentData() or ""))
        for s in (self.depth, self.relief, self.light):
            s.valueChanged.connect(lambda _v, sl=s: self._on_slider(not sl.isSliderDown()))
            s.sliderReleased.connect(lambda: self._on_slider(True))
        effects.changed.connect(lambda e, _finished: self.show_effects(e))
        self.show_effects(effects.effects)

    def _on_slider(self, finished: bool) -> None:
        e = replace(
            self._effects.effects,
            depth=self.depth.value() / 100.0,
            relief_px=self.relief.value() / 2.0,
            light_deg=float(self.light.value()),
        )
        self._effects.set_effects(e, finished)

    def show_effects(self, effects: Effects) -> None:
        """Show the effects (no signals back)."""
        for w, v in (
            (self.depth, round(100 * effects.depth)),
            (self.relief, round(2 * effects.relief_px)),
            (self.light, round(effects.light_deg) % 360),
        ):
            w.blockSignals(True)
            w.setValue(v)
            w.blockSignals(False)
        name = self._effects.preset if effects.classes else ""
        # classes from no preset (the command line's --class): no entry chosen, so any entry, Off too, can be
        i = self.preset.findData(name) if name or not effects.classes else -1
        if i != self.preset.currentIndex():
            self.preset.blockSignals(True)
            self.preset.setCurrentIndex(i)
            self.preset.blockSignals(False)
        rows = []
        for c in effects.classes:
            hexc = "#" + "".join(f"{round(255 * x):02x}" for x in c.colour)
            text = escape(f"{c.name or 'class'}: {c.transfer.describe()} ×{c.weight:g}")  # "<=" is no tag
            rows.append(f"<span style='color:{hexc}'>■</span> {text}")
        self.classes_label.setText("<br>".join(rows))
        self.depth_value.setText(f"strength {effects.depth:.2f}" if effects.depth > 0 else "off")
        self.shade_value.setText(
            f"relief {effects.relief_px:g} px, light {effects.light_deg:.0f}°" if effects.relief_px > 0 else "off"
        )

    def show_accuracy(self, diag: dict | None) -> None:
        """The accuracy readout of an effects frame (fvr_core.effects.EffectsView.estimate), or none."""
        if not diag or "per_transfer" not in diag:
            self.accuracy.setText("accuracy: – (grey X-ray: see the Controls panel)")
            return
        lines = []
        for p in diag["per_transfer"]:
            err = p.get("image_relative_error", math.nan)
            text = f"{100 * err:.2f} %" if math.isfinite(err) else "– (nothing kept)"
            lines.append(escape(f"{p['name']}: {text}{' (refined)' if p.get('refined') else ''}"))
        if diag.get("covers"):
            lines.append(f"<i>{escape(diag['covers'])}</i>")
        self.accuracy.setText("accuracy per class:<br>" + "<br>".join(lines))


def colour_record(frame: EffectsFrame, info, floor: float | None, estimate: dict | None) -> Callable[[dict], dict]:
    """The sidecar of a colour export (as ``fvr render --class`` writes one): volume, geometry, the classes with
    their exactness, depth cue and shading, the accuracy readout."""

    def record(enc: dict) -> dict:
        eff = frame.effects
        doc = {
            "volume": info.record() if info is not None and hasattr(info, "record") else None,
            "geometry": frame.geometry.to_dict(),
            "value_floor": floor,
            "classes": [dict(c.to_dict(), exact=bool(e)) for c, e in zip(eff.classes, frame.class_exact)],
            "quality": frame.quality,
            "exact": bool(frame.exact),
            "ringing_suppressed": bool(frame.antialiased),
            "image_values": (
                "RGB = sum over the classes of weight x colour x the line integrals of "
                "(value - floor) * w_class(value), value x mm; the .npy holds the class images, one plane each"
                if eff.classes
                else "line integrals of (value - floor) * w(value), value x mm, with the depth cue and shading"
            ),
            "transfer_function": None if eff.classes else frame.transfer.to_dict(),
            "file_encoding": enc,
            **{k: v for k, v in eff.to_dict(frame.geometry.pixel_size).items() if k != "classes"},
        }
        if estimate is not None:
            doc["accuracy"] = {
                "per_class": [
                    {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in p.items()}
                    for p in estimate.get("per_transfer", [])
                ],
                "covers": estimate.get("covers", ""),
            }
        return doc

    return record


class EffectsController(QObject):
    """Adds the Colour, depth and shading dock to ``window`` and binds it to the scheduler and the histogram.

    Attributes: ``model`` (EffectsModel), ``panel`` (EffectsPanel), ``regions`` (ClassRegions), ``dock``.
    """

    def __init__(
        self,
        window: QMainWindow,
        view: ViewModel,
        scheduler: RenderScheduler,
        service: RenderService,
        histogram: HistogramPanel,
        exporter: ExportController,
        show_error: Callable[..., None],
        status: Callable[[str, int], None],
    ) -> None:
        super().__init__(window)
        self._window, self._view, self._scheduler, self._service = window, view, scheduler, service
        self._show_error, self._status, self._exporter = show_error, status, exporter
        self.model = EffectsModel(view)
        self.panel = EffectsPanel(self.model)
        self.regions = ClassRegions(histogram, self.model, view)
        self.estimate: dict | None = None
        scheduler.effects = lambda: self.model.effects
        self.model.changed.connect(lambda _e, finished: scheduler.effects_changed(finished))
        service.diagnostics_ready.connect(self._on_diagnostics)
        view.volume_changed.connect(self._on_volume_changed)
        self.panel.save.clicked.connect(self.save_dialog)
        exporter.effects_save = self._save_if_shown  # Save image (Ctrl+S) writes what is shown
        self.dock = QDockWidget("Colour, depth and shading", window)
        self.dock.setObjectName("effects_dock")
        scroll = QScrollArea()
        scroll.setWidget(self.panel)
        scroll.setWidgetResizable(True)
        self.dock.setWidget(scroll)
        self.dock.setFeatures(
            QDockWidget.DockWidgetFeature.DockWidgetMovable | QDockWidget.DockWidgetFeature.DockWidgetFloatable
        )
        window.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, self.dock)

    def _on_volume_changed(self, info) -> None:
        """The presets are HU windows: on a volume in other units the classes go (with a message)."""
        if info is not None and self.model.effects.classes and info.units != "HU":
            self.model.set_preset("")
            self._status(f"Colour classes off: their presets are in HU, {info.name} is not", 6000)

    def _on_diagnostics(self, diag: dict) -> None:
        if "per_transfer" in diag:
            self.estimate = diag
            self.panel.show_accuracy(diag)
        elif "image_relative_error" in diag:
            self.estimate = None
            self.panel.show_accuracy(None)

    def effects_frame(self) -> EffectsFrame | None:
        """The frame with effects shown (colour classes, depth cue or shading), or None (plain grey, or nothing)."""
        frame = self._scheduler.frame
        return frame if isinstance(frame, EffectsFrame) and frame.effects.active else None

    def _save_if_shown(self) -> bool:
        if self.effects_frame() is None:
            return False
        self.save_dialog()
        return True

    def save_image(self, path: str | Path, overwrite: bool = False) -> bool:
        """Start writing the image with effects shown as the grey Save image does (ExportController.export_effects):
        the region visible on the canvas at the export resolution (File > Export resolution), rendered in the
        render thread with its transfer functions settled (exact) when refinement is on, with a progress dialog
        and Cancel, then written with its sidecar (region, pixel size, classes), all or nothing, with the writers
        of ``fvr render``: colour classes as ``.png`` 8-bit RGB, ``.tif`` 16-bit per channel or ``.npy`` one
        float32 plane per class (fvr_core.display.publish_colour_image); a grey depth-cued or shaded image as
        ``fvr render --depth-cue/--shade`` writes it (publish_image: ``.png`` in the shown window, ``.tif``
        16-bit, ``.npy`` float32). Asks before replacing files unless ``overwrite``. True: the export was
        started (the service's ``export_finished`` says when the files are there)."""
        frame = self.effects_frame()
        if frame is None:
            raise ValueError("no image with effects is shown: choose colour classes, depth cue or shading first")
        path = Path(path)
        if path.suffix.lower() not in COLOUR_SUFFIXES:
            raise ValueError(f"the image is saved as .png, .tif/.tiff or .npy, not {path.suffix or 'no suffix'!r}")
        info, display, estimate = self._view.info, self._view.display, self.estimate

        def write_for(region: ExportRegion, shown: ImageGeometry) -> Callable[[EffectsFrame, bool], list]:
            def write(out: EffectsFrame, exact: bool) -> list[Path]:  # in the render thread
                base = colour_record(out, info, getattr(info, "floor", None), None if exact else estimate)

                def record(enc: dict) -> dict:
                    return dict(base(enc), region=dict(region.to_dict(shown), exact=bool(exact)))

                pixel = out.geometry.pixel_size
                if out.rgb is None:
                    return publish_image(
                        path,
                        out.image,
                        record,
                        window=display.window,
                        invert=display.invert,
                        pixel_size_mm=pixel,
                        overwrite=True,
                    )
                assert out.planes is not None  # a colour frame holds its class images
                return publish_colour_image(path, out.rgb, out.planes, record, pixel_size_mm=pixel, overwrite=True)

            return write

        return self._exporter.export_effects(str(path), frame.effects, write_for, overwrite=overwrite)

    def save_dialog(self) -> None:
        if self.effects_frame() is None:
            self._show_error("Save image", "No image with effects is shown: choose colour classes, depth or shading.")
            return
        path, _ = QFileDialog.getSaveFileName(
            self._window,
            "Save colour image",
            self._exporter.export_folder(),
            "PNG (*.png);;16-bit TIFF (*.tif);;Class planes (*.npy)",
        )
        if not path:
            return
        chosen = path
        if not Path(path).suffix:
            path += ".png"
        # the dialog asked about replacing the very name it returned (and its sidecar goes with it), as the grey
        # Save image does; any other existing file (the name with .png added, a lone sidecar) is asked there
        try:
            self.save_image(path, overwrite=path == chosen and Path(path).exists())
        except ValueError as exc:
            self._show_error("Save colour image", f"could not write {path}: {exc}")
