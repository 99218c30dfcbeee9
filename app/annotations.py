"""Annotations drawn with QPainter over an image: patient-orientation letters at its edges (or "orientation not
known"), a scale bar in mm, and shadowed text. The canvas draws them over the GL image; a PNG export burns the
same ones into its pixels (app/burn_in.py)."""

from __future__ import annotations

import math

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QColor, QFont, QGuiApplication, QPainter, QPen

from fvr_core.volume import ORIENTATION_UNKNOWN

__all__ = ["Annotator", "orientation_labels", "nice_scale_length", "scale_bar"]

_LETTERS = (("L", "R"), ("P", "A"), ("S", "I"))  # world +x, +y, +z (LPS) and their opposites


def orientation_labels(rotation: np.ndarray) -> dict[str, str]:
    """Patient-direction letters at the image's left, right, top and bottom edges for a view rotation.

    Each label lists the world axes a screen direction leans along (components above 0.3), largest first,
    e.g. ``'L'`` for the anterior view's right edge or ``'LA'`` for an oblique view.
    """
    r = np.asarray(rotation, dtype=float)

    def label(d: np.ndarray) -> str:
        order = np.argsort(-np.abs(d))
        return "".join(_LETTERS[a][0 if d[a] > 0 else 1] for a in order if abs(d[a]) > 0.3)

    return {"right": label(r[:, 0]), "left": label(-r[:, 0]), "bottom": label(r[:, 1]), "top": label(-r[:, 1])}


def nice_scale_length(mm_per_pixel: float, target_pixels: float) -> float:
    """A 1-2-5 x 10^n length in mm whose bar is close to ``target_pixels`` long."""
    if not (mm_per_pixel > 0 and target_pixels > 0):
        return 0.0
    raw = mm_per_pixel * target_pixels
    base = 10.0 ** math.floor(math.log10(raw))
    for step in (5.0, 2.0, 1.0):
        if step * base <= raw:
            return step * base
    return base


def scale_bar(mm_per_pixel: float, width: float) -> tuple[float, float]:
    """``(length_mm, pixels)`` of the scale bar of an image ``width`` pixels wide: a 1-2-5 length near a fifth
    of the width, and its length in whole pixels (0, 0 without a pixel size)."""
    length_mm = nice_scale_length(mm_per_pixel, 0.2 * width)
    return length_mm, (float(round(length_mm / mm_per_pixel)) if length_mm > 0 else 0.0)


class Annotator:
    """Draws the annotations; keeps the fonts it made (one per size and weight)."""

    def __init__(self) -> None:
        self.fonts: dict[tuple[int, bool], QFont] = {}
        self.warm = False

    def text(
        self,
        painter: QPainter,
        x: float,
        y: float,
        text: str,
        align: Qt.AlignmentFlag,
        size: int = 11,
        bold: bool = False,
        colour: QColor | None = None,
        shadow: QColor | None = None,
    ) -> None:
        """Shadowed text anchored at (x, y) with the given alignment, readable on any grey level."""
        key = (size, bold)
        font = self.fonts.get(key)
        if font is None:
            font = QFont(QGuiApplication.font())
            font.setPointSize(size)
            font.setBold(bold)
            self.fonts[key] = font
        painter.setFont(font)
        fm = painter.fontMetrics()
        tw, th = fm.horizontalAdvance(text), fm.height()
        if align & Qt.AlignmentFlag.AlignHCenter:
            x -= tw / 2
        elif align & Qt.AlignmentFlag.AlignRight:
            x -= tw
        if align & Qt.AlignmentFlag.AlignVCenter:
            y += fm.ascent() - th / 2
        elif align & Qt.AlignmentFlag.AlignTop:
            y += fm.ascent()
        # two plain drawText calls: a path outline costs ~10x more on a software GL stack
        painter.setPen(shadow or QColor(0, 0, 0, 220))
        painter.drawText(QPointF(x + 1.2, y + 1.2), text)
        painter.setPen(colour or QColor(255, 214, 90))
        painter.drawText(QPointF(x, y), text)

    #: every character the overlay draws, per font it uses (letters, digits, the info line's text)
    _GLYPHS = "0123456789 .,-+=<>≥≤·%[]()/:_ abcdefghijklmnopqrstuvwxyz ABCDEFGHIJKLMNOPQRSTUVWXYZ"

    def warm_glyphs(self, painter: QPainter, bg: float) -> None:
        """Rasterise every glyph of every overlay font once, invisibly (in the clear colour), before the first
        frame: a glyph first drawn in the middle of a drag (a new orientation letter, '[preview]') grows the
        GL paint engine's glyph cache on the GUI thread, tens of milliseconds with software OpenGL."""
        colour = QColor.fromRgbF(bg, bg, bg)
        for size, bold in ((16, True), (10, False), (11, False), (13, False)):
            self.text(
                painter,
                4,
                4,
                self._GLYPHS,
                Qt.AlignmentFlag.AlignLeft | Qt.AlignmentFlag.AlignTop,
                size,
                bold,
                colour=colour,
                shadow=colour,
            )
        self.warm = True

    def draw(
        self,
        painter: QPainter,
        w: float,
        h: float,
        rect: QRectF,
        rotation: np.ndarray,
        orientation_known: bool,
        mm_px: float | None,
        top_offset: float = 0.0,
    ) -> None:
        """Letters at the edges of ``rect`` (the image in a ``w`` x ``h`` area) for the view ``rotation``, or
        "orientation not known" at its top; a scale bar at the bottom left when ``mm_px`` (mm per pixel) is known;
        ``top_offset``: room kept at the top for an info line."""
        margin = 8.0
        A = Qt.AlignmentFlag
        cx = float(np.clip(rect.center().x(), 30, w - 30))
        cy = float(np.clip(rect.center().y(), 30, h - 30))
        top = max(margin + top_offset, rect.top() + margin)  # below the info line
        if not orientation_known:
            self.text(
                painter, cx, top, ORIENTATION_UNKNOWN, A.AlignHCenter | A.AlignTop, 11, colour=QColor(230, 230, 230)
            )
        else:
            labels = orientation_labels(rotation)
            self.text(
                painter, max(margin, rect.left() + margin), cy, labels["left"], A.AlignLeft | A.AlignVCenter, 16, True
            )
            right = min(w - margin, rect.right() - margin)
            self.text(painter, right, cy, labels["right"], A.AlignRight | A.AlignVCenter, 16, True)
            self.text(painter, cx, top, labels["top"], A.AlignHCenter | A.AlignTop, 16, True)
            bottom = min(h - margin, rect.bottom() - margin)
            self.text(painter, cx, bottom, labels["bottom"], A.AlignHCenter | A.AlignBottom, 16, True)
        if mm_px:
            length_mm, bar = scale_bar(mm_px, w)
            x0, y0 = 16.0, float(round(h - 18.0))  # app.burn_in.SCALE_BAR_X0, SCALE_BAR_FROM_BOTTOM
            painter.setPen(QPen(QColor(0, 0, 0, 200), 5.0))
            painter.drawLine(QPointF(x0, y0), QPointF(x0 + bar, y0))
            painter.setPen(QPen(QColor(255, 214, 90), 2.0))
            painter.drawLine(QPointF(x0, y0), QPointF(x0 + bar, y0))
            painter.drawLine(QPointF(x0, y0 - 5), QPointF(x0, y0 + 5))
            painter.drawLine(QPointF(x0 + bar, y0 - 5), QPointF(x0 + bar, y0 + 5))
            self.text(painter, x0 + bar / 2, y0 - 8, f"{length_mm:g} mm", A.AlignHCenter | A.AlignBottom, 10)
