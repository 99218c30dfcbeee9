"""Ringing suppression (fvr_core.antialias): the Gaussian taper and the pixel-footprint filter, checked on their
definitions and on the case that needs them: a slab thinner than a pixel, whose band-limited image rings
negative."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, antialias, named_view
from fvr_core.antialias import RINGING_SIGMA, edge_power, footprint_filter, ringing_sigma, suppress_ringing
from fvr_core.cli import main
from fvr_core.reference import classified, exact_projection, footprint_projection, relative_error, ringing


def test_the_taper_keeps_constants_and_the_sum_and_damps_the_highest_frequency() -> None:
    flat = np.full((32, 40), 3.5, np.float32)
    np.testing.assert_allclose(antialias(flat), flat, rtol=1e-6)
    rng = np.random.default_rng(0)
    img = rng.standard_normal((32, 40)).astype(np.float32)
    assert antialias(img).sum() == pytest.approx(float(img.sum()), abs=1e-3)
    nyquist = np.tile([1.0, -1.0], (32, 20)).astype(np.float32)  # alternating columns: the Nyquist frequency
    assert np.abs(antialias(nyquist)).max() == pytest.approx(np.exp(-0.5 / 0.6**2), rel=1e-4)  # exp(-1.39) = 0.25
    # against the definition: the 2-D DFT multiplied by the separable Gaussian
    u_r = 2 * np.abs(np.fft.fftfreq(32))[:, None]
    u_c = 2 * np.abs(np.fft.fftfreq(40))[None, :]
    want = np.fft.ifft2(np.fft.fft2(img) * np.exp(-0.5 * (u_r / 0.6) ** 2) * np.exp(-0.5 * (u_c / 0.6) ** 2)).real
    np.testing.assert_allclose(antialias(img), want, atol=1e-5)


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((1, 8)), np.zeros((2, 2, 2))])
def test_only_images(bad) -> None:
    with pytest.raises(ValueError, match="2-D image"):
        antialias(bad)


def test_a_thin_slab_stops_ringing_negative() -> None:
    data = np.zeros((64, 64, 6), np.float32)
    data[8:56, 8:56, 2:4] = 1000.0  # a 2 mm slab under ~2.6 mm pixels, seen edge-on
    vol = Volume(data, spacing=(1.0, 1.0, 1.0))
    r = FourierRenderer(vol, n_spectra=3, image_size=36)
    tf = TransferFunction.threshold(500.0)
    r.refine(tf)
    plain = r.render(named_view("anterior"), tf)
    smooth = r.render(named_view("anterior"), tf, antialias=True)
    assert not plain.antialiased and smooth.antialiased
    # View > Suppress ringing: the pixel-footprint filter, tapered (a sharp edge under pixels 2.5 voxels wide),
    # then nothing below 0
    ratio = r.voxels_per_pixel(plain.geometry)
    assert ratio > 2 and ringing_sigma(edge_power(np.fft.rfft2(plain.image), plain.image.shape), ratio) == RINGING_SIGMA
    np.testing.assert_allclose(smooth.image, suppress_ringing(plain.image, ratio), atol=1e-4 * plain.image.max())
    # the band-limited image of a structure thinner than a pixel rings to -29 % of its peak
    assert plain.image.min() < -0.2 * plain.image.max()
    assert smooth.image.min() >= 0.0
    assert smooth.image.sum() >= 0.999 * float(plain.image.sum())  # nothing lost (the filter keeps the sum)
    # nearer the projection averaged over each pixel (both models of the voxels) than the plain image
    cls = classified(vol, tf, r.floor)
    for ref in (footprint_projection(vol, plain.geometry, cls), exact_projection(vol, plain.geometry, cls, 4)):
        assert relative_error(smooth.image, ref) < 0.8 * relative_error(plain.image, ref)
        # and nearer than the untapered footprint filter (measured 0.165 vs 0.232 against F)
        untapered = np.maximum(footprint_filter(plain.image), 0.0)
        assert relative_error(smooth.image, ref) < 0.8 * relative_error(untapered, ref)


def test_the_footprint_filter_is_the_pixel_box() -> None:
    rng = np.random.default_rng(1)
    img = rng.standard_normal((30, 41)).astype(np.float32)
    want = np.fft.ifft2(np.fft.fft2(img) * np.sinc(np.fft.fftfreq(30))[:, None] * np.sinc(np.fft.fftfreq(41))).real
    np.testing.assert_allclose(footprint_filter(img), want, atol=1e-5)
    assert footprint_filter(img).sum() == pytest.approx(float(img.sum()), abs=1e-3)
    with pytest.raises(ValueError, match="2-D image"):
        footprint_filter(np.zeros(4))


def test_fvr_render_antialias_is_recorded(tmp_path, capsys) -> None:
    path = tmp_path / "slab.npy"
    data = np.zeros((24, 24, 6), np.float32)
    data[4:20, 4:20, 2:4] = 100.0
    np.save(path, data)
    for flag, want in (([], False), (["--antialias"], True)):
        out = tmp_path / f"o{int(want)}.npy"
        assert (
            main(
                [
                    str(path),
                    "-o",
                    str(out),
                    "--spacing",
                    "1",
                    "1",
                    "1",
                    "--tau",
                    "50",
                    "--size",
                    "32",
                    "--terms",
                    "2",
                    *flag,
                ]
            )
            == 0
        )
        assert json.loads((tmp_path / f"o{int(want)}.npy.json").read_text())["antialias"] is want


def sparse_phantom(n: int = 64) -> Volume:
    """A water ball (40 HU) in air holding six single bright voxels (3000 HU), a 4-voxel rod (2500 HU) and a
    2 x 1 x 2 blob (2800 HU): a threshold at 2000 HU keeps only them (like the head's fillings at 2900 HU)."""
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32) - (n - 1) / 2
    data = np.where(x**2 + y**2 + z**2 < (0.4 * n) ** 2, 40.0, -1000.0).astype(np.float32)
    rng = np.random.default_rng(3)
    for _ in range(6):
        i, j, k = rng.integers(n // 4, 3 * n // 4, 3)
        data[i, j, k] = 3000.0
    data[20, 30:34, 40] = 2500.0
    data[40:42, 20, 25:27] = 2800.0
    return Volume(data, spacing=(1.0, 1.0, 1.0))


@pytest.mark.parametrize("view", ["anterior", "left"])
def test_a_sparse_threshold_shows_no_more_ringing_than_the_footprint_average(view) -> None:
    """Issue 14: a threshold keeping a few dots, under pixels 3 voxels wide (the head at 2900 HU in the viewer's
    default view). The untapered footprint filter left a cross of ringing around each dot, 2.5x the footprint
    average's own; the shown image now has no more than it (measured 0.014/0.016 vs 0.033/0.037 energy, peaks
    0.003/0.006 vs 0.011/0.019), and the DC is kept."""
    vol = sparse_phantom()
    r = FourierRenderer(vol, n_spectra=3, image_size=36)
    tf = TransferFunction.threshold(2000.0)
    r.refine(tf)
    assert 0 < r.kept_fraction(tf) < 1e-3
    plain = r.render(named_view(view), tf)
    shown = r.render(named_view(view), tf, antialias=True)
    assert r.voxels_per_pixel(plain.geometry) > 3
    cls = classified(vol, tf, r.floor)
    refs = (footprint_projection(vol, plain.geometry, cls), exact_projection(vol, plain.geometry, cls, 4))
    energy, peak = ringing(shown.image, refs[1])  # where the trilinear footprint average (>= 0, compact) is empty
    own_energy, own_peak = ringing(refs[0], refs[1])
    old_energy, old_peak = ringing(np.maximum(footprint_filter(plain.image), 0.0), refs[1])
    assert energy <= min(own_energy, 0.02) and peak <= min(own_peak, 0.008)
    assert old_energy > 2 * own_energy  # the case rang before (measured 0.080/0.084)
    assert shown.image.min() >= 0 and shown.image.sum() >= 0.999 * float(plain.image.sum())


def test_pixels_as_fine_as_the_data_and_smooth_images_are_not_tapered() -> None:
    """The taper only where it removes ringing: a dot on pixels of the voxel size, and a smooth image on coarse
    pixels, go through the footprint filter alone (as before)."""
    dot = np.zeros((64, 64), np.float32)
    dot[30, 33] = 1.0
    np.testing.assert_allclose(suppress_ringing(dot, 1.0), np.maximum(footprint_filter(dot), 0), atol=1e-6)
    y, x = np.mgrid[:64, :64] - 31.5
    smooth = np.exp(-(x**2 + y**2) / (2 * 6.0**2)).astype(np.float32)
    assert edge_power(np.fft.rfft2(smooth), smooth.shape) < 1e-6
    np.testing.assert_allclose(suppress_ringing(smooth, 3.0), np.maximum(footprint_filter(smooth), 0), atol=1e-6)
    # a dot on coarse pixels: the full taper, which keeps the sum (before the clip, which only adds)
    assert ringing_sigma(edge_power(np.fft.rfft2(dot), dot.shape), 3.0) == RINGING_SIGMA
    assert suppress_ringing(dot, 3.0).sum() == pytest.approx(1.0, rel=0.05)
    assert suppress_ringing(dot, 3.0).max() < footprint_filter(dot).max()
