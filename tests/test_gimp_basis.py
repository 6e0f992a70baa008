"""The piece-wise Q1 quadrature reproduces the analytic GIMP basis (Bardenhagen & Kober 2004)."""
import numpy as np
import pytest

from mpmx.gimp import (cell_fill_fraction, cell_gimp_pairs, gimp_basis, gimps_per_cell,
                       isolated_gimps, split_gimps)
from mpmx.grid import StructuredGrid


def gimp_1d(d, h, lp):
    """Analytic 1D GIMP function and derivative for distance d = x_p - x_v (lp <= h/2)."""
    a = np.abs(d)
    s = np.sign(d)
    S = np.where(a < lp, 1 - (d**2 + lp**2) / (2 * h * lp),
        np.where(a <= h - lp, 1 - a / h,
        np.where(a < h + lp, (h + lp - a) ** 2 / (4 * h * lp), 0.0)))
    dS = np.where(a < lp, -d / (h * lp),
         np.where(a <= h - lp, -s / h,
         np.where(a < h + lp, -s * (h + lp - a) / (2 * h * lp), 0.0)))
    return S, dS


def analytic(grid, x, l, nodes):
    """Tensor-product analytic GIMP basis (N, ns) and gradient (N, ns, 3) at stencil nodes."""
    xv = grid.node_coordinates()[nodes]  # (N, ns, 3)
    d = x[:, None, :] - xv
    S1, dS1 = gimp_1d(d, grid.h, l[:, None, :])
    S = S1.prod(axis=2)
    grad = np.stack([dS1[..., 0] * S1[..., 1] * S1[..., 2],
                     S1[..., 0] * dS1[..., 1] * S1[..., 2],
                     S1[..., 0] * S1[..., 1] * dS1[..., 2]], axis=-1)
    return S, grad


@pytest.mark.parametrize("origin", [(0.0, 0.0, 0.0), (-1.3, 0.7, 2.25)])
def test_gimp_basis_matches_analytic_and_partition_of_unity(origin):
    rng = np.random.default_rng(1)
    h = 0.4
    grid = StructuredGrid.from_extent(origin, (2.0, 1.6, 1.2), h)
    n = 400
    l = rng.uniform(0.02, 0.5 * h, size=(n, 3))
    # keep every domain inside the grid; some touch the boundary exactly
    lo, hi = grid.origin + l, grid.upper - l
    x = rng.uniform(lo, hi)
    x[:20, 0] = lo[:20, 0]            # touching the -x boundary
    x[20:40, 2] = hi[20:40, 2]        # touching the +z boundary
    x[40:80] = grid.origin + h * np.rint((x[40:80] - grid.origin) / h)  # centred on nodes/faces
    x[40:80] = np.clip(x[40:80], lo[40:80], hi[40:80])
    v = rng.uniform(0.5, 2.0, size=n) * (8 * l.prod(axis=1))
    pieces = split_gimps(grid, x, l, v)
    assert not pieces.clipped.any()
    assert np.allclose(pieces.volume.sum(axis=(1, 2, 3)), v, rtol=1e-13)
    basis = gimp_basis(grid, pieces, v)
    assert len(basis.groups) > 1  # GIMPs inside one cell and straddling faces/edges/corners
    for g in basis.groups:
        assert np.allclose(g.S.sum(axis=1), 1.0, atol=1e-13)
        assert np.allclose(g.gradS.sum(axis=1), 0.0, atol=1e-12 / h)
        assert len(np.unique(g.nodes[0])) == g.nodes.shape[1]  # no node twice in a stencil
        S_ref, grad_ref = analytic(grid, x[g.gimps], l[g.gimps], g.nodes)
        assert np.max(np.abs(g.S - S_ref)) < 1e-12
        assert np.max(np.abs(g.gradS - grad_ref)) < 1e-12 / h
        # the analytic basis has no support outside the stencil: it really is complete
        assert np.allclose(S_ref.sum(axis=1), 1.0, atol=1e-12)


def test_gimp_at_cell_faces_spans_eight_cells():
    grid = StructuredGrid.from_extent((0, 0, 0), (0.8, 0.8, 0.8), 0.4)
    x = np.array([[0.4, 0.4, 0.4]])  # centred on the middle node
    l = np.full((1, 3), 0.1)
    v = np.array([0.008])
    pieces = split_gimps(grid, x, l, v)
    _, cells, xi, vol = pieces.flat()
    assert len(vol) == 8 and np.allclose(vol, 0.001)
    assert len(np.unique(grid.cell_id(cells))) == 8
    (g,) = gimp_basis(grid, pieces, v).groups
    assert g.shape == (2, 2, 2) and g.nodes.shape == (1, 27)
    mid = grid.node_id(np.array([1, 1, 1]))
    assert g.S[0, g.nodes[0] == mid][0] == pytest.approx((1 - (0.01) / (2 * 0.4 * 0.1)) ** 3)


def test_clipping_outside_grid_keeps_partition_of_unity():
    grid = StructuredGrid.from_extent((0, 0, 0), (0.8, 0.8, 0.8), 0.4)
    x = np.array([[0.05, 0.4, 0.7]])
    l = np.full((1, 3), 0.1)
    v = np.array([0.008])
    pieces = split_gimps(grid, x, l, v)
    assert pieces.clipped[0]
    assert pieces.volume.sum() == pytest.approx(0.008)
    (g,) = gimp_basis(grid, pieces, v).groups
    assert g.S.sum() == pytest.approx(1.0)
    assert np.allclose(g.gradS.sum(axis=1), 0.0, atol=1e-12)


def test_fill_fraction_and_isolated_points():
    grid = StructuredGrid.from_extent((0, 0, 0), (1.2, 0.4, 0.4), 0.4)
    x = np.array([[0.1, 0.1, 0.1], [0.3, 0.1, 0.1], [1.0, 0.2, 0.2]])
    l = np.full((3, 3), 0.1)
    v = np.full(3, 0.008)
    pieces = split_gimps(grid, x, l, v)
    fill = cell_fill_fraction(grid, pieces)
    assert np.allclose(fill, [0.25, 0.0, 0.125])
    pairs = cell_gimp_pairs(grid, pieces)
    assert gimps_per_cell(grid, pairs).tolist() == [2, 0, 1]
    assert isolated_gimps(3, pairs, gimps_per_cell(grid, pairs)).tolist() == [False, False, True]
