"""The compiled Hencky kernel (mpmx.compiled) gives the numpy path's residual, tangent and trial
state (same formulas, another order of operations)."""
import numpy as np
import pytest

from mpmx import compiled
from mpmx.contact import bvh
from mpmx.fem import to_scipy
from mpmx.log import RunLog
from mpmx.simulation import setup_step

pytestmark = pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not installed")


def test_eigh3_matches_numpy():
    rng = np.random.default_rng(0)
    w, Q = np.empty(3), np.empty((3, 3))
    for A in [np.diag([2.0, 2.0, 5.0]), np.eye(3), np.diag([1.0, 3.0, 2.0])] + \
             [(lambda B: B + B.T)(rng.normal(size=(3, 3))) for _ in range(200)]:
        compiled.eigh3(A, w, Q)
        assert np.allclose(np.sort(w), np.linalg.eigvalsh(A), rtol=1e-13, atol=1e-13)
        assert np.allclose(Q @ np.diag(w) @ Q.T, A, atol=1e-13)
        assert np.allclose(Q.T @ Q, np.eye(3), atol=1e-13)
        # started from another orthonormal basis (a random one, or the eigenvectors of a nearby
        # matrix: the kernel's warm start), the same eigenpairs
        for start in (np.linalg.qr(rng.normal(size=(3, 3)))[0], np.linalg.eigh(A + 1e-3 * np.diag([1, 2, 3]))[1]):
            w2, Q2 = np.empty(3), start.copy()
            compiled.eigh3_from(A, w2, Q2)
            assert np.allclose(np.sort(w2), np.linalg.eigvalsh(A), rtol=1e-13, atol=1e-13)
            assert np.allclose(Q2 @ np.diag(w2) @ Q2.T, A, atol=1e-13)
            assert np.allclose(Q2.T @ Q2, np.eye(3), atol=1e-13)


def test_compiled_kernel_equals_numpy_path(tmp_path, monkeypatch):
    from test_tangent import straddling_model

    model = straddling_model(tmp_path)  # straddling GIMPs, cut cells, pre-deformed, contact
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    assert system.compiled
    rng = np.random.default_rng(2)
    du = 1e-3 * rng.normal(size=system.num_dofs)
    r1, fi1, _, K1, t1, _ = system.evaluate(du)
    monkeypatch.setenv("MPMX_COMPILED", "0")
    assert not system.compiled
    r2, fi2, _, K2, t2, _ = system.evaluate(du)
    assert np.linalg.norm(fi1 - fi2) <= 1e-12 * np.linalg.norm(fi2)
    K1, K2 = to_scipy(K1), to_scipy(K2)
    assert abs(K1 - K2).max() <= 1e-11 * abs(K2).max()
    # the kernel builds the upper blocks of each element matrix and mirrors them: Hencky
    # hyperelasticity (with the geometric term) gives a symmetric tangent
    assert abs(K2 - K2.T).max() <= 1e-14 * abs(K2).max()
    for name in ("F", "J", "be", "sigma"):
        a, b = getattr(t1, name), getattr(t2, name)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max()), name


def test_closest_on_triangles_matches_trimesh():
    import trimesh

    from mpmx.contact.features import closest_on_triangle_numpy

    rng = np.random.default_rng(4)
    mesh = trimesh.creation.icosphere(subdivisions=1)  # 80 faces, and a box for flat ties
    for m in (mesh, trimesh.creation.box(extents=(1.0, 2.0, 0.5))):
        tris = m.triangles.view(np.ndarray)
        pts = rng.normal(size=(500, 3)) * 1.5
        closest, tri = np.empty_like(pts), np.zeros(len(pts), dtype=np.int64)
        feature = np.zeros(len(pts), dtype=np.int64)
        bvh.closest_on_triangles(pts, tris, closest, tri, feature)
        ref, dist, _ = trimesh.proximity.closest_point(m, pts)
        assert np.allclose(np.linalg.norm(closest - pts, axis=1), dist, atol=1e-12)
        assert np.allclose(closest, ref, atol=1e-9)
        # the numpy twin of the per-triangle routine, on the triangle the kernel chose
        twin, code = closest_on_triangle_numpy(pts, tris[tri])
        assert np.array_equal(code, feature) and np.allclose(twin, closest, rtol=0, atol=1e-15)
        assert len(np.unique(feature)) == 7  # faces, edges and vertices all met


def test_closest_feature_matches_numpy_twin():
    """Every point against every triangle (ties and degenerate-free random triangles): the same
    closest point and feature code from the kernel and from its numpy twin."""
    from mpmx.contact.features import closest_on_triangle_numpy

    rng = np.random.default_rng(12)
    n = 20000
    tris = rng.normal(size=(n, 3, 3))
    pts = 2.0 * rng.normal(size=(n, 3))
    pts[:300] = tris[:300, 0]  # on a vertex
    pts[300:600] = 0.5 * (tris[300:600, 1] + tris[300:600, 2])  # on an edge
    closest, feature = np.empty_like(pts), np.empty(n, dtype=np.int64)
    bvh.closest_feature(pts, tris, closest, feature)
    twin, code = closest_on_triangle_numpy(pts, tris)
    assert np.array_equal(feature, code)
    assert np.abs(closest - twin).max() <= 1e-14
    assert np.all(np.bincount(feature, minlength=7) > 100)
    assert np.all(feature[:300] == 1) and np.allclose(closest[:300], pts[:300], atol=1e-15)


def test_closest_feature_of_degenerate_triangles():
    """Triangles with a repeated vertex (each position), collinear or a single point: no
    division by zero, a point of the triangle at the segment's distance, the numpy twin's
    answer."""
    from mpmx.contact.features import closest_on_triangle_numpy

    rng = np.random.default_rng(14)
    n = 6000
    tris = rng.normal(size=(n, 3, 3))
    for k, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):  # a zero-length edge
        tris[k * 1000:(k + 1) * 1000, j] = tris[k * 1000:(k + 1) * 1000, i]
    tris[3000:5000, 2] = 0.3 * tris[3000:5000, 0] + 0.7 * tris[3000:5000, 1]  # collinear
    tris[4000:5000, 2] = 1.7 * tris[4000:5000, 0] - 0.7 * tris[4000:5000, 1]  # beyond a vertex
    tris[5000:] = tris[5000:, :1]  # a point
    pts = 2.0 * rng.normal(size=(n, 3))
    closest, feature = np.empty_like(pts), np.empty(n, dtype=np.int64)
    bvh.closest_feature(pts, tris, closest, feature)
    twin, code = closest_on_triangle_numpy(pts, tris)
    assert np.all(np.isfinite(closest)) and np.array_equal(feature, code) and np.abs(closest - twin).max() <= 1e-14
    # the distance to the segment of the two (or one) distinct points farthest apart
    d = np.linalg.norm(tris[:, [0, 1, 2]] - tris[:, [1, 2, 0]], axis=2)
    k = np.argmax(d, axis=1)
    a, b = tris[np.arange(n), k], tris[np.arange(n), (k + 1) % 3]
    t = np.clip(np.einsum("ni,ni->n", pts - a, b - a) / np.maximum(np.einsum("ni,ni->n", b - a, b - a), 1e-300), 0, 1)
    seg = np.linalg.norm(pts - (a + t[:, None] * (b - a)), axis=1)
    dist = np.linalg.norm(pts - closest, axis=1)
    assert np.all(dist >= seg - 1e-12)  # a point of the triangle
    assert np.mean(np.abs(dist - seg) < 1e-12) > 0.99  # and, but for rounding, the closest


def test_stretch_diagonal_matches_numpy():
    rng = np.random.default_rng(5)
    F = np.eye(3) + 0.3 * rng.normal(size=(300, 3, 3))
    F[0] = np.diag([1.2, 1.2, 0.9])  # repeated stretches
    out = np.empty((300, 3))
    compiled.stretch_diagonal(F, out)
    w, Q = np.linalg.eigh(np.einsum("pki,pkj->pij", F, F))
    ref = np.einsum("pia,pa,pia->pi", Q, np.sqrt(w), Q)
    assert np.allclose(out, ref, rtol=1e-12, atol=1e-13)


def test_corners_in_box_matches_numpy():
    from mpmx.contact.corners import corners_in_box
    from mpmx.points import box_corners

    rng = np.random.default_rng(6)
    x, l = rng.random((1000, 3)), 0.05 * rng.random((1000, 3))
    lo, hi = np.array([0.2, 0.1, 0.5]), np.array([0.7, 0.9, 1.0])
    out = np.empty(8000, dtype=np.int64)
    C = box_corners(x, l)
    n = corners_in_box(C, lo, hi, out)
    flat = C.reshape(-1, 3)
    ref = np.flatnonzero(np.all((flat >= lo) & (flat <= hi), axis=1))
    assert 100 < n < 8000 and np.array_equal(out[:n], ref)


def test_located_basis_equals_pieces_path(tmp_path, monkeypatch):
    """The compiled stage 1 (basis straight from the domains) against split_gimps + gimp_basis."""
    from mpmx.gimp import count_isolated, locate_gimps
    from test_tangent import straddling_model

    model = straddling_model(tmp_path)
    st, grid = model.state, model.grid
    st.l = st.l * np.array([1.7, 1.0, 2.3])  # stencils over 2 and 3 cells too
    fast = locate_gimps(grid, st.x, st.l, st.v)
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    slow = locate_gimps(grid, st.x, st.l, st.v)
    assert len(fast.basis.groups) == len(slow.basis.groups) >= 3
    for a, b in zip(fast.basis.groups, slow.basis.groups):
        assert a.shape == b.shape and np.array_equal(a.gimps, b.gimps) and np.array_equal(a.nodes, b.nodes)
        assert np.allclose(a.S, b.S, rtol=0, atol=1e-15) and np.allclose(a.gradS, b.gradS, rtol=0, atol=1e-15 / grid.h)
    assert np.allclose(fast.cell_volume, slow.cell_volume, rtol=1e-14, atol=0)
    assert np.array_equal(fast.cell_gimps, slow.cell_gimps) and np.array_equal(fast.clipped, slow.clipped)
    assert np.array_equal(fast.first, slow.first) and np.array_equal(fast.counts, slow.counts)
    per_cell = fast.cell_gimps.copy()
    per_cell[per_cell > 0] = 1  # pretend every cell holds one GIMP: all are isolated
    n_fast = count_isolated(grid, fast, per_cell)
    monkeypatch.setattr(compiled, "AVAILABLE", True)
    assert n_fast == count_isolated(grid, slow, per_cell) == st.size
    assert count_isolated(grid, fast, fast.cell_gimps) == 0


def test_contact_blocks_equal_numpy(tmp_path, monkeypatch):
    from test_tangent import straddling_model

    model = straddling_model(tmp_path)
    system = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system
    du = 1e-3 * np.random.default_rng(8).normal(size=system.num_dofs)
    contact = system.evaluate(du)[5]
    assert contact.active.sum() > 20
    fast = system._contact_data(contact)
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    slow = system._contact_data(contact)
    assert np.allclose(fast, slow, rtol=1e-13, atol=1e-13 * np.abs(slow).max())


def test_pattern_equals_numpy(tmp_path, monkeypatch):
    """The compiled matrix pattern (marks, touched nodes, block CSR with sorted columns, its
    scalar AIJ form, value positions) is the numpy one, entry for entry."""
    from test_tangent import straddling_model

    model = straddling_model(tmp_path)
    system = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system
    names = ("indptr", "indices", "posmap", "local_block", "aij_indptr", "aij_indices", "node_stride")
    fast = [getattr(system, n).copy() for n in names]
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    system._build_pattern()
    slow = [getattr(system, n) for n in names]
    assert system.nnzb > 1000
    assert all(np.array_equal(a, b) for a, b in zip(fast, slow))


def test_whole_step_equals_numpy_paths(tmp_path, monkeypatch):
    """Every compiled stage of a step (basis, pattern, ghost faces, Hencky kernel, contact) at
    once against the numpy paths: the same residual and tangent, with cut cells (ghost penalty
    on), straddling GIMPs and contact."""
    from test_tangent import straddling_model

    model = straddling_model(tmp_path)
    fast = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system
    assert fast.ghost_faces is not None and fast.compiled
    du = 1e-3 * np.random.default_rng(11).normal(size=fast.num_dofs)
    r1, _, _, K1, _, _ = fast.evaluate(du)
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    slow = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system
    assert slow.ghost_faces is not None and not slow.compiled
    r2, _, _, K2, _, _ = slow.evaluate(du)
    assert np.linalg.norm(r1 - r2) <= 1e-12 * np.linalg.norm(r2)
    K1, K2 = to_scipy(K1), to_scipy(K2)
    assert abs(K1 - K2).max() <= 1e-11 * abs(K2).max()


def test_broad_phase_corner_data_equals_numpy(tmp_path, monkeypatch):
    """The compiled corner positions, cells, nodes and Q1 basis of the broad phase."""
    from mpmx.simulation import contact_search
    from test_tangent import straddling_model

    model = straddling_model(tmp_path)
    fast = contact_search(model, 1.0, 1.0)
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    slow = contact_search(model, 1.0, 1.0)
    assert fast.size == slow.size > 20
    for name in ("owner", "key", "cell", "nodes"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name
    assert np.allclose(fast.X, slow.X, rtol=0, atol=1e-15) and np.allclose(fast.N, slow.N, rtol=0, atol=1e-14)


def _plain_runs(groups):
    from mpmx.kernel_runs import KernelRun

    return [KernelRun.alone(g) for g in groups]


def test_kernel_runs_guests_sit_in_their_hosts_stencil(tmp_path):
    """Every GIMP is done exactly once, and a guest's stencil nodes are the node range
    [lo, lo + s_g) of the run it joins (both placements, at its own cell and the cell below)."""
    from mpmx.kernel_runs import kernel_runs
    from test_tangent import straddling_model

    system = setup_step(straddling_model(tmp_path), 1.0, 1.0, RunLog(quiet=True)).system
    runs = kernel_runs(system.basis.groups, system.grid)
    seen = np.concatenate([np.where(r.order >= 0, r.group.gimps[np.maximum(r.order, 0)],
                                    r.guest.gimps[np.maximum(-1 - r.order, 0)]) for r in runs])
    assert np.array_equal(np.sort(seen), np.arange(system.state.size))
    lows = set()
    for r in runs:
        guests = -1 - r.order[r.order < 0]
        if not guests.size:
            continue
        g, h = r.guest, r.group
        assert h.shape == (g.shape[0], g.shape[1], g.shape[2] + 1)
        s_g = g.offsets.shape[0]
        for p in guests:
            lo = r.guest_lo[p]
            host_nodes = r.guest_anchor[p] + h.node_shift[lo:lo + s_g]
            assert np.array_equal(host_nodes, g.nodes[p])
            assert r.guest_anchor[p] in h.anchor_node
            lows.add(bool(lo))
        # a run's GIMPs (its own, then its guests) are contiguous in the order
        anchors = np.where(r.order >= 0, h.anchor_node[np.maximum(r.order, 0)],
                           r.guest_anchor[np.maximum(-1 - r.order, 0)])
        assert 1 + np.count_nonzero(np.diff(anchors)) == np.unique(anchors).size
    assert lows == {False, True}


def test_guests_give_the_same_r_and_K(tmp_path):
    """Summing guests into their hosts' runs changes nothing: r and K equal those of every group
    on its own, also when some guests find no run (half the host runs taken out of reach)."""
    from dataclasses import replace

    from mpmx.kernel_runs import kernel_runs
    from test_tangent import straddling_model

    system = setup_step(straddling_model(tmp_path), 1.0, 1.0, RunLog(quiet=True)).system
    assert system.compiled
    du = 1e-3 * np.random.default_rng(5).normal(size=system.num_dofs)
    results = []
    groups = system.basis.groups
    host = next(g for g in groups if g.shape == (1, 1, 2))
    runs_of = np.unique(host.anchor_node)
    keep = np.isin(host.anchor_node, runs_of[::2])

    def part(g, k):
        return replace(g, gimps=g.gimps[k], anchor=g.anchor[k], anchor_node=g.anchor_node[k],
                       S=g.S[k], gradS=g.gradS[k])

    split = [part(host, keep) if g is host else g for g in groups]
    partial = kernel_runs(split, system.grid) + _plain_runs([part(host, ~keep)])
    assert any(r.group.shape == (1, 1, 1) and not np.any(r.order < 0) for r in partial)  # left alone
    for runs in (_plain_runs(groups), kernel_runs(groups, system.grid), partial):
        system.__dict__["kernel_runs"] = runs
        r, _, _, K, _, _ = system.evaluate(du)
        results.append((r, to_scipy(K)))
    (r0, K0), *others = results
    for r, K in others:
        assert np.linalg.norm(r - r0) <= 1e-13 * np.linalg.norm(r0)
        assert abs(K - K0).max() <= 1e-12 * abs(K0).max()


def test_visit_key_orders_every_cell_once_in_tile_columns():
    """The assembly's visiting order: a bijection on the cells (also for grids that are not a
    multiple of the tile), each xy tile column swept bottom to top before the next."""
    from mpmx.grid import TILE, StructuredGrid

    grid = StructuredGrid(origin=np.zeros(3), h=0.1, n=np.array([10, 13, 5]))
    ijk = grid.cell_ijk(np.arange(grid.num_cells))
    key = grid.visit_key(ijk)
    assert np.unique(key).size == grid.num_cells
    seq = ijk[np.argsort(key)]
    tile = (seq[:, 1] // TILE) * 1000 + seq[:, 0] // TILE
    assert np.all(np.diff(tile) >= 0)  # one tile column after the other
    same = np.diff(tile) == 0
    assert np.all(np.diff(seq[:, 2])[same] >= 0)  # bottom to top within a column
