"""app: the Qt desktop front end (PySide6, pyqtgraph, OpenGL) of the Fourier volume-rendering viewer.

Names are re-exported lazily so that ``fvr render`` (``app.launcher``) never imports Qt.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "MainWindow",
    "ImageCanvas",
    "HistogramPanel",
    "ControlsPanel",
    "Trackball",
    "RenderWorker",
    "RenderService",
    "RenderScheduler",
    "ViewModel",
    "main",
]

_WHERE = {
    "MainWindow": "main_window",
    "ImageCanvas": "canvas",
    "HistogramPanel": "histogram",
    "ControlsPanel": "controls",
    "Trackball": "trackball",
    "RenderWorker": "render_worker",
    "RenderService": "service",
    "RenderScheduler": "scheduler",
    "ViewModel": "model",
    "main": "launcher",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module 'app' has no attribute {name!r}")
