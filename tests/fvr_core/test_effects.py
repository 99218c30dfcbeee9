"""fvr_core.effects: the viewer's frames with colour classes, depth cue and shading are the engine's own (ClassView,
depth_cued_frame, shade, compose), settled frames are exact, and bad effects are refused in one line."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction
from fvr_core.classes import ClassView, compose
from fvr_core.depth import depth_cued_frame, depth_range, ramp
from fvr_core.effects import Effects, EffectsRequest, EffectsView, coverage_note
from fvr_core.reference import bandlimited_projection, classified, footprint_projection, relative_error
from fvr_core.renderer import SLICE_RESIDUAL
from fvr_core.shading import shade
from tests.fvr_core.test_classes import CLASSES, _ct_like, _rotation


@pytest.fixture(scope="module")
def ct():
    vol = _ct_like()
    return vol, FourierRenderer(vol, image_size=18, cache=None)


def _request(effects: Effects, seed: int = 3, size: int = 20) -> EffectsRequest:
    return EffectsRequest(_rotation(seed), TransferFunction.threshold(450.0), "final", size, False, effects=effects)


def test_a_dragged_class_is_a_reweight_of_the_held_view_and_settles_exact(ct) -> None:
    vol, r = ct
    ev = EffectsView(r)
    f0 = ev.render(_request(Effects(tuple(CLASSES))))
    held = ev._classes
    moved = list(CLASSES)
    moved[1] = type(CLASSES[1])(TransferFunction.window(60.0, 250.0, 20.0), CLASSES[1].colour, 1.0, "soft")
    f1 = ev.render(_request(Effects(tuple(moved))))
    assert ev._classes is held  # same view: the class view is kept, one class reweighted
    np.testing.assert_array_equal(f1.planes[0], f0.planes[0])
    assert relative_error(f1.planes[1], f0.planes[1]) > 0.01
    np.testing.assert_allclose(f1.rgb, compose(list(f1.planes), moved), atol=1e-4 * float(f1.rgb.max()))
    settled = ev.render(_request(Effects(tuple(moved))), settle=lambda: False)
    assert settled.exact and all(settled.class_exact)
    period = r.working_geometry(settled.geometry).shape
    for c, plane in zip(moved, settled.planes):
        ref = bandlimited_projection(vol, settled.geometry, classified(vol, c.transfer, r.floor), period=period)
        assert relative_error(plane, ref) < 1e-3
    assert settled.image.shape == settled.geometry.shape and np.allclose(settled.image, settled.rgb.max(axis=2))


def test_depth_cue_and_shading_are_the_engines_own(ct) -> None:
    vol, r = ct
    tf = TransferFunction.threshold(450.0)
    req = _request(Effects(depth=0.7, relief_px=2.0, light_deg=30.0))
    got = EffectsView(r).render(req, settle=lambda: False)
    assert got.exact and got.rgb is None and r.refined_transfer == tf
    want = depth_cued_frame(r, req.rotation, tf, 0.7, "final", req.image_size)
    want_img = shade(want.image, want.geometry.pixel_size, 30.0, 2.0 * want.geometry.pixel_size)
    np.testing.assert_allclose(got.image, want_img, rtol=0, atol=1e-5 * float(np.abs(want_img).max()))
    plain = EffectsView(r).render(_request(Effects(relief_px=2.0, light_deg=30.0)))
    assert relative_error(plain.image, got.image) > 0.05  # the depth cue is in the image


def test_classes_with_depth_cue_settle_each_class(ct) -> None:
    vol, r = ct
    got = EffectsView(r).render(_request(Effects(tuple(CLASSES[:2]), depth=0.5)), settle=lambda: False)
    assert got.class_exact == (True, True) and got.planes.shape == (2, *got.geometry.shape)
    # one ramp for both classes: over the depth of what either keeps
    weights = ramp(0.5, *depth_range(r, got.geometry, [c.transfer for c in CLASSES[:2]]))
    for c, plane in zip(CLASSES[:2], got.planes):
        r.refine(c.transfer)
        want = depth_cued_frame(r, _rotation(3), c.transfer, 0.5, "final", 20, weights=weights).image
        np.testing.assert_allclose(plane, want, rtol=0, atol=1e-5 * float(np.abs(want).max()))


def test_effects_render_on_an_export_region_of_any_shape_and_keep_the_screen_view(ct) -> None:
    """An export's region (another centre, pixel size and a non-square shape): settled class planes equal to the
    exact projection on that geometry, progress told per class, the class images held for the screen kept."""
    from fvr_core import ImageGeometry

    vol = ct[0]
    r = FourierRenderer(vol, image_size=18, cache=None)  # its own: the refinements here leave it refined
    ev = EffectsView(r)
    screen = ev.render(_request(Effects(tuple(CLASSES))))
    held = ev._classes
    rot = _rotation(3)
    square = r.geometry(rot, "final", 26, 0.7 * screen.geometry.pixel_size, vol.center + 0.8 * rot[:, 0])
    geo = ImageGeometry(square.rotation, square.centre, square.pixel_size, (20, 26))
    told: list[tuple[float, str]] = []
    got = ev.render(
        _request(Effects(tuple(CLASSES))), settle=lambda: False, geometry=geo, progress=lambda f, m: told.append((f, m))
    )
    assert got.geometry.shape == (20, 26) and got.planes.shape == (len(CLASSES), 20, 26) and got.exact
    assert got.rgb.shape == (20, 26, 3) and got.geometry.pixel_size == pytest.approx(geo.pixel_size)
    assert told[-1][0] == 1.0 and any("settling class" in m for _, m in told)
    period = r.working_geometry(geo).shape
    for c, plane in zip(CLASSES, got.planes):
        ref = bandlimited_projection(vol, geo, classified(vol, c.transfer, r.floor), period=period)
        assert relative_error(plane, ref) < 1e-3
    assert ev._classes is held  # the screen's class view is not replaced by the export's
    cued = ev.render(_request(Effects(depth=0.6, relief_px=1.0)), settle=lambda: False, geometry=geo)
    want = depth_cued_frame(r, rot, TransferFunction.threshold(450.0), 0.6, geometry=geo).image
    want = shade(want, geo.pixel_size, 315.0, geo.pixel_size)
    assert cued.image.shape == (20, 26) and cued.exact
    np.testing.assert_allclose(cued.image, want, rtol=0, atol=1e-5 * float(np.abs(want).max()))


def test_the_estimate_covers_each_class_and_says_what_it_does_not(ct) -> None:
    vol, r = ct
    ev = EffectsView(r)
    req = _request(Effects(tuple(CLASSES), depth=0.3, relief_px=1.0))
    est = ev.estimate(req)
    assert [p["name"] for p in est["per_transfer"]] == [c.name for c in CLASSES]
    assert est["image_relative_error"] == max(p["image_relative_error"] for p in est["per_transfer"])
    assert "not estimated" not in est["covers"] and est["covers"].endswith(".") and ". " not in est["covers"]
    assert all(w in est["covers"] for w in ("each class", "depth cue's ramp", "shading's derivative", "ringing"))
    assert "0.1 %" in est["covers"]  # a settled depth-cued frame: the depth-cued slice's residual, named
    assert coverage_note(Effects()) == ""
    # a settled frame holds every class exact, though the renderer keeps only the last one refined
    settled = ev.render(_request(Effects(tuple(CLASSES))), settle=lambda: False)
    assert r.refined_transfer == CLASSES[-1].transfer
    held = ev.estimate(_request(Effects(tuple(CLASSES))), settled)
    assert all(p["truncation"] == 0.0 and p["refined"] for p in held["per_transfer"])
    # what remains is the slice interpolation and the pixels' ringing and resolution, counted as a plain frame's
    for p in held["per_transfer"]:
        assert p["image_relative_error"] == pytest.approx(math.hypot(SLICE_RESIDUAL["float32"], p["resolution"]))
    assert est["image_relative_error"] > held["image_relative_error"]
    assert ClassView  # the class images of one view are ClassView's (fvr_core.classes)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"depth": 1.5}, "depth-cue strength must be from 0"),
        ({"relief_px": -1.0}, "relief must be 0 to 50"),
        ({"light_deg": float("nan")}, "light angle must be a finite"),
        ({"classes": tuple(CLASSES) * 2}, "at most 4 colour classes"),
    ],
)
def test_bad_effects_are_refused_in_one_line(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        Effects(**kwargs)


def test_effects_round_trip_through_json_and_bad_records_are_refused() -> None:
    import json

    eff = Effects(tuple(CLASSES), depth=0.4, relief_px=3.5, light_deg=45.0)
    back = Effects.from_dict(json.loads(json.dumps(eff.to_dict(pixel_size=0.7))))
    assert back == eff
    assert Effects.from_dict(Effects().to_dict()) == Effects()
    assert Effects.from_dict({}) == Effects()
    unlit = Effects(depth=0.4, light_deg=45.0)  # shading off: the sidecar leaves the light out, a memory keeps it
    assert Effects.from_dict(unlit.to_dict()).light_deg == Effects().light_deg
    assert Effects.from_dict(json.loads(json.dumps(unlit.to_dict(keep_light=True)))) == unlit
    for bad in (
        [],
        "x",
        {"classes": [{"transfer_function": {"mode": "sideways", "lo": 1}, "colour_rgb": [1, 1, 1]}]},
        {"classes": [{"colour_rgb": [1, 1, 1]}]},
        {"depth_cue": {"strength": 7}},
        {"shading": {"relief_px": "a lot"}},
        {"classes": 3},
    ):
        with pytest.raises(ValueError, match="effects"):
            Effects.from_dict(bad)


@functools.lru_cache(maxsize=1)
def head_phantom_small():
    """The CT-like head phantom at 64 x 64 x 56 voxels of 3 x 3 x 3.75 mm (a renderer of it builds in a second)."""
    from fvr_core.phantom import head_phantom

    return head_phantom((64, 64, 56), (3.0, 3.0, 3.75))


def measured_and_estimated(
    r: FourierRenderer, effects: Effects, tf: TransferFunction, rotation: np.ndarray, settle: bool, size: int = 96
) -> tuple[float, float, dict]:
    """(measured, estimated, readout) for a frame with ``effects`` of ``tf``: its relative error against the
    reference (the projection of the classified voxels averaged over each pixel's footprint, as the readout
    promises for plain frames, each voxel weighted by the depth ramp at its own depth when the depth cue is on,
    then shaded as the frame is) and EffectsView.estimate's figure for it."""
    vol = r.volume
    ev = EffectsView(r)
    req = EffectsRequest(rotation, tf, "final", size, False, effects=effects)
    frame = ev.render(req, settle=(lambda: False) if settle else None)
    assert frame.exact == settle
    geo = frame.geometry
    values = classified(vol, tf, r.floor)
    if effects.depth > 0:
        a, b = ramp(effects.depth, *depth_range(r, geo, [tf]))
        ijk = np.indices(vol.shape).reshape(3, -1).T.astype(float)
        z = ((vol.world_from_index(ijk) - geo.centre) @ geo.view_direction).reshape(vol.shape)
        values = values * (a + b * z)
    ref = footprint_projection(vol, geo, values, period=r.working_geometry(geo).shape)
    if effects.relief_px > 0:
        ref = shade(ref, geo.pixel_size, effects.light_deg, effects.relief_px * geo.pixel_size)
    readout = ev.estimate(req, frame)
    return relative_error(frame.image, ref), readout["image_relative_error"], readout


#: what the readout promises (docs/method.md, "The error estimate"): within 2x of the measured error, never under
#: it by more than 1.5x
OVER, UNDER = 2.0, 1.5

#: thresholds of the phantom in HU where the dragged frames' errors are the basis's truncation (bone, dense bone,
#: soft tissue)
READOUT_TRANSFERS = [
    TransferFunction.threshold(300.0),
    TransferFunction.threshold(700.0, soft=20.0),
    TransferFunction.window(-100.0, 150.0, 40.0),
]


def test_the_readout_of_depth_cue_with_shading_is_within_its_factors_of_the_measured_error() -> None:
    """Depth cue and shading together: dragged (the basis without exact edges, depth-weighted, then shaded on the
    estimate's coarse pixels) within OVER / UNDER of the measured error at three thresholds, where shading lowers
    the relative error (the basis's smooth leakage, 10 % -> 7 % at 300 HU) and where it raises it (dense bone);
    settled, the depth-cued residual figure, not 0, and not under the measured."""
    from fvr_core.depth import DEPTH_RESIDUAL

    r = FourierRenderer(head_phantom_small(), image_size=96, cache=None)
    eff = Effects(depth=0.7, relief_px=3.0, light_deg=300.0)
    for tf in READOUT_TRANSFERS:
        m, e, readout = measured_and_estimated(r, eff, tf, _rotation(5), settle=False)
        assert m / UNDER <= e <= OVER * m, (tf.describe(), m, e)
    m, e, readout = measured_and_estimated(r, eff, READOUT_TRANSFERS[0], _rotation(5), settle=True)
    entry = readout["per_transfer"][0]
    assert entry["refined"] and e == pytest.approx(math.hypot(DEPTH_RESIDUAL, entry["resolution"]))
    assert m / UNDER <= e <= OVER * m, (m, e)  # settled: the pixels' ringing and resolution remain
