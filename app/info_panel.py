"""SourcePanel: who and what the shown volume is (a DICOM source's patient, study date and series)."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFormLayout, QLabel, QWidget

from .jobs import VolumeInfo
from .model import ViewModel

__all__ = ["SourcePanel", "dicom_date"]

#: (label, keyword of the DICOM identity) in the order shown
_ROWS = (
    ("Patient", "PatientName"),
    ("Patient ID", "PatientID"),
    ("Birth date", "PatientBirthDate"),
    ("Study date", "StudyDate"),
    ("Study", "StudyDescription"),
    ("Series", "SeriesDescription"),
    ("Modality", "Modality"),
    ("Institution", "InstitutionName"),
)


def dicom_date(text: str) -> str:
    """A DICOM date (YYYYMMDD) as YYYY-MM-DD; anything else unchanged."""
    return f"{text[:4]}-{text[4:6]}-{text[6:8]}" if len(text) == 8 and text.isdigit() else text


def _person(text: str) -> str:
    """A DICOM person name (Family^Given^Middle^Prefix^Suffix) as 'Family, Given Middle'."""
    parts = [p.strip() for p in text.split("^")]
    family, given = parts[0], " ".join(p for p in parts[1:3] if p)
    return f"{family}, {given}" if family and given else family or given


class SourcePanel(QWidget):
    """The source's identity, following ``model.volume_changed``; ``labels`` maps each DICOM keyword to its
    value label; ``note`` says when the volume is not from DICOM."""

    def __init__(self, model: ViewModel, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        form = QFormLayout(self)
        self.note = QLabel("No volume")
        self.note.setWordWrap(True)
        form.addRow(self.note)
        self.labels: dict[str, QLabel] = {}
        for text, key in _ROWS:
            label = QLabel("–")
            label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
            label.setWordWrap(True)
            form.addRow(text, label)
            self.labels[key] = label
        model.volume_changed.connect(self.show_volume)

    def show_volume(self, info: VolumeInfo | None) -> None:
        ident = (info.dicom or {}) if info is not None else {}
        if info is None:
            self.note.setText("No volume")
        elif info.dicom is None:
            self.note.setText(
                f"{info.name}: not from DICOM (no patient or study); a DICOM export asks for a "
                "patient name or is anonymous"
            )
        else:
            self.note.setText("DICOM source: exports go into this study as a new series")
        for key, label in self.labels.items():
            value = ident.get(key, "")
            if key in ("PatientBirthDate", "StudyDate"):
                value = dicom_date(value)
            elif key == "PatientName":
                value = _person(value)
            label.setText(value or "–")
