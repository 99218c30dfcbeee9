"""Colour classes (fvr_core.classes): each class image against the band-limited oracle of its classified volume
(fvr_core.reference), the RGB composition, the class specs, the presets and ``fvr render --class``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume
from fvr_core.classes import (
    MAX_CLASSES,
    ClassView,
    ColourClass,
    compose,
    load_presets,
    parse_class,
    parse_colour,
)
from fvr_core.reference import bandlimited_projection, classified, relative_error


def _ct_like() -> Volume:
    """A small CT-like volume in HU with air, lung-like, soft-tissue, vessel-like and bone-like values."""
    rng = np.random.default_rng(19)
    shape = (22, 20, 18)
    i, j, k = np.indices(shape)
    data = -1000.0 + 30.0 * rng.random(shape)
    body = (i - 11) ** 2 / 81 + (j - 10) ** 2 / 64 + (k - 9) ** 2 / 49 < 1
    data[body] = 40.0 + 40.0 * rng.random(int(body.sum()))
    data[body & (i < 8)] = -800.0 + 100 * rng.random(int((body & (i < 8)).sum()))  # lung
    data[body & (abs(j - 10) < 2) & (i > 10)] = 300.0  # a vessel
    data[body & (k > 12)] = 900.0 + 200 * rng.random(int((body & (k > 12)).sum()))  # bone
    return Volume(np.round(data).astype(np.int16), units="HU")


CLASSES = [
    ColourClass(TransferFunction.window(-950.0, -500.0, 50.0), (0.2, 0.9, 1.0), 1.0, "lung"),
    ColourClass(TransferFunction.window(-100.0, 150.0, 40.0), (0.95, 0.7, 0.55), 1.0, "soft"),
    ColourClass(TransferFunction.window(150.0, 450.0), (1.0, 0.15, 0.1), 1.5, "vessels"),
    ColourClass(TransferFunction.threshold(450.0), (1.0, 0.95, 0.8), 0.6, "bone"),
]


def _rotation(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.fixture(scope="module")
def ct() -> tuple[Volume, FourierRenderer]:
    vol = _ct_like()
    return vol, FourierRenderer(vol, image_size=18, cache=None)


def _oracle(vol: Volume, r: FourierRenderer, cv: ClassView, tf: TransferFunction) -> np.ndarray:
    geo = cv.geometry
    return bandlimited_projection(vol, geo, classified(vol, tf, r.floor), period=r.working_geometry(geo).shape)


@pytest.mark.parametrize("seed", [1, 2])
def test_settled_class_images_are_the_exact_projections_of_their_classified_volumes(ct, seed) -> None:
    vol, r = ct
    cv = ClassView(r, _rotation(seed), CLASSES, image_size=20, pixel_size=1.5)
    cv.settle()
    assert all(cv.exact)
    for c, img in zip(cv.classes, cv.images):
        ref = _oracle(vol, r, cv, c.transfer)
        assert np.linalg.norm(ref) > 0  # every class keeps voxels: the test means something
        assert relative_error(img, ref) < 1e-3
    np.testing.assert_allclose(cv.rgb, compose(cv.images, cv.classes), rtol=0, atol=1e-5 * float(cv.rgb.max()))


def test_dragging_one_class_is_its_weighted_sum_and_leaves_the_others_exact(ct) -> None:
    vol, r = ct
    rot = _rotation(3)
    cv = ClassView(r, rot, CLASSES, image_size=20, pixel_size=1.5)
    cv.settle()
    settled = [im.copy() for im in cv.images]
    moved = ColourClass(TransferFunction.window(200.0, 500.0, 20.0), (1.0, 0.0, 0.0), 1.0, "vessels")
    cv.set_class(2, moved)
    assert cv.exact == [True, True, False, True]
    assert cv.view.prepared  # the view's M images are kept: the change was a weighted sum
    # the dragged class is what the renderer draws for that transfer function on that view (exact edges on) ...
    np.testing.assert_array_equal(cv.images[2], r.render(rot, moved.transfer, image_size=20, pixel_size=1.5).image)
    # ... within the transfer function's truncation error of its exact projection (3.5 % measured)
    assert relative_error(cv.images[2], _oracle(vol, r, cv, moved.transfer)) < 5e-2
    # without exact edges: the view's weighted sum alone
    fast = ClassView(r, rot, CLASSES, image_size=20, pixel_size=1.5, exact_edges=False)
    fast.set_class(2, moved)
    np.testing.assert_array_equal(fast.images[2], fast.view.render(moved.transfer, exact_edges=False).image)
    assert fast.view.render(moved.transfer).timings["band_voxels"] > 0  # the two differ: there are band voxels
    for i in (0, 1, 3):
        np.testing.assert_array_equal(cv.images[i], settled[i])
    # the RGB image followed the change incrementally
    np.testing.assert_allclose(cv.rgb, compose(cv.images, cv.classes), rtol=0, atol=1e-5 * float(cv.rgb.max()))
    cv.settle()
    assert relative_error(cv.images[2], _oracle(vol, r, cv, moved.transfer)) < 1e-3


def test_compose_is_additive_in_colour() -> None:
    a, b = np.full((2, 3), 2.0, np.float32), np.full((2, 3), 1.0, np.float32)
    classes = [
        ColourClass(TransferFunction.threshold(0.0), (1.0, 0.0, 0.0), 0.5),
        ColourClass(TransferFunction.threshold(1.0), (0.0, 1.0, 1.0), 2.0),
    ]
    rgb = compose([a, b], classes)
    assert rgb.shape == (2, 3, 3)
    np.testing.assert_allclose(rgb[0, 0], [1.0, 2.0, 2.0])


@pytest.mark.parametrize(
    "spec, mode, lo, hi",
    [
        ("300::white", "above", 300.0, None),
        (":-500:cyan", "below", -500.0, None),
        ("100:300:#ff0000:0.5", "window", 100.0, 300.0),
    ],
)
def test_class_specs(spec, mode, lo, hi) -> None:
    c = parse_class(spec, soft=10.0)
    assert (c.transfer.mode, c.transfer.lo, c.transfer.hi, c.transfer.soft) == (mode, lo, hi, 10.0)
    assert c.weight == (0.5 if spec.endswith("0.5") else 1.0)
    assert parse_colour("#ff8000") == (1.0, 128 / 255, 0.0)


@pytest.mark.parametrize(
    "spec, message",
    [
        ("300:white", "LO:HI:COLOUR"),
        ("::white", "needs LO or HI"),
        ("abc::white", "is not a number"),
        ("300:100:red", "swap them"),
        ("300::purpleish", "unknown colour"),
        ("300::red:-1", "weight must be >= 0"),
        ("300::#12345", "unknown colour"),
    ],
)
def test_bad_class_specs_are_named_in_one_line(spec, message) -> None:
    with pytest.raises(ValueError, match=message) as info:
        parse_class(spec)
    assert "\n" not in str(info.value)


def test_presets_load_and_hold_ct_classes() -> None:
    presets = load_presets()
    assert {"bone-soft-vessels", "bone", "lung", "ct-four"} <= set(presets)
    assert all(1 <= len(v) <= MAX_CLASSES for v in presets.values())
    bone = presets["bone"][0]
    assert bone.transfer.mode == "above" and bone.transfer.lo == 300.0


def test_class_view_refuses_too_many_classes(ct) -> None:
    _, r = ct
    with pytest.raises(ValueError, match="1 to 4"):
        ClassView(r, np.eye(3), CLASSES + CLASSES[:1])


def test_cli_writes_colour_png_tiff_npy_with_sidecars(tmp_path) -> None:
    import tifffile
    from PIL import Image

    from fvr_core.cli import main

    vol = _ct_like()
    src = tmp_path / "ct.npy"
    np.save(src, vol.data)
    classes = ["-100:150:skin", "150:450:red:1.5", "450::bone:0.6"]
    args = [str(src), "--spacing", "1", "1", "1", "--size", "32", "--class-soft", "20"]
    for ext in ("png", "tif", "npy"):
        out = tmp_path / f"c.{ext}"
        cmd = args + ["-o", str(out)]
        for c in classes:
            cmd += ["--class", c]
        assert main(cmd) == 0
        side = json.loads((tmp_path / f"c.{ext}.json").read_text())
        assert [c["colour_hex"] for c in side["classes"]] == ["#f2b28c", "#ff261a", "#fff2cc"]
        assert side["classes"][0]["transfer_function"]["soft"] == 20.0
    assert np.asarray(Image.open(tmp_path / "c.png")).shape == (32, 32, 3)
    tif = tifffile.imread(tmp_path / "c.tif")
    assert tif.shape == (32, 32, 3) and tif.dtype == np.uint16
    planes = np.load(tmp_path / "c.npy")
    assert planes.shape == (3, 32, 32) and planes.dtype == np.float32


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--class", "300:white"], "LO:HI:COLOUR"),
        (["--class", "300::white", "--tau", "300"], "--class cannot be combined"),
        (["--class", "1::red"] * 5, "at most 4"),
    ],
)
def test_cli_refuses_bad_classes_in_one_line(tmp_path, capsys, extra, message) -> None:
    from fvr_core.cli import main

    src = tmp_path / "ct.npy"
    np.save(src, _ct_like().data)
    assert main([str(src), "-o", str(tmp_path / "x.png")] + extra) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_cli_depth_cue_writes_its_ramp_and_refuses_bad_strengths(tmp_path, capsys) -> None:
    from fvr_core.cli import main

    src = tmp_path / "ct.npy"
    np.save(src, _ct_like().data)
    base = [str(src), "--spacing", "1", "1", "1", "--size", "32", "--tau", "0"]
    assert main(base + ["-o", str(tmp_path / "d.npy"), "--depth-cue", "0.8"]) == 0
    side = json.loads((tmp_path / "d.npy.json").read_text())
    dc = side["depth_cue"]
    assert dc["a"] + dc["b_per_mm"] * dc["z_near_mm"] == pytest.approx(1.0)
    assert dc["a"] + dc["b_per_mm"] * dc["z_far_mm"] == pytest.approx(0.2)
    assert main(base + ["-o", str(tmp_path / "p.npy")]) == 0
    cued, plain = np.load(tmp_path / "d.npy"), np.load(tmp_path / "p.npy")
    assert 0.2 * plain.sum() < cued.sum() < plain.sum()  # dimmer, by a weight between 0.2 and 1
    capsys.readouterr()
    assert main(base + ["-o", str(tmp_path / "x.npy"), "--depth-cue", "1.5"]) == 2
    err = capsys.readouterr().err
    assert "--depth-cue" in err and "from 0 (none) to 1" in err and err.count("\n") == 1
