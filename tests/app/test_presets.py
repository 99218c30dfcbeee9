"""Transfer-function presets (app.presets): the built-in CT ones and the user's JSON file, without Qt."""

from __future__ import annotations

import json

import pytest

from app.presets import BUILTIN_PRESETS, Preset, PresetError, PresetStore, load_presets, save_presets, user_presets_path
from fvr_core import TransferFunction


def test_the_builtin_ct_presets() -> None:
    names = [p.name for p in BUILTIN_PRESETS]
    assert names == ["Bone", "Soft tissue + bone", "Lung", "Contrast vessels"]
    by = {p.name: p for p in BUILTIN_PRESETS}
    assert by["Bone"].transfer() == TransferFunction("above", 250.0, None, 100.0)
    assert by["Lung"].transfer().mode == "window" and by["Lung"].transfer().hi < 0  # between air and tissue
    vessels = by["Contrast vessels"].transfer()
    assert vessels.mode == "window" and 100 <= vessels.lo < 300 < vessels.hi <= 700
    assert all(p.units == "HU" and p.fits("HU") and not p.fits("") and p.description for p in BUILTIN_PRESETS)


def test_save_and_load_round_trip(tmp_path) -> None:
    mine = [Preset("Teeth", "above", 1200.0, None, 50.0, "HU", "enamel"), Preset("Any", "below", 0.5)]
    path = tmp_path / "p.json"
    save_presets(path, mine)
    doc = json.loads(path.read_text())
    assert doc["format"] == "fvr-presets" and doc["version"] == 1 and doc["presets"][0]["name"] == "Teeth"
    assert load_presets(path) == mine
    assert not list(tmp_path.glob(".*partial"))  # written whole, no temporary left


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("not json", "not JSON"),
        ('{"presets": []}', "not a presets file"),
        ('{"format": "fvr-presets", "version": 9, "presets": []}', "version 9"),
        (
            '{"format": "fvr-presets", "version": 1, "presets": [{"name": "x", "mode": "window", "lo": 5, "hi": 1}]}',
            "preset 1: window edges are reversed",
        ),
        ('{"format": "fvr-presets", "version": 1, "presets": [{"name": "x", "lo": "high"}]}', "'lo' must be a finite"),
        ('{"format": "fvr-presets", "version": 1, "presets": [{"name": "", "lo": 1}]}', "needs a name"),
        ('{"format": "fvr-presets", "version": 1, "presets": [{"name": "x", "lo": 1, "colour": 2}]}', "unknown keys"),
    ],
)
def test_bad_files_are_refused_with_the_reason(tmp_path, text, message) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(PresetError, match=message) as err:
        load_presets(path)
    assert "bad.json" in str(err.value)


def test_the_store_adds_replaces_merges_and_exports(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("FVR_CONFIG_DIR", str(tmp_path / "cfg"))
    assert user_presets_path() == tmp_path / "cfg" / "presets.json"
    store = PresetStore()
    assert store.user == [] and not store.problem
    store.add(Preset.from_transfer("Mine", TransferFunction.threshold(400.0, 20.0), "HU"))
    store.add(Preset.from_transfer("Mine", TransferFunction.threshold(450.0), "HU"))  # same name: replaced
    again = PresetStore()
    assert [(p.name, p.lo) for p in again.user] == [("Mine", 450.0)]
    builtin, user = again.for_units("HU")
    assert len(builtin) == 4 and len(user) == 1
    assert again.for_units("") == ([], [])
    out = tmp_path / "shared.json"
    assert again.export(out) == 1
    other = PresetStore(tmp_path / "other.json")
    assert other.merge(load_presets(out)) == 1 and other.user == again.user
    (tmp_path / "broken.json").write_text("{")
    assert "not JSON" in PresetStore(tmp_path / "broken.json").problem
