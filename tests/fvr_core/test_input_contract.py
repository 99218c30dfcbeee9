"""Issue 15, items 6 and 11 (part): Volume normalises byte order and float16; TransferFunction's constructors
refuse reversed windows with a ValueError instead of an AttributeError."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, named_view


def _blob() -> np.ndarray:
    rng = np.random.default_rng(4)
    ii, jj, kk = np.meshgrid(*(np.linspace(-1, 1, n) for n in (20, 18, 16)), indexing="ij")
    return np.round(400 * np.exp(-(ii**2 + jj**2 + kk**2) / 0.2) + rng.normal(0, 5, ii.shape)).astype(np.int16)


def _image(data: np.ndarray) -> np.ndarray:
    r = FourierRenderer(Volume(data), image_size=24, cache=None)
    return r.render(named_view("anterior"), TransferFunction.threshold(100.0)).image


def test_a_big_endian_volume_renders_as_the_native_one():
    data = _blob()
    swapped = data.astype(">i2")
    vol = Volume(swapped)
    assert vol.data.dtype.isnative and vol.data.dtype == np.int16
    np.testing.assert_array_equal(vol.data, data)
    np.testing.assert_array_equal(_image(swapped), _image(data))


def test_a_float16_volume_is_read_as_float32():
    data = _blob().astype(np.float16)
    vol = Volume(data)
    assert vol.data.dtype == np.float32
    image = _image(data)
    assert np.isfinite(image).all()
    np.testing.assert_allclose(image, _image(data.astype(np.float32)), rtol=0, atol=1e-6 * np.abs(image).max())


def test_transfer_function_constructors():
    assert TransferFunction.window(1, 5) == TransferFunction("window", 1.0, 5.0)
    assert TransferFunction.below(3, soft=2) == TransferFunction("below", 3.0, None, 2.0)
    with pytest.raises(ValueError, match="reversed"):
        TransferFunction.window(5, 1)


@pytest.mark.parametrize("values", [(0, 1), (5, 6), (0, 7)])
def test_a_two_valued_volume_opens_with_a_threshold_that_keeps_its_object(values):
    """Issue 15 item 7: Otsu over the single node above the floor returned a threshold above every value."""
    from fvr_core.transfer import default_threshold

    data = np.full((12, 10, 8), values[0], np.int16)
    data[3:9, 2:8, 2:6] = values[1]
    r = FourierRenderer(Volume(data), image_size=16, cache=None)
    tau = default_threshold(r.grid.values, r.hist, r.floor, "")
    assert tau == values[1]
    tf = TransferFunction.threshold(tau)
    assert r.kept_fraction(tf) == pytest.approx(1.0)
    assert r.render(named_view("anterior"), tf).image.max() > 0


@pytest.mark.parametrize("centre", [(np.nan, 0.0, 0.0), (0.0, np.inf, 0.0), (1.0, 2.0), "here"])
def test_a_centre_that_is_not_a_finite_point_is_refused(centre):
    """Issue 15 item 8 (part): ``centre=(nan, 0, 0)`` returned an all-NaN image."""
    r = FourierRenderer(Volume(_blob()), image_size=16, cache=None)
    with pytest.raises(ValueError, match="`centre` must be"):
        r.render(np.eye(3), TransferFunction.threshold(100.0), centre=centre)


def _smooth(shape=(20, 18, 16)) -> np.ndarray:
    ii, jj, kk = np.meshgrid(*(np.linspace(-1, 1, n) for n in shape), indexing="ij")
    return np.exp(-(ii**2 + jj**2 + kk**2) / 0.2)


def test_a_floor_far_below_the_data_is_refused_with_the_numbers():
    """Issue 15 item 4: ``floor=-1e36`` wrote an all-NaN image with "estimated image error 0.0 %"."""
    with pytest.raises(ValueError, match=r"over the floor -1e\+36.*beyond the 1e\+37 .*raise the floor or rescale"):
        FourierRenderer(Volume(_smooth().astype(np.float32)), floor=-1e36, cache=None)


def test_huge_values_with_huge_voxels_are_refused_before_rendering():
    """Issue 15 item 4: values of 9e28 with 1 m voxels gave an Inf image; the guard now counts the voxel volume
    and the pixel size, not only the values."""
    data = (9e28 * _smooth((60, 60, 60))).astype(np.float32)
    volume = Volume(data, spacing=(1000.0, 1000.0, 1000.0))
    with pytest.raises(ValueError, match="mm pixels, of voxels of 1e\\+09 mm\\^3.*beyond float32 images"):
        FourierRenderer(volume, image_size=512, cache=None)
    r = FourierRenderer(volume, image_size=32, cache=None)
    assert np.isfinite(r.render(named_view("anterior"), TransferFunction.threshold(1e28)).image).all()
    with pytest.raises(ValueError, match="beyond float32 images; use fewer or larger pixels"):
        r.render(named_view("anterior"), TransferFunction.threshold(1e28), image_size=512)
    # the same values in 1 mm voxels render, finite
    r = FourierRenderer(Volume((1e25 * _smooth()).astype(np.float32)), image_size=24, cache=None)
    image = r.render(named_view("anterior"), TransferFunction.threshold(1e24)).image
    assert np.isfinite(image).all() and image.max() > 0
    with pytest.raises(ValueError, match="use fewer or larger pixels"):  # tiny pixels: a huge pixel scale
        r.render(named_view("anterior"), TransferFunction.threshold(1e24), pixel_size=1e-7, image_size=24)


def test_values_too_small_for_float32_are_refused_not_rendered_black():
    """Issue 15 item 11: float64 data near 1e-300 rendered all zero without a word."""
    with pytest.raises(ValueError, match="too small for the float32 spectra.*rescale"):
        FourierRenderer(Volume(1e-300 * _smooth()), cache=None)
    # small but representable values render like the scaled-up ones
    small = FourierRenderer(Volume(1e-12 * _smooth()), image_size=24, cache=None)
    big = FourierRenderer(Volume(_smooth()), image_size=24, cache=None)
    a = small.render(named_view("anterior"), TransferFunction.threshold(0.3e-12)).image
    b = big.render(named_view("anterior"), TransferFunction.threshold(0.3)).image
    assert a.max() > 0
    np.testing.assert_allclose(a * 1e12, b, rtol=0, atol=1e-3 * b.max())


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")  # pyFFTW's normalisation of the Inf slice
def test_a_non_finite_image_is_never_returned(monkeypatch):
    """The last line of defence behind the magnitude guards: with the guard lifted, the overflowing render of
    the test above raises instead of returning an Inf image."""
    import fvr_core.renderer as renderer_module

    monkeypatch.setattr(renderer_module, "MAX_SUM", 1e60)
    data = (9e28 * _smooth((60, 60, 60))).astype(np.float32)
    r = FourierRenderer(Volume(data, spacing=(1000.0, 1000.0, 1000.0)), image_size=512, cache=None)
    tf = TransferFunction.threshold(1e28)
    r.refine(tf)
    with pytest.raises(FloatingPointError, match="non-finite pixels"):
        r.render(named_view("anterior"), tf)


@pytest.mark.parametrize("case", ["zoomed", "off-centre", "oblique zoomed"])
def test_zoomed_or_off_centre_images_do_not_wrap_around(case):
    """Issue 15 item 8: small pixels or a centre away from the volume wrapped the projection into the image.
    The image now equals the exact spatial-domain projection on its own pixel grid as closely as at the default
    geometry (0.56-0.64 % here, the reference's pixel-centre sampling); before, 19-37 %."""
    from fvr_core.reference import classified, exact_projection, relative_error
    from fvr_core.views import view_from_angles

    vol = Volume((1000 * _smooth((32, 30, 28))).astype(np.float32), spacing=(1.0, 1.2, 1.1))
    r = FourierRenderer(vol, image_size=64, cache=None)
    tf = TransferFunction.threshold(-1e9)  # keeps everything: a smooth classified volume, exact to the slice
    rotation = named_view("anterior") if case != "oblique zoomed" else view_from_angles(30.0, 20.0)
    default = r.geometry(rotation, "final")
    pixel = default.pixel_size / (3.0 if "zoomed" in case else 1.0)
    centre = vol.center + (np.array([15.0, 0.0, 12.0]) if case == "off-centre" else 0.0)
    frame = r.render(rotation, tf, pixel_size=pixel, image_size=48, centre=centre)
    assert frame.image.shape == (48, 48) and frame.geometry.pixel_size == pytest.approx(pixel)
    reference = exact_projection(vol, frame.geometry, classified(vol, tf, r.floor))
    assert relative_error(frame.image, reference) < 1e-2


def test_a_centre_far_outside_the_volume_is_refused_not_wrapped():
    r = FourierRenderer(Volume(_blob()), image_size=16, cache=None)
    with pytest.raises(
        ValueError,
        match="without wrap-around that needs a working image of .* use larger pixels or a centre nearer the volume",
    ):
        r.render(np.eye(3), TransferFunction.threshold(100.0), centre=(1e6, 0.0, 0.0))


def test_nan_voxels_are_refused_without_corrupting_memory():
    """Found by benchmarks/fuzz_api.py: the histogram pass indexed its bins with int(NaN) and wrote anywhere
    ("double free or corruption": the process aborted within 300 such volumes, before the renderer could refuse
    them). Run in a child process, so that a regression fails the test instead of killing the run."""
    import subprocess
    import sys

    code = """
import numpy as np
from fvr_core import FourierRenderer, Volume
from fvr_core.scan import scan_volume
rng = np.random.default_rng(0)
for k in range(300):
    shape = tuple(rng.integers(2, 14, 3))
    d = (rng.random(shape) * 10.0 ** rng.integers(0, 30)).astype(np.float32)
    d.flat[rng.integers(0, d.size)] = np.nan
    s = scan_volume(d, lambda v: v)
    assert s.nonfinite == 1 and abs(s.hist.sum() - (d.size - 1)) < 1e-6 * d.size, k  # NaN in no bin
try:
    FourierRenderer(Volume(d), n_spectra=2, image_size=32, cache=None)
except ValueError as e:
    print("refused:", e)
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "refused:" in res.stdout and "NaN or Inf" in res.stdout
