"""Ringing suppression (fvr_core.antialias): the Gaussian taper and the pixel-footprint filter, checked on their
definitions and on the case that needs them: a slab thinner than a pixel, whose band-limited image rings
negative."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, antialias, named_view
from fvr_core.antialias import footprint_filter
from fvr_core.cli import main
from fvr_core.reference import classified, exact_projection, footprint_projection, relative_error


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
    # View > Suppress ringing: the pixel-footprint filter, then nothing below 0
    np.testing.assert_allclose(
        smooth.image, np.maximum(footprint_filter(plain.image), 0.0), atol=1e-4 * plain.image.max()
    )
    # the band-limited image of a structure thinner than a pixel rings to -29 % of its peak
    assert plain.image.min() < -0.2 * plain.image.max()
    assert smooth.image.min() >= 0.0
    assert smooth.image.sum() >= 0.999 * float(plain.image.sum())  # nothing lost (the filter keeps the sum)
    # nearer the projection averaged over each pixel (both models of the voxels) than the plain image
    cls = classified(vol, tf, r.floor)
    for ref in (footprint_projection(vol, plain.geometry, cls), exact_projection(vol, plain.geometry, cls, 4)):
        assert relative_error(smooth.image, ref) < 0.8 * relative_error(plain.image, ref)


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
