"""Burned-in annotations for PNG exports (issue 17): the annotated PNG differs from the plain one only where the
letters, the scale bar and the text are, and the scale bar is as long in pixels as its label says."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from tests.app.test_main_window import export_and_wait, settle

pytestmark = pytest.mark.gui


def test_annotated_png_differs_only_in_the_annotations_and_its_scale_bar_is_true(loaded, qtbot, tmp_path) -> None:
    win = loaded
    settle(qtbot, win)
    assert not win.act_burn_in.isChecked()  # off by default
    plain_path, marked_path = tmp_path / "plain.png", tmp_path / "marked.png"
    export_and_wait(qtbot, win, plain_path, pixel_size=1.0)
    settle(qtbot, win)
    win.act_burn_in.trigger()  # File > Burn in annotations (PNG); remembered
    assert win.exporter.annotate
    export_and_wait(qtbot, win, marked_path, pixel_size=1.0)
    plain = np.asarray(Image.open(plain_path))
    marked = np.asarray(Image.open(marked_path))
    assert plain.ndim == 2 and marked.shape == (*plain.shape, 3)
    rows, cols = plain.shape
    assert rows > 200 and cols > 200
    changed = np.any(marked != plain[..., None], axis=2)
    assert changed.any()
    # only the annotation areas: the edges (letters), the top band (text) and the bottom band (scale bar, letter)
    assert not changed[70 : rows - 50, 60 : cols - 60].any()
    record = json.loads((tmp_path / "marked.png.json").read_text())
    ann = record["annotations"]
    assert ann["burned_in"][0] == "orientation letters" and "value >=" in ann["text"] and "mm water" in ann["text"]
    p = record["geometry"]["pixel_size_mm"]
    x0, y0 = ann["scale_bar_start_px"]
    # the ticks at both ends of the bar, in a row below the bar (only the ticks are yellow there)
    row = marked[y0 + 4]
    yellow = np.flatnonzero((row[:, 0] > 180) & (row[:, 1] > 140) & (row[:, 2] < 120) & changed[y0 + 4])
    assert yellow.size >= 2
    runs = np.split(yellow, np.flatnonzero(np.diff(yellow) > 1) + 1)  # the ticks, then the bottom letter
    left, right = runs[0], runs[1]
    assert abs(left.mean() - x0) <= 1.0
    measured = right.mean() - left.mean()
    print(f"scale bar {ann['scale_bar_mm']:g} mm = {ann['scale_bar_mm'] / p:.2f} px; measured {measured:.2f} px")
    assert measured == pytest.approx(ann["scale_bar_mm"] / p, abs=1.0)  # the label's mm in pixels, within one
    assert ann["scale_bar_pixels"] == pytest.approx(ann["scale_bar_mm"] / p, abs=0.5)
    # the plain PNG's sidecar says nothing is burned in
    assert "annotations" not in json.loads((tmp_path / "plain.png.json").read_text())
