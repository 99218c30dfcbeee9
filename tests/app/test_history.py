"""History (app.history): undo and redo of the transfer function and the view, without Qt or a display."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from app.history import History
from app.model import ViewModel
from fvr_core import TransferFunction, named_view
from tests.app.test_model import info


def _model_and_history() -> tuple[ViewModel, History]:
    model = ViewModel()
    history = History(model)
    model.set_volume(info())
    model.set_rotation(named_view("anterior"), finished=True)  # what the installer does after a load
    return model, history


def test_a_drag_is_one_step_and_undo_redo_walk_the_steps() -> None:
    model, history = _model_and_history()
    assert not history.can_undo and history.undo_text() == "Undo"
    start = model.transfer
    for tau in (310.0, 400.0, 520.0, 640.0):  # a slider drag: intermediate values, then the release
        model.set_threshold(tau, finished=False)
    model.set_threshold(650.0, finished=True)
    assert history.can_undo and history.undo_text() == "Undo transfer function change"
    model.set_view("left")
    assert history.undo_text() == "Undo view change"
    assert history.undo()
    np.testing.assert_allclose(model.rotation, named_view("anterior"))
    assert model.transfer.lo == 650.0 and history.can_redo
    assert history.undo()
    assert model.transfer == start and not history.can_undo
    assert not history.undo()  # nothing more
    assert history.redo() and model.transfer.lo == 650.0
    assert history.redo_text() == "Redo view change"
    assert history.redo()
    np.testing.assert_allclose(model.rotation, named_view("left"))
    assert not history.redo()


def test_a_new_edit_drops_the_redo_steps_and_no_change_is_no_step() -> None:
    model, history = _model_and_history()
    model.set_threshold(500.0)
    model.set_threshold(500.0)  # the same value again: no second step
    model.set_view("anterior")  # no change
    assert history.undo() and not history.can_undo
    model.set_mode("below")
    assert not history.can_redo and history.can_undo
    changes = []
    history.changed.connect(lambda: changes.append(1))
    history.undo()
    assert model.transfer.mode == "above" and changes


def test_undo_does_not_record_and_a_new_volume_starts_a_new_history() -> None:
    model, history = _model_and_history()
    model.set_threshold(800.0)
    model.roll(90.0)
    history.undo()
    history.undo()
    assert not history.can_undo and history.can_redo  # the undos themselves were not recorded
    model.set_volume(info(-500.0, 1500.0))
    model.set_transfer(TransferFunction.threshold(200.0), finished=False)
    model.set_rotation(named_view("anterior"), finished=True)  # the opening state: not a step
    assert not history.can_undo and not history.can_redo


def test_the_history_is_bounded() -> None:
    model = ViewModel()
    history = History(model, limit=5)
    model.set_volume(info())
    model.set_rotation(named_view("anterior"))
    for tau in range(10):
        model.set_threshold(100.0 + tau)
    count = 0
    while history.undo():
        count += 1
    assert count == 5 and model.transfer.lo == 104.0


def test_zoom_pan_and_window_are_steps_made_of_finished_values_only() -> None:
    """Issue 17: the framing (a canvas's zoom and pan) and the grey window are undone too; a framing change
    that comes to rest during a slider drag records the threshold the drag started from, not its middle."""
    model, history = _model_and_history()
    canvas = {"framing": (1.5, 0.0, 0.0)}  # what a canvas's framing() / set_framing() read and write
    history.follow_framing(lambda: canvas["framing"], lambda f: canvas.update(framing=f))
    tau0 = model.transfer.lo
    model.set_threshold(tau0 + 50.0, finished=False)  # a slider drag in progress ...
    canvas["framing"] = (2.5, 0.1, -0.05)
    history.record()  # ... while a wheel zoom comes to rest
    assert history.undo_text() == "Undo zoom/pan change"
    model.set_threshold(tau0 + 80.0, finished=True)  # the release
    model.set_display(window=(10.0, 500.0), auto_window=False, finished=False)  # a window drag ...
    model.set_display(window=(20.0, 600.0), auto_window=False)  # ... and its release: one step
    assert history.undo_text() == "Undo grey window change"
    assert history.undo() and model.display.auto_window and model.transfer.lo == tau0 + 80.0
    assert history.undo() and model.transfer.lo == tau0 and canvas["framing"] == (2.5, 0.1, -0.05)
    assert history.undo() and canvas["framing"] == (1.5, 0.0, 0.0) and model.transfer.lo == tau0
    assert not history.can_undo
    assert history.redo() and history.redo() and history.redo()
    assert model.display.window == (20.0, 600.0) and not model.display.auto_window


def test_finished_effects_changes_are_steps_and_drag_values_are_not() -> None:
    """Issue 19: a preset, a class region's release and a depth or shading slider's release are steps; undo sets
    the effects (and the preset's name) back without recording."""
    from app.effects_model import EffectsModel
    from fvr_core.effects import Effects

    model, history = _model_and_history()
    effects = EffectsModel(model)
    history.follow_effects(lambda: effects.effects, effects.restore)
    effects.changed.connect(history.record_effects)
    effects.set_preset("bone-soft-vessels")
    assert history.undo_text() == "Undo colour classes change"
    preset = effects.effects
    for lo in (-90.0, -60.0, -30.0):  # a region drag: intermediate edges, then the release
        effects.set_class_edges(0, lo, lo + 250.0, finished=False)
    effects.set_class_edges(0, 0.0, 250.0, finished=True)
    dragged = effects.effects
    for d in (0.1, 0.3, 0.5):
        effects.set_depth(d, finished=False)
    effects.set_depth(0.6, finished=True)
    assert history.undo_text() == "Undo depth cue change"
    effects.set_shading(2.0, 90.0, finished=True)
    assert history.undo_text() == "Undo shading change"
    model.set_threshold(700.0, finished=True)  # the steps interleave with the other parts'
    assert history.undo() and model.transfer.lo != 700.0
    assert history.undo() and effects.effects == replace(dragged, depth=0.6)
    assert history.undo() and effects.effects == dragged  # the whole depth drag at once
    assert history.undo() and effects.effects == preset and effects.preset == "bone-soft-vessels"
    assert history.undo() and effects.effects == Effects() and effects.preset == ""
    assert not history.can_undo
    assert history.redo_text() == "Redo colour classes change"
    assert history.redo() and effects.effects == preset and effects.preset == "bone-soft-vessels"
    effects.set_effects(preset, finished=True)  # a release without a change: no step, and redo stays
    assert history.can_redo


def test_a_crop_of_the_volume_shown_is_a_step_and_a_new_file_starts_over() -> None:
    model, history = _model_and_history()
    same = [False]
    asked: list = []  # the crops an undo or redo asks for
    history.follow_crop(asked.append, lambda: same[0])
    model.set_threshold(500.0)
    box = ((-10.0, 10.0), (-20.0, 20.0), (0.0, 30.0))
    cropped = replace(info(), crop={"bounds_mm_lps": [list(b) for b in box]})
    same[0] = True  # the installer: the volume shown, cropped
    model.set_volume(cropped)  # the history goes on
    history.installed(cropped)
    assert history.undo_text() == "Undo crop change"
    assert history.undo() and asked == [None]  # back to the whole volume (built in the background)
    whole = replace(info(), crop=None)
    model.set_volume(whole)
    history.installed(whole)  # the undone crop's own install: no new step
    assert history.undo_text() == "Undo transfer function change" and history.redo_text() == "Redo crop change"
    assert history.redo() and asked == [None, box]
    same[0] = False  # a new file: a new history
    model.set_volume(info())
    history.installed(info())
    assert not history.can_undo and not history.can_redo
