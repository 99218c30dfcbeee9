"""Issue 14: images against oracles that are exact by construction: Gaussian blobs, whose line integrals have a
closed form (fvr_core.reference.gaussian_blobs_projection), and the projection band-limited to the image's own
pixel grid by exact Fourier sums over the voxels (fvr_core.reference.bandlimited_projection)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fvr_core import FourierRenderer, TransferFunction, View, Volume, named_view
from fvr_core.cli import build_parser
from fvr_core.reference import (
    bandlimited_projection,
    classified,
    gaussian_blobs,
    gaussian_blobs_projection,
    relative_error,
    voxel_transform,
)
from fvr_core.renderer import ImageGeometry
from fvr_core.views import view_from_angles

BLOBS = [(14.8, (30.0, 30.0, 30.0), 4.83), (3.0, (22.0, 35.0, 28.0), 3.0)]

#: an oblique rotation (no axis of it along an index axis, no right angle to one)
OBLIQUE = view_from_angles(37.0, -23.0)


@pytest.fixture(scope="module")
def blob_volume() -> Volume:
    """Values 1.1e-24..14.8 in float32, as in the issue's report (a sum of Gaussians on a 60^3 grid)."""
    return Volume(gaussian_blobs((60, 60, 60), BLOBS).astype(np.float32))


@pytest.mark.parametrize("floor", [0.0, 1e-30, None])
def test_a_floor_just_below_the_data_minimum_keeps_the_image(blob_volume, floor) -> None:
    """``--floor 0`` with values from 1e-24 made the first node's basis functions 1e20 times the rest: dragged
    (unrefined) frames were 9x to 6000x off while the estimate said 0.0 %. Now every floor gives the same image."""
    r = FourierRenderer(blob_volume, floor=floor, image_size=64, cache=None)
    tf = TransferFunction.threshold(-1.0)  # keeps every value: the image is the projection of value - floor
    frame = r.render(named_view("left"), tf)
    exact = gaussian_blobs_projection(blob_volume, BLOBS, frame.geometry)  # value - floor = value here
    assert relative_error(frame.image, exact) < 1e-2  # 0.26 % measured for each floor
    r.refine(tf)
    refined = r.render(named_view("left"), tf)
    assert relative_error(refined.image, exact) < 1e-3


# ------------------------------------------------------------------------ the band-limited oracle itself
def test_the_oracle_matches_the_closed_form_of_smooth_blobs() -> None:
    """Blobs of sigma >= 3 voxels hold nothing beyond the pixel grid's Nyquist frequency at 1 mm pixels: the
    band-limited projection equals their closed-form line integrals."""
    blobs = [(5.0, (16.0, 15.0, 16.5), 2.5), (2.0, (14.0, 17.0, 15.0), 2.0)]
    vol = Volume(gaussian_blobs((32, 33, 32), blobs), spacing=(1.0, 0.9, 1.1))
    for shape in ((56, 56), (57, 55)):
        geo = ImageGeometry(OBLIQUE, vol.center, 1.0, shape)
        ref = bandlimited_projection(vol, geo, vol.data.astype(float))
        assert relative_error(ref, gaussian_blobs_projection(vol, blobs, geo)) < 1e-6


def test_the_oracle_is_real_and_unique_at_the_nyquist_frequency() -> None:
    """On an even axis the DFT has one bin for -n/2 and +n/2: the oracle weighs both by 1/2, so the image of a
    real volume is real and the image of a voxel at the centre of an even image (between pixels) is symmetric."""
    data = np.zeros((9, 9, 9))
    data[4, 4, 4] = 1.0
    vol = Volume(data)
    geo = ImageGeometry(np.eye(3), vol.center, 1.5, (16, 16))
    img = bandlimited_projection(vol, geo, data)
    # the voxel sits at the centre of an even image: between pixels, so the image is symmetric both ways
    np.testing.assert_allclose(img, img[::-1, ::-1], atol=1e-12 * abs(img).max())
    assert img.sum() * 1.5**2 == pytest.approx(1.0, rel=1e-9)  # the DC bin: the volume's integral


def test_exact_sums_and_finufft_agree() -> None:
    pytest.importorskip("finufft")
    rng = np.random.default_rng(3)
    g = rng.random((7, 9, 8))
    kappa = rng.uniform(-0.5, 0.5, (300, 3))
    centre = np.array([3.2, 4.0, 3.9])
    a = voxel_transform(g, kappa, centre, "direct")
    b = voxel_transform(g, kappa, centre, "finufft")
    assert np.linalg.norm(a - b) / np.linalg.norm(a) < 1e-9


# -------------------------------------------------------------- settled images against the band-limited oracle
def _nyquist_volume(dtype: type = np.int16) -> Volume:
    """A small CT-like volume with energy at the Nyquist frequency of 2 mm pixels: slabs alternating every 2
    voxels (1 mm) along i and k (a period of 2 pixels), over noise and a bright block."""
    rng = np.random.default_rng(14)
    shape = (22, 20, 18)
    i, _, k = np.indices(shape)
    data = (
        200.0 * rng.random(shape) + 600.0 * (((i + 1) // 2 + (k + 1) // 2) % 2) + 900.0 * ((i > 6) & (i < 15) & (k > 5))
    )
    data[:, :, :2] = -1000.0  # some air at the floor
    if np.dtype(dtype).kind == "f":
        return Volume((data + rng.random(shape)).astype(dtype), units="HU")
    return Volume(np.round(data).astype(dtype), units="HU")


def _settled_error(
    r: FourierRenderer,
    vol: Volume,
    tf: TransferFunction,
    rotation: np.ndarray,
    image_size: int | None = None,
    pixel_size: float | None = None,
) -> tuple[float, float]:
    """(relative L2 error of the refined frame against the band-limited oracle, the fraction of the oracle's
    energy on the image spectrum's Nyquist row and column)."""
    r.refine(tf)
    frame = r.render(rotation, tf, image_size=image_size, pixel_size=pixel_size)
    assert r.error_estimate(rotation, tf)["refined"]
    geo = frame.geometry
    ref = bandlimited_projection(vol, geo, classified(vol, tf, r.floor), period=r.working_geometry(geo).shape)
    spec = np.abs(np.fft.fft2(ref)) ** 2
    rows, cols = geo.shape
    on_lines = (spec[rows // 2].sum() if rows % 2 == 0 else 0.0) + (spec[:, cols // 2].sum() if cols % 2 == 0 else 0.0)
    return relative_error(frame.image, ref), float(on_lines / spec.sum())


@pytest.fixture(scope="module")
def nyquist_renderer() -> tuple[FourierRenderer, Volume]:
    vol = _nyquist_volume()
    return FourierRenderer(vol, image_size=16, cache=None), vol


@pytest.mark.parametrize("size", [16, 17, 20, 21])
@pytest.mark.parametrize("rotation", [named_view("anterior"), OBLIQUE], ids=["anterior", "oblique"])
def test_settled_images_are_exact_at_the_image_nyquist_frequency(nyquist_renderer, size, rotation) -> None:
    """The issue's stripes: the refined (settled) image sampled only -n/2 of an even axis, and in the corner
    bin (-n/2, -n/2) that is only one of the four frequencies it stands for: 1.1-1.4 % off on the oblique view
    at even sizes. Now within 1e-3 for even and odd sizes (0.5-1.4e-4 measured)."""
    r, vol = nyquist_renderer
    tf = TransferFunction.threshold(500.0)
    err, on_lines = _settled_error(r, vol, tf, rotation, image_size=size, pixel_size=2.0)
    if size % 2 == 0:
        assert on_lines > 1e-3  # the test means something: the Nyquist lines hold 0.1-7 % of the energy
    assert err < 1e-3


@pytest.mark.parametrize("size", [16, 17])
@pytest.mark.parametrize("rotation", [named_view("anterior"), OBLIQUE], ids=["anterior", "oblique"])
def test_packed_spectra_are_exact_at_the_image_nyquist_frequency(nyquist_renderer, size, rotation) -> None:
    """Two real basis functions share one complex spectrum (c = b + i b'), and a dragged frame is the real part
    of sum gamma_m P_m: each view image P_m must be image(x b) + i image(x b'). On an even axis's Nyquist bin the
    slice held (B + i B')(-n/2) alone, so the real part mixed Im B' into b's Nyquist lines. Each of the 9 images
    is now within 1e-3 of the oracle (1.4-4.5e-4 measured)."""
    r, vol = nyquist_renderer
    images, geo = r.view_images(rotation, image_size=size, pixel_size=2.0)
    nodes = vol.data.astype(np.int64) - int(r.grid.start)  # integer data: each voxel's value is a grid node
    x = np.maximum(vol.data - r.floor, 0.0)
    for m in range(r.basis.n_spectra):
        f = r.basis.functions[nodes, m]
        ref = bandlimited_projection(vol, geo, x * f.real) + 1j * bandlimited_projection(vol, geo, x * f.imag)
        assert np.linalg.norm(images[m] - ref) / np.linalg.norm(ref) < 1e-3


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_float_refinement_is_exact(dtype) -> None:
    """The issue saw float input (an NRRD of float32 values) refined 0.6 % off: settled float images must meet
    the same 1e-3 as integer ones, at an oblique view and an even image."""
    vol = _nyquist_volume(dtype)
    assert vol.data.dtype == dtype
    r = FourierRenderer(vol, image_size=16, cache=None)
    for tf in (TransferFunction.threshold(500.5), TransferFunction.window(100.25, 1200.0, soft=50.0)):
        err, _ = _settled_error(r, vol, tf, OBLIQUE, image_size=20, pixel_size=1.7)
        assert err < 1e-3


def test_settled_images_are_exact_at_any_rotation(nyquist_renderer) -> None:
    r, vol = nyquist_renderer
    tf = TransferFunction.threshold(300.0)
    rng = np.random.default_rng(5)
    for _ in range(3):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rot = q * np.sign(np.linalg.det(q))  # a proper rotation
        err, _ = _settled_error(r, vol, tf, rot, image_size=18, pixel_size=1.5)
        assert err < 1e-3


def test_settled_images_are_exact_at_the_default_cli_geometry() -> None:
    """``fvr render``'s geometries: by default the data's resolution over the view's projected extent
    (``fitted_geometry``), and ``--size 512``, a 512^2 image over the volume's diagonal (pixels finer than the
    voxels, so the volume's Nyquist cube ends inside the image's band)."""
    pytest.importorskip("finufft")  # 263,000 frequencies: exact sums would take a minute
    assert build_parser().parse_args(["in.nrrd", "-o", "out.npy"]).size is None
    size = build_parser().parse_args(["in.nrrd", "-o", "out.npy", "--size", "512"]).size
    vol = _nyquist_volume()
    r = FourierRenderer(vol, image_size=size, cache=None)
    tf = TransferFunction.threshold(500.0)
    front = named_view("anterior")
    err, _ = _settled_error(r, vol, tf, front)
    assert r.geometry(front).shape == (size, size)
    assert err < 1e-3
    fitted = r.fitted_geometry(front)  # the default: refined above, so this frame is exact too
    frame = View(r, fitted).render(tf)
    ref = bandlimited_projection(vol, fitted, classified(vol, tf, r.floor), period=r.working_geometry(fitted).shape)
    assert fitted.pixel_size == pytest.approx(min(vol.spacing)) and relative_error(frame.image, ref) < 1e-3


# ------------------------------------------------------------------------------------------------ the floor
_DTYPES = (np.uint8, np.int16, np.int32, np.float32, np.float64)


@st.composite
def _floor_cases(draw: st.DrawFn) -> tuple[np.ndarray, float | None, float]:
    """(data, floor, threshold): a tiny volume of any dtype and value range, a floor at or below its minimum
    (exactly at it, a rounding below, a little, as far again as the range, 100 ranges, or the default), and a
    threshold inside the values or below them all."""
    dtype = np.dtype(draw(st.sampled_from(_DTYPES)))
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    i, j, k = np.indices((10, 9, 8))
    smooth = np.exp(-((i - 4.5) ** 2 + (j - 4.0) ** 2 + (k - 3.5) ** 2) / 10.0) + 0.3 * rng.random((10, 9, 8))
    if dtype.kind == "f":
        span = draw(st.sampled_from([1e-3, 1.0, 14.8, 3000.0]))
        offset = draw(st.sampled_from([0.0, 1e-24, -1024.0, 500.0]))
        data = (offset + span * smooth).astype(dtype)
    else:
        info = np.iinfo(dtype)
        span = draw(st.sampled_from([3, 200, 4000]))
        span = min(span, int(info.max) - max(int(info.min), -2000))
        lo = draw(st.integers(max(int(info.min), -2000), int(info.max) - span))
        data = np.round(lo + span * smooth / smooth.max()).astype(dtype)
    vmin, vmax = float(data.min()), float(data.max())
    below = draw(st.sampled_from(["none", "at", "ulp", "tiny", "range", "far"]))
    floor = {
        "none": None,
        "at": vmin,
        "ulp": float(np.nextafter(vmin, -np.inf)),
        "tiny": vmin - 1e-6 * (vmax - vmin),
        "range": vmin - (vmax - vmin),
        "far": vmin - 100.0 * (vmax - vmin),
    }[below]
    q = draw(st.sampled_from([None, 0.3, 0.7]))
    tau = vmin - 1.0 - abs(vmin) if q is None else float(np.quantile(data, q))
    return data, floor, tau


@settings(
    max_examples=20,
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(case=_floor_cases())
def test_any_floor_at_or_below_the_minimum_gives_the_exact_settled_image(case) -> None:
    """Issue 14: a floor just below the data minimum (``--floor 0`` on values from 6e-26) gave images of
    -5400..5700 for line integrals of 0..175. Over dtypes, value ranges and floors at or below the minimum, the
    settled image is within 1e-3 of the band-limited projection of (value - floor) w(value), and a dragged
    frame of "keep everything" within 2 % (the basis's truncation; the old failure was 9x to 6000x)."""
    data, floor, tau = case
    vol = Volume(data)
    r = FourierRenderer(vol, floor=floor, image_size=16, cache=None)
    assert r.floor <= float(data.min())
    everything = TransferFunction.threshold(float(data.min()) - 1.0 - abs(float(data.min())))
    for tf in (everything, TransferFunction.threshold(tau)):
        if r.kept_fraction(tf) == 0.0:
            continue
        values = classified(vol, tf, r.floor)
        if tf == everything:
            frame = r.render(OBLIQUE, tf, image_size=13, pixel_size=1.3)
            geo = frame.geometry
            ref = bandlimited_projection(vol, geo, values, period=r.working_geometry(geo).shape)
            assert relative_error(frame.image, ref) < 2e-2
        err, _ = _settled_error(r, vol, tf, OBLIQUE, image_size=12, pixel_size=1.3)
        assert err < 1e-3


@pytest.mark.parametrize("dtype", _DTYPES)
def test_a_floor_above_the_minimum_is_refused_in_one_line(dtype) -> None:
    """Refused right after the value scan (before any spectrum is built), for a floor a rounding above the
    minimum as for one in the middle of the values; the minimum itself is accepted."""
    data = np.round(100 * np.random.default_rng(1).random((8, 8, 8))).astype(dtype) + 7
    vmin, vmax = float(data.min()), float(data.max())
    for above in (1e-9, 0.01, 0.5):
        floor = vmin + max(above * (vmax - vmin), abs(vmin) * 1e-6)
        with pytest.raises(ValueError, match=r"^the floor .* is above the smallest value") as info:
            FourierRenderer(Volume(data), floor=floor, image_size=16, cache=None)
        assert "\n" not in str(info.value)
    assert FourierRenderer(Volume(data), floor=vmin, image_size=16, cache=None).floor == vmin
