"""Ringing suppression: a Gaussian taper of the image spectrum (fvr_core.antialias), checked on its definition
and on the case that needs it: a slab thinner than a pixel, whose band-limited image rings negative."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fvr_core import FourierRenderer, TransferFunction, Volume, antialias, named_view
from fvr_core.cli import main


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
    r = FourierRenderer(Volume(data, spacing=(1.0, 1.0, 1.0)), n_spectra=3, image_size=36)
    tf = TransferFunction.threshold(500.0)
    r.refine(tf)
    plain = r.render(named_view("anterior"), tf)
    smooth = r.render(named_view("anterior"), tf, antialias=True)
    assert not plain.antialiased and smooth.antialiased
    np.testing.assert_allclose(smooth.image, antialias(plain.image), atol=1e-4 * plain.image.max())
    # the band-limited image of a structure thinner than a pixel rings to -29 % of its peak; the taper's own
    # side lobe for such a structure is -5.6 % (module docstring)
    assert plain.image.min() < -0.2 * plain.image.max()
    assert smooth.image.min() > -0.056 * smooth.image.max()
    assert smooth.image.sum() == pytest.approx(float(plain.image.sum()), rel=1e-4)  # nothing lost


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
