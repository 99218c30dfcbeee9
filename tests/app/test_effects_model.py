"""EffectsModel (Qt-free): presets, class edges from a dragged region, depth and shading, and its signal."""

from __future__ import annotations

import pytest

from app.effects_model import EffectsModel
from app.model import ViewModel
from fvr_core.classes import parse_class
from fvr_core.effects import Effects
from tests.app.test_model import info


@pytest.fixture()
def effects() -> EffectsModel:
    view = ViewModel()
    view.set_volume(info())
    return EffectsModel(view)


def test_presets_and_region_edges_follow_each_class_mode(effects) -> None:
    seen: list = []
    effects.changed.connect(lambda e, finished: seen.append(finished))
    effects.set_preset("ct-four")
    assert len(effects.effects.classes) == 4 and seen == [True]
    effects.set_effects(Effects(tuple(parse_class(s) for s in ("-500:100:red", "300::white", ":-200:blue"))))
    modes = [c.transfer.mode for c in effects.effects.classes]
    assert modes == ["window", "above", "below"]
    for i, mode in enumerate(modes):
        effects.set_class_edges(i, 120.4, -30.6, finished=False)  # edges snapped, sorted
        tf = effects.effects.classes[i].transfer
        expected = {"window": (-31.0, 120.0), "above": (-31.0, None), "below": (120.0, None)}[mode]
        assert (tf.lo, tf.hi) == expected
    assert seen[-1] is False
    effects.set_preset("")
    assert effects.effects.classes == () and not effects.effects.active
    with pytest.raises(ValueError, match="unknown colour-class preset 'nope'"):
        effects.set_preset("nope")
    with pytest.raises(IndexError, match="out of range"):
        effects.set_class_edges(0, 0.0, 1.0, True)


def test_depth_and_shading_emit_only_real_changes_while_dragging(effects) -> None:
    seen: list = []
    effects.changed.connect(lambda e, finished: seen.append((e.depth, e.relief_px, finished)))
    effects.set_depth(0.5, finished=False)
    effects.set_depth(0.5, finished=False)  # no change: nothing
    effects.set_shading(2.0, 90.0, finished=True)
    assert seen == [(0.5, 0.0, False), (0.5, 2.0, True)]
    assert effects.effects.active
