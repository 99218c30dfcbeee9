"""Transfer functions, view rotations and value bases."""

from __future__ import annotations

import numpy as np
import pytest

from fvr_core import FourierBasis, SVDBasis, TransferFunction, ValueGrid, named_view, paper_bound, view_from_angles
from fvr_core.basis import histogram, make_basis
from fvr_core.views import (
    axis_angle_quaternion,
    check_rotation,
    matrix_to_quaternion,
    quaternion_multiply,
    quaternion_to_matrix,
)


def test_transfer_weights():
    v = np.array([-10.0, 0.0, 5.0, 10.0, 20.0])
    assert TransferFunction.threshold(5.0).weight(v).tolist() == [0, 0, 1, 1, 1]
    assert TransferFunction("below", 5.0).weight(v).tolist() == [1, 1, 0, 0, 0]
    assert TransferFunction("window", 0.0, 10.0).weight(v).tolist() == [0, 1, 1, 1, 0]
    soft = TransferFunction.threshold(5.0, soft=10.0).weight(np.array([0.0, 5.0, 10.0]))
    assert soft == pytest.approx([0.0, 0.5, 1.0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(mode="sideways"), "mode"),
        (dict(lo=float("nan")), "finite"),
        (dict(mode="window", lo=1.0), "high edge"),
        (dict(mode="window", lo=5.0, hi=1.0), "reversed"),
        (dict(soft=-1.0), "soft"),
    ],
)
def test_transfer_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TransferFunction(**kwargs)


def test_paper_bound_matches_quoted_figures():
    assert [round(100 * paper_bound(t), 1) for t in (4, 6, 8, 12)] == [13.5, 9.3, 7.1, 4.9]


def test_named_views_are_patient_directions():
    a = named_view("anterior")
    assert np.allclose(a[:, 2], [0, 1, 0])  # looking towards posterior
    assert np.allclose(a[:, 1], [0, 0, -1])  # head up
    assert np.allclose(a[:, 0], [1, 0, 0])  # patient's left on the image's right
    for name in ("anterior", "posterior", "left", "right", "superior", "inferior"):
        r = named_view(name)
        assert np.allclose(r.T @ r, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(view_from_angles(90, 0), named_view("left"))
    assert np.allclose(view_from_angles(180, 0), named_view("posterior"))
    with pytest.raises(ValueError, match="unknown view"):
        named_view("front")
    with pytest.raises(ValueError, match="reflection"):
        check_rotation(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="NaN or infinite"):
        check_rotation(np.where(np.eye(3) > 0, np.nan, 0.0))
    with pytest.raises(ValueError, match="3x3 matrix, got shape"):
        check_rotation(np.eye(2))


def test_quaternions_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        assert np.allclose(matrix_to_quaternion(quaternion_to_matrix(q)), q, atol=1e-9)
    qa = axis_angle_quaternion([0, 0, 1], 0.3)
    qb = axis_angle_quaternion([0, 0, 1], 0.5)
    assert np.allclose(
        quaternion_to_matrix(quaternion_multiply(qa, qb)), quaternion_to_matrix(axis_angle_quaternion([0, 0, 1], 0.8))
    )


def test_integer_grid_is_exact_and_histogram_counts():
    d = np.arange(-5, 20, dtype=np.int16).reshape(5, 5, 1).repeat(2, axis=2)
    g = ValueGrid.for_data(d)
    assert g.step == 1.0 and g.start == -5
    h = histogram(d, g)
    assert h.sum() == pytest.approx(d.size) and np.allclose(h[:25], 2)


@pytest.mark.parametrize("name", ["svd", "fourier"])
def test_bases_reproduce_a_constant_weight_and_approximate_steps(name):
    rng = np.random.default_rng(2)
    d = (rng.random((20, 20, 20)) * 1000).astype(np.int16)
    b = make_basis(name, d, 0.0, 9)
    assert b.n_spectra == 9
    assert np.imag(b.functions[:, b.free_slot]).max() == 0  # the refinement slot is free
    one = b.effective_weight(b.coefficients(TransferFunction("above", -1.0)))
    x = np.maximum(b.grid.values, 0.0)  # what matters is the classified value x * w_t
    assert np.abs(x * (one - 1.0)).max() < 0.02 * x.max()
    tf = TransferFunction.threshold(500.0)
    wt = b.effective_weight(b.coefficients(tf))
    w = tf.weight(b.grid.values)
    far = np.abs(b.grid.values - 500) > 150
    assert np.abs(wt - w)[far].max() < 0.15


def test_svd_beats_fourier_in_the_volume_metric_on_skewed_histograms():
    rng = np.random.default_rng(3)
    d = np.concatenate([rng.normal(40, 20, 6000), rng.normal(1200, 200, 2000)]).astype(np.int16).reshape(20, 20, 20)
    g = ValueGrid.for_data(d)
    h = histogram(d, g)
    x = np.maximum(g.values + 1024, 0)
    errs = {}
    for basis in (SVDBasis(g, -1024, h, 9), FourierBasis(g, -1024, 8)):
        tf = TransferFunction.threshold(700.0)
        wt = basis.effective_weight(basis.coefficients(tf))
        w = tf.weight(g.values)
        errs[basis.name] = np.sqrt((h * x**2 * (w - wt) ** 2).sum() / (h * x**2 * w**2).sum())
    assert errs["svd"] < errs["fourier"]


def test_otsu_threshold_keeps_exactly_the_upper_class():
    """Two value groups: 'value >= tau' must keep the upper group and nothing of the lower one (tau was the top
    node of the lower group, which 'keep at or above' then kept too)."""
    from fvr_core.transfer import otsu_threshold

    values = np.arange(10.0)
    counts = np.array([0, 50, 60, 40, 0, 0, 0, 5, 8, 4], float)
    tau = otsu_threshold(values, counts)
    assert 3.0 < tau <= 7.0  # was 3.0, the top of the lower group


def test_one_bin_rule_for_the_grid_the_counts_and_the_edge_search():
    """ValueGrid.bin, the compiled voxel counts and bins of values on, just off and far off the grid agree
    (issue 16: four bin rules had drifted apart, one overflowing for values far off the grid)."""
    from fvr_core import _kernels
    from fvr_core.basis import ValueGrid

    grid = ValueGrid(-1024.0, 0.7, 600)
    nodes = grid.start + grid.step * np.arange(grid.n)
    values = np.concatenate(
        [nodes, np.nextafter(nodes, -np.inf), np.nextafter(nodes, np.inf), [-1e300, 1e300, 1e20, -2000.0, 5000.0]]
    )
    data = values.reshape(1, 1, -1)
    counts = np.zeros(grid.n, np.int64)
    _kernels.count_bins(data, grid.start, 1.0 / grid.step, -np.inf, counts)
    bins = grid.bin(values)
    np.testing.assert_array_equal(counts, np.bincount(bins, minlength=grid.n))
    assert [grid.bin(float(v)) for v in values] == list(bins)
    assert bins.min() == 0 and bins.max() == grid.n - 1 and grid.bin(1e300) == grid.n - 1


@pytest.mark.parametrize("t, k", [(40, 9), (300, 9), (600, 17), (300, 299)])
def test_leading_eigenpairs_match_the_full_solver(t, k):
    """Both routes of the basis's eigensolver (NumPy's full one for small matrices, ARPACK for the large ones
    that must not hold the GIL) give the k largest eigenpairs of a Gram matrix like the basis's, which has a
    fast-decaying spectrum and a rank below its size."""
    from fvr_core.basis import _leading_eigenpairs

    rng = np.random.default_rng(t + k)
    rank = min(t, 120)
    mat = rng.standard_normal((t, rank)) * np.exp(-0.15 * np.arange(rank))[None, :]
    gram = mat @ mat.T
    w_all, u_all = np.linalg.eigh(gram)
    w, u = _leading_eigenpairs(gram, k)
    order = np.argsort(w)
    np.testing.assert_allclose(w[order], w_all[-k:], rtol=0, atol=1e-10 * w_all[-1])
    # the same invariant subspace: the leading well-separated vectors agree up to their sign
    top = min(k, 8)
    dots = np.abs(np.sum(u[:, order][:, -top:] * u_all[:, -top:], axis=0))
    np.testing.assert_allclose(dots, 1.0, atol=1e-8)
