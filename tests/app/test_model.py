"""ViewModel: the edit rules of the transfer function, the view and the display, without Qt or a display."""

from __future__ import annotations

import numpy as np
import pytest

from app.jobs import VolumeInfo
from app.model import DisplaySettings, ViewModel
from fvr_core import TransferFunction, named_view


def info(lo: float = -1000.0, hi: float = 2000.0, step: float = 1.0, units: str = "HU") -> VolumeInfo:
    values = np.arange(lo, hi + step / 2, step)
    hist = np.ones_like(values)
    hist[values < 0] = 0.0
    return VolumeInfo(
        name="v",
        path=None,
        kind="CT-HU",
        shape=(8, 8, 8),
        spacing=(1.0, 1.0, 1.0),
        units=units,
        modality="CT",
        value_range=(lo, hi),
        floor=lo,
        values=values,
        hist=hist,
        basis="svd",
        basis_description="",
        n_spectra=9,
        image_size=64,
        field_of_view=14.0,
        nbytes=0,
        load_seconds=0.0,
        preprocess_seconds=0.0,
    )


@pytest.fixture()
def model() -> ViewModel:
    m = ViewModel()
    m.set_volume(info())
    return m


def record(signal) -> list:
    seen: list = []
    signal.connect(seen.append)
    return seen


def test_setters_emit_drag_and_finished_signals_on_real_changes_only(model) -> None:
    drag, done = record(model.transfer_changed), record(model.transfer_change_finished)
    tf = TransferFunction.threshold(100.0)
    model.set_transfer(tf, finished=False)
    model.set_transfer(tf, finished=False)  # no change: no signal
    model.set_transfer(tf, finished=True)  # a release is always reported
    assert drag == [tf] and done == [tf]
    with pytest.raises(TypeError, match="TransferFunction"):
        model.set_transfer(100.0)  # type: ignore[arg-type]


def test_thresholds_from_the_mouse_snap_to_whole_values_on_integer_data(model) -> None:
    model.set_edges(132.798, None, True)
    assert model.transfer.lo == 133.0
    fine = ViewModel()
    fine.set_volume(info(0.0, 1.0, 0.01, units=""))
    fine.set_edges(0.1234, None, True)
    assert fine.transfer.lo == pytest.approx(0.1234)


def test_window_edges_never_cross(model) -> None:
    model.set_transfer(TransferFunction("window", 100.0, 500.0))
    model.set_edges(None, 50.0, True)  # the upper edge dragged below the lower one: they swap
    assert (model.transfer.lo, model.transfer.hi) == (50.0, 100.0)
    model.set_edges(700.0, None, True)  # the lower edge dragged above the upper one: they meet
    assert (model.transfer.lo, model.transfer.hi) == (700.0, 700.0)
    model.set_threshold(900.0)  # the threshold pushes the upper edge up
    assert (model.transfer.lo, model.transfer.hi) == (900.0, 900.0)


def test_mode_switch_to_window_gets_an_upper_edge_above_the_threshold(model) -> None:
    model.set_transfer(TransferFunction.threshold(300.0))
    model.set_mode("window")
    assert model.transfer.mode == "window" and model.transfer.hi == 2000.0
    model.set_mode("below")
    assert model.transfer.mode == "below" and model.transfer.hi is None and model.transfer.lo == 300.0


def test_nudge_steps_snap_and_stay_in_the_value_range(model) -> None:
    model.set_threshold(1990.0)
    model.nudge_threshold(+10)  # 10 steps of 7.5 HU, clamped to the top of the range
    assert model.transfer.lo == 2000.0
    model.nudge_threshold(-1)
    assert model.transfer.lo == 1992.0  # 2000 - 7.5, rounded to a whole HU


def test_keeps_nothing_follows_the_histogram(model) -> None:
    assert model.keeps_nothing(TransferFunction("below", -10.0))  # only air below 0, and it has no voxels
    assert not model.keeps_nothing(TransferFunction.threshold(100.0))


def test_rotation_is_orthonormalised_and_views_and_rolls_are_final(model) -> None:
    done = record(model.rotation_change_finished)
    model.set_rotation(1.001 * named_view("left"), finished=True)
    np.testing.assert_allclose(model.rotation, named_view("left"), atol=1e-12)
    model.roll(90.0)
    model.set_view("anterior")
    assert len(done) == 3
    np.testing.assert_allclose(model.rotation, named_view("anterior"), atol=1e-12)


def test_display_window_is_checked_and_never_empty(model) -> None:
    changes = record(model.display_changed)
    model.set_display(window=(5.0, 5.0))
    assert model.display.window[1] > model.display.window[0] and len(changes) == 1
    model.set_display(window=model.display.window)  # no change: no signal
    assert len(changes) == 1
    with pytest.raises(ValueError, match="finite"):
        model.set_display(window=(0.0, float("inf")))
    assert DisplaySettings((1.0, 3.0)).level == 2.0 and DisplaySettings((1.0, 3.0)).width == 2.0
