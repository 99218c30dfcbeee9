"""Burned-in annotations for a PNG export: the canvas's orientation letters (or "orientation not known"), a
scale bar in mm and the transfer function's text, drawn with QPainter (app.annotations) on a transparent layer
of the export's size in the GUI thread; the render thread lays it over the grey image (app.export.burn_in)."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QRectF, Qt
from PySide6.QtGui import QColor, QImage, QPainter

from .annotations import Annotator, scale_bar

__all__ = ["annotation_overlay", "SCALE_BAR_X0", "SCALE_BAR_FROM_BOTTOM"]

#: where the scale bar starts (pixels from the left edge) and how far above the bottom edge it is drawn
SCALE_BAR_X0, SCALE_BAR_FROM_BOTTOM = 16, 18


def annotation_overlay(
    shape: tuple[int, int], rotation: np.ndarray, orientation_known: bool, pixel_size_mm: float, text: str
) -> tuple[np.ndarray, dict]:
    """``(rgba, record)``: an (rows, cols, 4) uint8 layer (straight alpha) holding the annotations of an image of
    ``shape`` pixels of ``pixel_size_mm`` for the view ``rotation``, and what it shows (for the sidecar)."""
    rows, cols = (int(v) for v in shape)
    image = QImage(cols, rows, QImage.Format.Format_ARGB32_Premultiplied)
    image.fill(QColor(0, 0, 0, 0))
    painter = QPainter(image)
    try:
        painter.setRenderHint(QPainter.RenderHint.TextAntialiasing)
        annotator = Annotator()
        annotator.draw(painter, cols, rows, QRectF(0, 0, cols, rows), rotation, orientation_known, pixel_size_mm, 22)
        if text:
            A = Qt.AlignmentFlag
            annotator.text(painter, 10, 8, text, A.AlignLeft | A.AlignTop, 10, colour=QColor(230, 230, 230))
    finally:
        painter.end()
    rgba = image.convertToFormat(QImage.Format.Format_RGBA8888)
    layer = np.frombuffer(rgba.constBits(), np.uint8).reshape(rows, rgba.bytesPerLine() // 4, 4)[:, :cols].copy()
    length_mm, bar = scale_bar(pixel_size_mm, cols)
    record = {
        "burned_in": ["orientation letters" if orientation_known else "orientation not known", "scale bar", "text"],
        "text": text,
        "scale_bar_mm": length_mm,
        "scale_bar_pixels": bar,
        "scale_bar_start_px": [SCALE_BAR_X0, rows - SCALE_BAR_FROM_BOTTOM],
    }
    return layer, record
