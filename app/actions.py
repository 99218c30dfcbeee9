"""The main window's actions, menus and toolbar (keyboard shortcuts included)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from PySide6.QtCore import Qt
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QMainWindow, QToolBar

from .dialogs import show_about, show_help

__all__ = ["build_actions", "VIEW_KEYS", "VIEW_LABELS"]

#: named views with their keyboard shortcuts
VIEW_KEYS = (("anterior", "1"), ("posterior", "2"), ("left", "3"), ("right", "4"), ("superior", "5"), ("inferior", "6"))

#: the toolbar's short labels of the named views (the menu and the tool tips say the whole word)
VIEW_LABELS = {
    "anterior": "Ant",
    "posterior": "Post",
    "left": "Left",
    "right": "Right",
    "superior": "Sup",
    "inferior": "Inf",
}


def _action(
    win: QMainWindow, text: str, slot: Callable[[], Any], shortcut: Any = None, tip: str = "", checkable: bool = False
) -> QAction:
    act = QAction(text, win)
    if shortcut is not None:
        act.setShortcut(QKeySequence(shortcut))
    if tip:
        act.setStatusTip(tip)
        act.setToolTip(f"{tip} ({act.shortcut().toString()})" if shortcut else tip)
    act.setCheckable(checkable)
    act.triggered.connect(lambda checked=False: slot())
    win.addAction(act)
    return act


def build_actions(win: Any) -> None:
    """The window's actions (``win.act_*``), menus and toolbar; the slots are the window's parts' methods."""
    K = QKeySequence.StandardKey
    win.act_open = _action(win, "&Open…", win.opener.open_dialog, K.Open, "Open a volume file")
    win.act_open_dir = _action(
        win,
        "Open DICOM &folder…",
        win.opener.open_folder_dialog,
        "Ctrl+Shift+O",
        "Open a folder holding a DICOM series",
    )
    win.act_raw = _action(
        win,
        "Import &raw…",
        win.opener.import_raw_dialog,
        None,
        "Open a headerless raw file with a given shape and type",
    )
    win.act_phantom = _action(
        win, "Open sample &phantom", win.opener.open_phantom, None, "The built-in CT head phantom"
    )
    win.act_save = _action(
        win,
        "&Save image…",
        win.exporter.save_dialog,
        K.Save,
        "Save the image as shown (PNG) or as data (16-bit TIFF, float32 .npy)",
    )
    win.act_copy = _action(win, "&Copy image", win.exporter.copy_image, K.Copy, "Copy the image as shown")
    win.act_turntable = _action(
        win,
        "Export &turntable (GIF, MP4)…",
        win.exporter.turntable_dialog,
        None,
        "An animated turn around the vertical screen axis",
    )
    win.act_burn_in = _action(
        win,
        "Burn in &annotations (PNG)",
        lambda: win.exporter.set_annotate(win.act_burn_in.isChecked()),
        None,
        "PNG exports show the orientation letters, a scale bar in mm and the transfer function in their pixels",
        checkable=True,
    )
    win.act_burn_in.setChecked(win.exporter.annotate)
    win.act_quit = _action(win, "&Quit", win.close, K.Quit, "Close the viewer")
    win.act_undo = _action(
        win, "&Undo", win.history.undo, K.Undo, "Undo the last transfer-function, view, window, zoom or effects change"
    )
    win.act_redo = _action(win, "&Redo", win.history.redo, K.Redo, "Redo the change undone last")
    # Ctrl+Shift+Z everywhere (the platform's Redo may be Ctrl+Y only), as the help says
    redo_keys = [*QKeySequence.keyBindings(K.Redo)]
    if QKeySequence("Ctrl+Shift+Z") not in redo_keys:
        redo_keys.append(QKeySequence("Ctrl+Shift+Z"))
    win.act_redo.setShortcuts(redo_keys)

    def follow_history() -> None:
        win.act_undo.setEnabled(win.history.can_undo)
        win.act_undo.setText(f"&{win.history.undo_text()}")
        win.act_redo.setEnabled(win.history.can_redo)
        win.act_redo.setText(f"&{win.history.redo_text()}")

    win.history.changed.connect(follow_history)
    follow_history()
    win.view_actions = {}
    for name, key in VIEW_KEYS:
        win.view_actions[name] = _action(
            win, name.capitalize(), lambda n=name: win.set_view(n), key, f"Look at the patient from {name}"
        )
    win.act_reset = _action(win, "&Reset view", win.reset_view, "R", "Anterior view, zoom to fit")
    win.act_fit = _action(win, "Zoom to &fit", win.scheduler.zoom_to_fit, "F", "Fit the object to the view")
    win.act_zoom_in = _action(win, "Zoom &in", lambda: win.canvas.zoom_by(1.25), K.ZoomIn, "Zoom in")
    win.act_zoom_out = _action(win, "Zoom &out", lambda: win.canvas.zoom_by(0.8), K.ZoomOut, "Zoom out")
    # plain + and - (the keypad's too: Qt retries a keypad key without KeypadModifier) and = (+ unshifted)
    # as the help says; a focused line edit or spin box takes printable keys first (ShortcutOverride)
    win.act_zoom_in.setShortcuts([*QKeySequence.keyBindings(K.ZoomIn), QKeySequence("+"), QKeySequence("=")])
    win.act_zoom_out.setShortcuts([*QKeySequence.keyBindings(K.ZoomOut), QKeySequence("-")])
    win.act_invert = _action(
        win,
        "&Invert",
        lambda: win.state.set_display(invert=not win.state.display.invert),
        "I",
        "Dense material dark, like film",
        checkable=True,
    )
    win.act_auto = _action(
        win,
        "&Auto window",
        lambda: win.scheduler.set_auto_window(win.act_auto.isChecked()),
        "A",
        "Fit the grey window to every image (on), or keep the window as it is (off)",
        checkable=True,
    )
    win.act_auto.setChecked(win.state.display.auto_window)
    win.state.display_changed.connect(lambda d: win.act_auto.setChecked(d.auto_window))
    win.act_roll_l = _action(
        win, "Roll 90° left", lambda: win.state.roll(-90.0), "Ctrl+Left", "Turn the image 90 degrees anticlockwise"
    )
    win.act_roll_r = _action(
        win, "Roll 90° right", lambda: win.state.roll(90.0), "Ctrl+Right", "Turn the image 90 degrees clockwise"
    )
    win.act_refine = _action(
        win,
        "Refine settled images (exact)",
        win._toggle_refine,
        None,
        "After the view settles, make the transfer function exact in the background",
        checkable=True,
    )
    win.act_refine.setChecked(win.scheduler.refine_enabled)
    win.act_antialias = _action(
        win,
        "Suppress &ringing",
        lambda: win.set_antialias(win.act_antialias.isChecked()),
        None,
        "Show each pixel as the exact projection averaged over its footprint would (within the image's "
        "band, and never below 0): no halos or negative values beside thin structures; a little softer",
        checkable=True,
    )
    win.act_antialias.setChecked(win.scheduler.antialias)
    win.act_mode = {}
    for i, (mode, text) in enumerate((("above", "Keep &above τ"), ("below", "Keep &below τ"), ("window", "&Window"))):
        win.act_mode[mode] = _action(
            win,
            text,
            lambda m=mode: win.state.set_mode(m),
            f"Ctrl+{i + 1}",
            f"Transfer function: {text.replace('&', '')}",
        )
    _action(win, "Threshold up", lambda: win.state.nudge_threshold(+1), "]", "Raise τ by one step")
    _action(win, "Threshold down", lambda: win.state.nudge_threshold(-1), "[", "Lower τ by one step")
    more_up = _action(
        win, "Threshold up more", lambda: win.state.nudge_threshold(+10), "Shift+]", "Raise τ by 10 steps"
    )
    more_down = _action(
        win, "Threshold down more", lambda: win.state.nudge_threshold(-10), "Shift+[", "Lower τ by 10 steps"
    )
    # a key press whose only reading is '{' / '}' (no Shift+[ candidate) reaches keyPressEvent: see there.
    # Not as extra shortcuts: where Qt offers both readings of one press, two matches would be ambiguous
    win._more_threshold_actions = (more_down, more_up)
    _action(win, "Cancel", win.progress.cancel, "Esc", "Cancel loading")
    win.act_help = _action(win, "&Mouse and keys", lambda: show_help(win), K.HelpContents, "Mouse and keyboard help")
    win.act_about = _action(win, "&About", lambda: show_about(win))

    menu = win.menuBar()
    m_file = menu.addMenu("&File")
    for a in (win.act_open, win.act_open_dir, win.act_raw, win.act_phantom):
        m_file.addAction(a)
    m_file.addMenu(win.recent_menu)
    m_file.addSeparator()
    for a in (win.act_save, win.act_copy, win.act_turntable):
        m_file.addAction(a)
    win.export_resolution_menu = win.exporter.resolution_menu(m_file)
    m_file.addMenu(win.export_resolution_menu)
    m_file.addAction(win.act_burn_in)
    m_file.addSeparator()
    m_file.addAction(win.act_quit)
    m_edit = menu.addMenu("&Edit")
    m_edit.addAction(win.act_undo)
    m_edit.addAction(win.act_redo)
    m_edit.addSeparator()
    m_edit.addAction(win.act_copy)
    m_view = menu.addMenu("&View")
    for a in win.view_actions.values():
        m_view.addAction(a)
    m_view.addSeparator()
    for a in (win.act_reset, win.act_roll_l, win.act_roll_r, win.act_fit, win.act_zoom_in, win.act_zoom_out):
        m_view.addAction(a)
    m_view.addSeparator()
    for a in (win.act_invert, win.act_auto):
        m_view.addAction(a)
    m_view.addSeparator()
    size_menu = m_view.addMenu("Image &resolution")
    for size in (0, 256, 384, 512, 768):
        label = "Auto: the data's resolution, up to the screen's" if size == 0 else f"{size} × {size}"
        act = QAction(label, win, checkable=True)
        act.setData(size)
        act.setChecked(size == win.scheduler.image_size)
        act.triggered.connect(lambda _=False, s=size: win.set_image_size(s))
        size_menu.addAction(act)
    win._size_actions = size_menu.actions()
    m_view.addAction(win.act_refine)
    m_view.addAction(win.act_antialias)
    m_view.addSeparator()
    for dock in win._docks:
        m_view.addAction(dock.toggleViewAction())
    m_tf = menu.addMenu("&Transfer")
    for a in win.act_mode.values():
        m_tf.addAction(a)
    menu.addMenu(win.presets.menu)
    m_help = menu.addMenu("&Help")
    m_help.addAction(win.act_help)
    m_help.addAction(win.act_about)

    tb = QToolBar("Main", win)
    tb.setObjectName("main_toolbar")
    tb.addAction(win.act_open)
    tb.addAction(win.act_save)
    tb.addSeparator()
    for name, _key in VIEW_KEYS:
        act = win.view_actions[name]
        act.setIconText(VIEW_LABELS[name])
        tb.addAction(act)
    tb.addAction(win.act_reset)
    tb.addSeparator()
    tb.addAction(win.act_fit)
    tb.addAction(win.act_auto)
    tb.addAction(win.act_invert)
    win.addToolBar(Qt.ToolBarArea.TopToolBarArea, tb)
