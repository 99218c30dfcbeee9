"""Dialogs: raw import (checked against the file size), turntable settings, help, and the crash dialog hook."""

from __future__ import annotations

import datetime
import os
import sys
import traceback
from pathlib import Path
from types import TracebackType

import numpy as np
from PySide6.QtCore import QRectF, QStandardPaths, Qt, QTimer
from PySide6.QtGui import QColor, QFont, QImage, QPainter, QPixmap
from PySide6.QtWidgets import (
    QApplication,
    QCheckBox,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QDoubleSpinBox,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QMessageBox,
    QSpinBox,
    QWidget,
)

from fvr_core.display import auto_window, to_uint8
from fvr_core.io import (
    RAW_DTYPES,
    RawParams,
    check_raw_params,
    guess_raw_params,
    guess_slice_params,
    raw_files,
    raw_preview,
)
from fvr_core.volume import ORIENTATION_UNKNOWN

__all__ = ["RawImportDialog", "TurntableDialog", "install_excepthook", "SHORTCUTS_HELP", "show_help", "show_about"]

SHORTCUTS_HELP = """<table cellspacing=4>
<tr><td><b>Left drag</b></td><td>rotate (arcball)</td></tr>
<tr><td><b>Right drag</b>, <b>Shift+left drag</b></td><td>roll about the viewing axis</td></tr>
<tr><td><b>Middle drag</b></td><td>pan</td></tr>
<tr><td><b>Ctrl+left drag</b></td><td>grey window: right / left widens / narrows, down / up raises / lowers
the level</td></tr>
<tr><td><b>Wheel</b>, <b>+</b> / <b>-</b></td><td>zoom; <b>F</b> zoom to fit</td></tr>
<tr><td><b>1</b>–<b>6</b></td><td>anterior, posterior, left, right, superior, inferior view</td></tr>
<tr><td><b>R</b></td><td>reset the view (anterior, fitted)</td></tr>
<tr><td><b>[</b> / <b>]</b></td><td>threshold down / up (Shift: 10x)</td></tr>
<tr><td><b>Ctrl+1/2/3</b></td><td>keep above / below / window</td></tr>
<tr><td><b>A</b>, <b>I</b></td><td>auto window on (fits every image) / off (the window stays), invert</td></tr>
<tr><td><b>Ctrl+Left</b> / <b>Ctrl+Right</b></td><td>roll 90° left / right</td></tr>
<tr><td><b>Ctrl+O</b>, <b>Ctrl+Shift+O</b></td><td>open a file, open a DICOM folder</td></tr>
<tr><td><b>Ctrl+S</b>, <b>Ctrl+C</b></td><td>save image, copy image</td></tr>
<tr><td><b>Ctrl+Z</b>, <b>Ctrl+Shift+Z</b></td><td>undo / redo a change of the transfer function, view, grey
window or zoom and pan (a drag, or wheel notches in a row, is one step)</td></tr>
<tr><td><b>Esc</b></td><td>cancel loading / building; in a box: revert what was typed and go back to the image</td></tr>
<tr><td><b>F4</b></td><td>show / hide the 3-D navigator (a drag in it turns the X-ray too)</td></tr>
<tr><td><b>F1</b>, <b>Ctrl+Q</b></td><td>this help, quit</td></tr>
<tr><td colspan=2>Typed values outside a box's range are set to the nearest end (the status bar says so).</td></tr>
</table>"""


#: side of the raw dialog's two preview pictures (logical pixels)
PREVIEW_SIDE = 220
#: how long the raw dialog's fields stay unchanged before the preview is read again (typing a size)
PREVIEW_DELAY_MS = 120


def preview_pixmap(image: np.ndarray, aspect: float, letters: tuple[str, str, str, str] | None) -> QPixmap:
    """A grey picture of ``image`` (auto window) in a PREVIEW_SIDE square, its height ``aspect`` times its width
    (the voxel spacing), with patient letters (top, bottom, left, right) or "orientation not known"."""
    grey = np.ascontiguousarray(to_uint8(image, auto_window(image)))
    rows, cols = grey.shape
    picture = QImage(grey.data, cols, rows, cols, QImage.Format.Format_Grayscale8).copy()
    pixmap = QPixmap(PREVIEW_SIDE, PREVIEW_SIDE)
    pixmap.fill(QColor(0, 0, 0))
    scale = 0.86 * PREVIEW_SIDE / max(1.0, aspect)
    w, h = scale, scale * aspect
    if h > 0.86 * PREVIEW_SIDE:
        w, h = w * 0.86 * PREVIEW_SIDE / h, 0.86 * PREVIEW_SIDE
    target = QRectF((PREVIEW_SIDE - w) / 2, (PREVIEW_SIDE - h) / 2, w, h)
    painter = QPainter(pixmap)
    try:
        painter.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform)
        painter.drawImage(target, picture)
        painter.setPen(QColor(255, 210, 80))
        font = QFont(painter.font())
        font.setBold(True)
        painter.setFont(font)
        A = Qt.AlignmentFlag
        box = QRectF(2, 0, PREVIEW_SIDE - 4, PREVIEW_SIDE)
        if letters is None:
            painter.drawText(box, int(A.AlignHCenter | A.AlignTop), ORIENTATION_UNKNOWN)
        else:
            top, bottom, left, right = letters
            painter.drawText(box, int(A.AlignHCenter | A.AlignTop), top)
            painter.drawText(box, int(A.AlignHCenter | A.AlignBottom), bottom)
            painter.drawText(box, int(A.AlignLeft | A.AlignVCenter), left)
            painter.drawText(box, int(A.AlignRight | A.AlignVCenter), right)
    finally:
        painter.end()
    return pixmap


class RawImportDialog(QDialog):
    """Shape, dtype, byte order, spacing and header offset of a headerless raw file, prefilled from its name.

    The OK button is enabled only while the parameters account for the file size exactly, or for the sizes of
    the numbered slice files that start with it (``CThead.1`` ... ``CThead.113``), which are then read together.
    Two previews show the data as read with the current fields (:func:`fvr_core.io.raw_preview`, from a memory
    map): the middle slice as seen from the feet and a maximum projection as seen from the front, oriented as
    the viewer will show them, so a wrong shape (stripes), byte order (noise) or orientation (head down) shows
    before the file is opened.
    """

    def __init__(self, path: str, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle(f"Import raw data – {os.path.basename(path)}")
        self._path = path
        try:
            self._size = os.path.getsize(path)
        except OSError:
            self._size = -1
        self.shape = [QSpinBox() for _ in range(3)]
        for s, tip in zip(self.shape, ("i (fastest in the file)", "j", "k (slowest)")):
            s.setRange(1, 65536)
            s.setValue(1)
            s.setToolTip(f"Voxels along {tip}")
        self.dtype = QComboBox()
        self.dtype.addItems(RAW_DTYPES)  # the loader's list
        self.dtype.setToolTip("Type of one voxel value")
        self.endian = QComboBox()
        self.endian.addItems(["little", "big"])
        self.endian.setToolTip("Byte order of multi-byte values (PCs: little; old workstations: big)")
        self.spacing = [QDoubleSpinBox() for _ in range(3)]
        for s in self.spacing:
            s.setRange(1e-4, 1e3)
            s.setDecimals(4)
            s.setValue(1.0)
            s.setSuffix(" mm")
        self.spacing_note = QLabel(
            "A raw file does not store its voxel size: with the 1 mm default a wrong slice distance squashes or "
            "stretches the shape. Take the spacing from the scanner's or the data set's description."
        )
        self.spacing_note.setWordWrap(True)
        self.orientation = QComboBox()
        for text, code in (
            ("Orientation not known (no patient letters)", None),
            ("Axial slices, first slice inferior (towards the feet)", "S"),
            ("Axial slices, first slice superior (towards the head)", "I"),
        ):
            self.orientation.addItem(text, code)
        self.orientation.setToolTip(
            "Where the patient's head is along the slices (k). A raw file does not say: unless you know, the "
            "image is shown without the patient letters A/P/L/R/S/I"
        )
        self.flip_lr = QCheckBox("Columns (i) run towards the patient's right")
        self.flip_ap = QCheckBox("Rows (j) run towards the patient's front")
        for box in (self.flip_lr, self.flip_ap):
            box.setToolTip("Off: i runs towards the patient's left and j towards the back, as in DICOM axial slices")
        self.offset = QSpinBox()
        self.offset.setRange(0, 2**31 - 1)
        self.offset.setToolTip("Bytes to skip at the start of the file (a header)")
        self.check_label = QLabel()
        self.check_label.setWordWrap(True)
        self.slice_preview, self.front_preview = QLabel(), QLabel()
        for label, tip in (
            (self.slice_preview, "The middle slice as read, seen from the feet (anterior at the top)"),
            (self.front_preview, "A maximum projection as read, seen from the front (superior at the top)"),
        ):
            label.setFixedSize(PREVIEW_SIDE, PREVIEW_SIDE)
            label.setAlignment(Qt.AlignmentFlag.AlignCenter)
            label.setStyleSheet("background: black; color: gray")
            label.setToolTip(tip)
        self.preview_images: tuple[np.ndarray, np.ndarray] | None = None  # the pictures shown (slice, front)
        self.preview_error = ""  # why there is no preview
        self.preview_timer = QTimer(self)
        self.preview_timer.setSingleShot(True)
        self.preview_timer.setInterval(PREVIEW_DELAY_MS)
        self.preview_timer.timeout.connect(self.update_preview)
        self.buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel)
        self.buttons.accepted.connect(self.accept)
        self.buttons.rejected.connect(self.reject)

        def row(widgets: list[QWidget]) -> QHBoxLayout:
            lay = QHBoxLayout()
            for w in widgets:
                lay.addWidget(w)
            return lay

        form = QFormLayout(self)
        form.addRow(QLabel(f"File size: {self._size:,} bytes" if self._size >= 0 else "File cannot be read"))
        form.addRow("Shape (i, j, k)", row(self.shape))
        form.addRow("Data type", self.dtype)
        form.addRow("Byte order", self.endian)
        form.addRow("Spacing (mm)", row(self.spacing))
        form.addRow(self.spacing_note)
        form.addRow("Orientation", self.orientation)
        form.addRow("", self.flip_lr)
        form.addRow("", self.flip_ap)
        form.addRow("Header offset (bytes)", self.offset)
        form.addRow(self.check_label)
        form.addRow("Preview", row([self.slice_preview, self.front_preview]))
        form.addRow(self.buttons)
        self._prefill()
        for w in (*self.shape, self.offset):
            w.valueChanged.connect(self._check)
        for w in self.spacing:
            w.valueChanged.connect(self._check)
        self.dtype.currentIndexChanged.connect(self._check)
        self.endian.currentIndexChanged.connect(self._check)
        self.orientation.currentIndexChanged.connect(self._on_orientation_changed)
        for box in (self.flip_lr, self.flip_ap):
            box.toggled.connect(self.preview_timer.start)
        self._on_orientation_changed()
        self._check()
        self.update_preview()  # at once: the dialog opens with it

    def orientation_code(self) -> str | None:
        """The orientation chosen (fvr_core.volume.orientation_direction's letters), or None: not known."""
        k = self.orientation.currentData()
        if k is None:
            return None
        return ("R" if self.flip_lr.isChecked() else "L") + ("A" if self.flip_ap.isChecked() else "P") + str(k)

    def set_orientation(self, code: str | None) -> None:
        """Show an orientation code (e.g. a remembered 'LPI'), or None: not known."""
        code = None if code is None else str(code).upper()
        self.orientation.setCurrentIndex(max(0, self.orientation.findData(None if code is None else code[2])))
        self.flip_lr.setChecked(code is not None and code[0] == "R")
        self.flip_ap.setChecked(code is not None and code[1] == "A")

    def _on_orientation_changed(self, *_args) -> None:
        known = self.orientation.currentData() is not None
        self.flip_lr.setEnabled(known)
        self.flip_ap.setEnabled(known)
        self.preview_timer.start()

    def update_preview(self) -> None:
        """Read the previews with the current fields (a memory map of a few million voxels at most), or say
        why there is none."""
        self.preview_timer.stop()
        try:
            params = self.params()
            slice_, front = raw_preview(self._path, params)
        except (ValueError, TypeError, OSError) as exc:  # the fields do not fit the file: _check says why
            for label in (self.slice_preview, self.front_preview):
                label.clear()
                label.setText("no preview:\nthe fields do not fit the file")
            self.preview_error, self.preview_images = str(exc), None
            return
        self.preview_error = ""
        si, sj, sk = params.spacing
        ni, nj, nk = params.shape
        code = params.orientation
        known = code is not None
        self.slice_preview.setPixmap(
            preview_pixmap(slice_, (nj * sj) / (ni * si), ("A", "P", "R", "L") if known else None)
        )
        self.front_preview.setPixmap(
            preview_pixmap(front, (nk * sk) / (ni * si), ("S", "I", "R", "L") if known else None)
        )
        self.preview_images = (slice_, front)

    def _prefill(self) -> None:
        try:  # from the name (tooth_103x94x161_uint8.raw), else numbered square slices (CThead.1 ...)
            guess = guess_raw_params(self._path) or guess_slice_params(self._path)
        except Exception:
            guess = None
        if guess is None:
            return
        for s, v in zip(self.shape, guess.shape):
            s.setValue(int(v))
        self.dtype.setCurrentText(guess.dtype)
        self.endian.setCurrentText(guess.endian)
        for s, v in zip(self.spacing, guess.spacing):
            s.setValue(float(v))
        self.offset.setValue(int(guess.offset))

    def set_spacing(self, spacing: tuple[float, float, float]) -> None:
        """Fill the voxel size (mm, i j k), e.g. from the command line's --spacing."""
        for box, v in zip(self.spacing, spacing):
            box.setValue(float(v))

    def params(self) -> RawParams:
        """The RawParams the dialog shows (fvr_core.io.RawParams)."""
        return RawParams(
            tuple(int(s.value()) for s in self.shape),
            self.dtype.currentText(),
            self.endian.currentText(),
            tuple(float(s.value()) for s in self.spacing),
            int(self.offset.value()),
            self.orientation_code(),
        )

    def _check(self) -> None:
        ok = False
        try:
            params = self.params()
            files = raw_files(self._path, params)
            check_raw_params(files, params)
            ok = True
            if len(files) == 1:
                text = f"✓ {params.describe()} matches the file size"
            else:
                text = f"✓ {params.describe()} matches {len(files)} slice files, {files[0].name} to {files[-1].name}"
        except (ValueError, TypeError, OSError) as exc:
            text = str(exc)
        self.check_label.setText(text)
        self.check_label.setStyleSheet("color: #2fb344" if ok else "color: #d63939")
        default = all(s.value() == 1.0 for s in self.spacing)  # the 1 mm guess: it matters for the shape
        self.spacing_note.setStyleSheet("color: #f0a020; font-weight: bold" if default else "color: gray")
        self.buttons.button(QDialogButtonBox.StandardButton.Ok).setEnabled(ok)
        self.preview_timer.start()


class TurntableDialog(QDialog):
    """Number of frames and speed of a turntable animation around the view's vertical axis."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Turntable animation")
        self.frames = QSpinBox()
        self.frames.setRange(4, 720)
        self.frames.setValue(36)
        self.frames.setToolTip("Frames in one full turn")
        self.fps = QDoubleSpinBox()
        self.fps.setRange(1.0, 50.0)
        self.fps.setValue(12.0)
        self.fps.setSuffix(" frames/s")
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        form = QFormLayout(self)
        form.addRow("Frames", self.frames)
        form.addRow("Speed", self.fps)
        form.addRow(
            QLabel("Rotates about the current vertical screen axis, at final quality,\nwith the current grey window.")
        )
        form.addRow(buttons)


def show_help(parent: QWidget) -> None:
    """The mouse-and-keys help, not blocking."""
    box = QMessageBox(
        QMessageBox.Icon.Information, "Mouse and keys", SHORTCUTS_HELP, QMessageBox.StandardButton.Ok, parent
    )
    box.setTextFormat(Qt.TextFormat.RichText)
    box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
    box.open()


def show_about(parent: QWidget) -> None:
    QMessageBox.about(
        parent,
        "About FVR viewer",
        "Fourier volume rendering: X-ray-like projections of CT and MR volumes with an "
        "interactive threshold transfer function.\n\nImage values are line integrals of the "
        "classified volume (value − floor)·w(value) in value·mm.",
    )


# ------------------------------------------------------------------------------------------ crash hook
def _log_path() -> Path:
    base = QStandardPaths.writableLocation(QStandardPaths.StandardLocation.AppDataLocation) or os.path.expanduser("~")
    path = Path(base)
    path.mkdir(parents=True, exist_ok=True)
    return path / "fvr-errors.log"


def install_excepthook() -> None:
    """Show unexpected exceptions in a dialog (details expandable) and log them; never crash the app."""

    def hook(etype: type[BaseException], value: BaseException, tb: TracebackType | None) -> None:
        if issubclass(etype, KeyboardInterrupt):
            QApplication.quit()
            return
        text = "".join(traceback.format_exception(etype, value, tb))
        log = ""
        try:
            path = _log_path()
            with open(path, "a", encoding="utf-8") as fh:
                fh.write(f"--- {datetime.datetime.now().isoformat()}\n{text}\n")
            log = f"\n\nDetails were written to {path}."
        except OSError:
            pass
        app = QApplication.instance()
        if app is None:
            sys.__excepthook__(etype, value, tb)
            return
        box = QMessageBox(
            QMessageBox.Icon.Critical,
            "Unexpected error",
            f"Something went wrong: {value or etype.__name__}{log}\n\nThe viewer keeps running; "
            "if something looks wrong, reopen the volume.",
        )
        box.setDetailedText(text)
        box.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose)
        box.setWindowModality(Qt.WindowModality.NonModal)
        box.show()
        hook.boxes = [b for b in getattr(hook, "boxes", []) if b.isVisible()] + [box]  # type: ignore[attr-defined]

    sys.excepthook = hook
