"""Fixtures for the GUI tests: a display check, isolated QSettings, small phantoms and a ready window.

Every test here is marked ``gui`` (by the hook below) except those of the Qt-free modules (QT_FREE), which are
the fast tier's; without a display that can create OpenGL contexts the GUI tests are skipped with the reason.
Run them under Xvfb:  xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python -m pytest tests/app
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

XVFB_HINT = 'run them under Xvfb: xvfb-run -a -s "-screen 0 1600x1000x24" python -m pytest tests/app'


def display_problem() -> str | None:
    """Why GUI tests cannot run here, or None if they can."""
    platform = os.environ.get("QT_QPA_PLATFORM", "")
    if platform in ("offscreen", "minimal", "vnc"):
        return f"QT_QPA_PLATFORM={platform} cannot create OpenGL contexts; {XVFB_HINT}"
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        return f"no display (DISPLAY is not set); {XVFB_HINT}"
    return None


if os.environ.get("DISPLAY") and not os.environ.get("QT_QPA_PLATFORM"):
    os.environ["QT_QPA_PLATFORM"] = "xcb"


HERE = Path(__file__).resolve().parent
#: test modules of the Qt-free view model: no display, no Qt, not marked gui
QT_FREE = frozenset({"test_model.py", "test_history.py", "test_presets.py", "test_effects_model.py"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = Path(str(item.path)).resolve()
        if path.parent == HERE and path.name not in QT_FREE:
            item.add_marker(pytest.mark.gui)
    reason = display_problem()
    if reason is None:
        return
    skip = pytest.mark.skip(reason=reason)
    for item in items:
        if "gui" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def isolated_settings(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """QSettings in a temporary folder, so tests never read or write the user's settings."""
    from PySide6.QtCore import QSettings

    folder = tmp_path_factory.mktemp("settings")
    QSettings.setDefaultFormat(QSettings.Format.IniFormat)
    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope, str(folder))
    return folder


@pytest.fixture(scope="session")
def small_phantom():
    """The head phantom at 48 x 48 x 42 voxels (same anatomy, 4 mm voxels): spectra in well under a second."""
    from fvr_core.phantom import head_phantom

    return head_phantom((48, 48, 42), (4.0, 4.0, 5.0))


def _write_nrrd(path: Path, volume) -> Path:
    """``volume`` written as an NRRD file (LPS, its spacing, direction and origin), as a user's file would be."""
    import nrrd

    nrrd.write(
        str(path),
        np.asarray(volume.data),
        {
            "space": "left-posterior-superior",
            "space directions": (volume.direction * np.asarray(volume.spacing)[None, :]).T,
            "space origin": np.asarray(volume.origin),
            "kinds": ["domain"] * 3,
        },
    )
    return path


@pytest.fixture(scope="session")
def write_nrrd():
    """The function that writes a volume as an NRRD file: ``write_nrrd(path, volume) -> path``."""
    return _write_nrrd


@pytest.fixture(scope="session")
def phantom_nrrd(tmp_path_factory: pytest.TempPathFactory, small_phantom) -> Path:
    """The small phantom written as an NRRD file (LPS), to open like a user's file."""
    return _write_nrrd(tmp_path_factory.mktemp("data") / "phantom_small.nrrd", small_phantom)


@pytest.fixture()
def window(qtbot, qapp, isolated_settings):
    """A shown MainWindow (small images, no refinement unless a test turns it on); closed afterwards."""
    qapp.setOrganizationName("fvr-tests")
    qapp.setApplicationName("fvr-viewer-tests")
    from PySide6.QtCore import QSettings

    from app.main_window import MainWindow

    QSettings().clear()  # every test starts from the defaults (no remembered transfer function)
    win = MainWindow()
    win.scheduler.image_size = 128
    win.scheduler.refine_enabled = False
    win.resize(1200, 800)
    qtbot.addWidget(win)
    win.show()
    qtbot.waitExposed(win)
    yield win
    win.close()


@pytest.fixture()
def open_and_wait(qtbot):
    """open_and_wait(win, volume=None, path=None): open and wait until the final frame is on screen."""

    def run(win, volume=None, path=None, timeout: int = 60_000):
        with qtbot.waitSignal(win.view_settled, timeout=timeout):
            if path is not None:
                win.opener.open_path(str(path))
            else:
                win.opener.open_volume(volume)
        return win.scheduler.frame

    return run


@pytest.fixture()
def loaded(window, small_phantom, open_and_wait):
    """The window showing the small phantom."""
    open_and_wait(window, small_phantom)
    return window


def energy(frame) -> float:
    """Sum of a frame's line integrals times the pixel area (value x mm^3; independent of the image size)."""
    return float(np.sum(frame.image, dtype=np.float64) * frame.geometry.pixel_size**2)


@pytest.fixture()
def frame_energy():
    return energy


@pytest.fixture()
def slow_refinement(monkeypatch):
    """``patch(renderer, message=None)``: the renderer's refinement becomes a long one that polls its cancel
    flag (saying ``message`` first, when given) and raises PreprocessCancelled once cancelled; returns the list
    of transfer functions it was started with."""
    from fvr_core import PreprocessCancelled

    def patch(renderer, message: str | None = None) -> list:
        started: list = []

        def slow_refine(transfer, progress=None, cancel=None):
            started.append(transfer)
            if message is not None:
                progress(0.1, message)
            while not cancel():
                time.sleep(0.01)
            raise PreprocessCancelled("refinement was cancelled")

        monkeypatch.setattr(renderer, "refine", slow_refine)
        monkeypatch.setattr(type(renderer), "refined_transfer", property(lambda self: None))
        return started

    return patch
