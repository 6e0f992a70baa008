"""The octree Newton system (mpmx/octree_system.py): the reduced GIMP basis across hanging faces
(patch test, partition of unity), a uniform stress in equilibrium at every free interior node,
the ghost penalty on 2:1 faces, and the assembled tangent against a finite difference of the
residual with contact, straddling GIMPs and hanging nodes; the compiled kernel against numpy."""
import numpy as np
import pytest
import trimesh
from mpi4py import MPI

from mpmx.contact.penalty import broad_phase
from mpmx.contact.rigid import RigidBody
from mpmx.fem.linear import to_scipy
from mpmx.materials import Hencky
from mpmx.octree import Octree, clipped_boxes, gimp_basis, split_to_leaves
from mpmx.octree_loads import corners_on_leaves
from mpmx.octree_system import (OctreeMesh, OctreeStepSystem,
                                ghost_face_entries, leaf_basis, leaf_faces, reduce_stencils)
from mpmx.points import fill_block


def graded_tree() -> Octree:
    """0.8 m cube, 2 x 2 x 2 base cells of 0.4 m, two levels below (0.1 m): refined around a
    small ball near one corner and along a plane, so that 2:1 faces normal to x, y and z and
    hanging edges occur (and chained constraints)."""
    tree = Octree.uniform([0.0, 0.0, 0.0], [2, 2, 2], 0.4, 2)
    c = tree.centres()
    tree = tree.refine(np.linalg.norm(c - 0.3, axis=1) < 0.3).balance()
    c = tree.centres()
    return tree.refine((np.linalg.norm(c - np.array([0.1, 0.25, 0.25]), axis=1) < 0.15) & (tree.levels == 1)).balance()


def tiling_gimps(tree: Octree):
    """GIMPs tiling the whole domain, 6 per axis (0.133 m: they straddle the leaf faces), split
    where they enter smaller leaves."""
    st = fill_block([0.0, 0.0, 0.0], [0.8, 0.8, 0.8], 0.8 / 3, 2)
    return split_to_leaves(tree, st, st.size)


@pytest.fixture(scope="module")
def setup():
    tree = graded_tree()
    mesh = OctreeMesh(tree, MPI.COMM_SELF)
    st = tiling_gimps(tree)
    nodes, S, G, leaf, w = gimp_basis(tree, mesh.conn, st.x, st.l, pieces=True)
    return tree, mesh, st, reduce_stencils(mesh, nodes, S, G), leaf, w


def test_graded_tree_has_hanging_faces_and_edges_on_every_axis(setup):
    tree, mesh, *_ = setup
    assert tree.is_balanced() and set(np.unique(tree.levels)) == {0, 1, 2}
    a, b, axis, _ = leaf_faces(tree)
    two_to_one = tree.levels[a] != tree.levels[b]
    assert set(axis[two_to_one]) == {0, 1, 2}  # 2:1 faces normal to x, y and z
    hang, _, weights = tree.hanging(mesh.lattice)
    masters = np.count_nonzero(weights, axis=1)  # 2: an edge midpoint, 4: a face centre
    assert hang.size >= 30 and np.any(masters == 2) and np.any(masters == 4)


def test_patch_test_linear_field_across_hanging_faces(setup):
    """A linear field u = A x + c at the free nodes is reproduced exactly by the reduced GIMP
    basis at every GIMP (value at the centre, gradient A), also for the GIMPs whose stencils
    went through hanging nodes."""
    tree, mesh, st, basis, *_ = setup
    rng = np.random.default_rng(3)
    A, c = rng.normal(size=(3, 3)), rng.normal(size=3)
    u = mesh.free_coordinates() @ A.T + c
    through_hanging = 0
    for g in basis.groups:
        value = np.einsum("ps,psi->pi", g.S, u[g.nodes])
        grad = np.einsum("psj,psi->pij", g.gradS, u[g.nodes])
        assert np.abs(value - (st.x[g.gimps] @ A.T + c)).max() < 1e-12 * np.abs(u).max()
        assert np.abs(grad - A).max() < 1e-12 * np.abs(A).max() * 10
        through_hanging += int(np.sum(g.s not in (8, 12, 18, 27)))
    assert through_hanging >= 1  # stencil sizes only hanging nodes make (e.g. 10, 13, 14)


def test_partition_of_unity_and_zero_gradient_sum(setup):
    *_, basis, _, _ = setup
    sizes = {g.s for g in basis.groups}
    assert len(sizes) > 5
    for g in basis.groups:
        assert np.abs(g.S.sum(axis=1) - 1.0).max() < 1e-13
        assert np.abs(g.gradS.sum(axis=1)).max() < 1e-12 / 0.1
        assert g.S.min() >= -1e-15


def test_uniform_stress_balances_at_every_free_interior_node(setup):
    """sum_p v_p sigma grad S_hat_vp = int_Omega sigma grad N_v = 0 at a free node inside the
    tiled domain (N_v continuous across the hanging faces), for any uniform sigma."""
    tree, mesh, st, basis, *_ = setup
    rng = np.random.default_rng(4)
    sig = rng.normal(size=(3, 3)); sig = 1e5 * (sig + sig.T)
    f = np.zeros((mesh.num_blocks, 3))
    for g in basis.groups:
        np.add.at(f, g.nodes, st.v[g.gimps][:, None, None] * g.gradS @ sig.T)
    lat = mesh.lattice[mesh.free]
    interior = np.all((lat > 0) & (lat < mesh.grid.n), axis=1)
    scale = 1e5 * 0.1**2  # sigma h^2 of the finest leaves
    assert interior.sum() >= 10
    assert np.abs(f[interior]).max() < 1e-10 * scale
    assert np.abs(f[~interior]).max() > 1e-2 * scale  # the check could fail: boundary nodes carry load


def test_ghost_penalty_vanishes_on_linear_fields_and_matches_dolfinx_on_equal_faces(setup):
    from mpmx.fem import Background
    from mpmx.grid import StructuredGrid

    tree, mesh, *_ = setup
    active = np.ones(tree.num_leaves, dtype=bool)
    KG = ghost_face_entries(mesh, active, active, 1e5)
    X = mesh.free_coordinates()
    lin = X @ np.array([0.3, -1.2, 0.7]) + 2.0
    quad = X[:, 0] ** 2
    assert np.abs(KG @ lin).max() < 1e-11 * np.abs(KG).max()
    assert np.abs(KG @ quad).max() > 1e-3 * np.abs(KG).max() * 0.1**2  # it acts on non-linear fields
    # equal faces of a uniform octree against the dolfinx form on the uniform grid
    uni = OctreeMesh(Octree.uniform([0.0, 0.0, 0.0], [2, 1, 1], 0.4, 0), MPI.COMM_SELF)
    K = ghost_face_entries(uni, np.ones(2, bool), np.ones(2, bool), 1e5).toarray()
    bg = Background(StructuredGrid(np.zeros(3), 0.4, np.array([2, 1, 1])), MPI.COMM_SELF)
    offsets, Kref = bg.ghost_face_matrices()[0]
    order = uni.grid.node_id(offsets)  # structured ids of the 12 nodes = free node index here
    assert np.abs(K[np.ix_(order, order)] - 1e5 * Kref).max() < 1e-10 * np.abs(Kref).max() * 1e5


def _system(setup, compiled: bool, du_scale: float = 1e-3, materials=None):
    tree, mesh, st, basis, leaf, w = setup
    st = st.copy()
    st.be[:] = np.diag([1.01, 0.99, 1.02])  # a prestress, so the geometric term counts
    sphere = trimesh.creation.icosphere(3, radius=0.3)
    sphere.apply_translation([-0.3 + 0.05, 0.3, 0.3])  # 5 cm into the x = 0 face, refined there
    body = RigidBody(sphere, normal_penalty=10.0)
    corners = broad_phase(mesh.grid, st.x, st.l, st.gid, body.corner_stiffness(np.full(st.size, 1e6), st.v0),
                          [body], [0.05], np.zeros((1, 3)))
    corners = corners_on_leaves(mesh, corners)
    fill = np.bincount(leaf.ravel(), weights=(w * st.v[:, None]).ravel(), minlength=tree.num_leaves)
    fill /= tree.sizes() ** 3
    cut = fill < 2.0  # every face: the ghost term in the tangent everywhere
    KG = ghost_face_entries(mesh, fill > 0, cut, 1e5)
    return OctreeStepSystem(st, materials or [Hencky(E=1e6, nu=0.3)], mesh, basis, KG, corners, [body],
                            compiled=compiled)


@pytest.mark.parametrize("compiled", [False, True])
def test_tangent_against_finite_difference(setup, compiled):
    system = _system(setup, compiled)
    rng = np.random.default_rng(5)
    du = 1e-3 * rng.normal(size=system.num_dofs)
    r, *_, K, _, contact = system.evaluate(du)
    assert 10 < contact.active.sum() < contact.active.size  # some corners touch, not all
    mesh = system.bg
    hanging_leaf = np.isin(mesh.conn, np.setdiff1d(np.arange(len(mesh.lattice)), mesh.free)).any(axis=1)
    assert hanging_leaf[system.corners.cell[contact.active]].sum() > 10  # touching next to hanging nodes
    d = rng.normal(size=system.num_dofs)
    eps = 1e-7
    fd = (system.evaluate(du + eps * d, False)[0] - system.evaluate(du - eps * d, False)[0]) / (2 * eps)
    err = np.linalg.norm(to_scipy(K) @ d - fd) / np.linalg.norm(fd)
    assert err < 1e-7


@pytest.mark.parametrize("kind", ["VonMises", "DruckerPrager"])
def test_plastic_kernel_on_leaves_equals_numpy(setup, kind):
    """Elasto-plastic GIMPs on the leaves go through mpmx.plastic_kernel: the numpy path's r, K
    and trial state, with plastic and elastic GIMPs among them."""
    from mpmx.materials import DruckerPrager, VonMises

    du = 3e-3 * np.random.default_rng(5).normal(size=_system(setup, False).num_dofs)
    elastic = _system(setup, False).evaluate(du, False)[4]
    tau = elastic.sigma * elastic.J[:, None, None]
    p = np.trace(tau, axis1=1, axis2=2) / 3.0
    q = np.sqrt(1.5 * np.sum((tau - p[:, None, None] * np.eye(3)) ** 2, axis=(1, 2)))
    if kind == "VonMises":
        model = VonMises(E=1e6, nu=0.3, yield_stress=float(np.median(q)))
    else:
        alpha = DruckerPrager(E=1e6, nu=0.3, phi=30.0, psi=10.0).cone[0]
        k = float(np.median(q + alpha * p))
        model = DruckerPrager(E=1e6, nu=0.3, phi=30.0, psi=10.0, c=k * 2.5 / (6.0 * np.cos(np.radians(30.0))))
    fast, slow = (_system(setup, c, materials=[model]) for c in (True, False))
    assert fast.compiled and not slow.compiled
    (r1, _, _, K1, t1, _), (r2, _, _, K2, t2, _) = fast.evaluate(du), slow.evaluate(du)
    assert np.linalg.norm(r1 - r2) <= 1e-12 * np.linalg.norm(r2)
    K1, K2 = to_scipy(K1), to_scipy(K2)
    assert abs(K1 - K2).max() <= 1e-12 * abs(K2).max()
    for name in ("sigma", "be", "deps_p"):
        a, b = getattr(t1, name), getattr(t2, name)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max()), name
    assert 0.2 < np.mean(t2.deps_p > 0) < 0.8


def test_compiled_contact_stiffness_matches_numpy_twin(setup):
    """The contact corners' stiffness on the AIJ values: the compiled corner-by-corner scatter
    (octree_compiled.add_corner_stiffness) against the numpy sum per leaf, next to hanging
    nodes."""
    from mpmx.contact.penalty import narrow_phase

    out = []
    for compiled in (False, True):
        system = _system(setup, compiled)
        du = 1e-3 * np.random.default_rng(5).normal(size=system.num_dofs)
        contact = narrow_phase(system.corners, du[system.corner_dofs], system.bodies)
        data = np.zeros(system.nnzb * 9)
        system.leaf_corners.stiffness(contact, data)
        out.append(data)
    assert 10 < contact.active.sum() and np.abs(out[0]).max() > 0.0
    assert np.abs(out[1] - out[0]).max() < 1e-14 * np.abs(out[0]).max()


def test_compiled_corner_positions_and_forces_match_numpy_twin(setup):
    """octree_compiled.corner_positions and add_corner_forces (the contact corners' current
    positions and the scatter of their forces, on nodes folded through T) against the numpy
    gather and bincount of the system's numpy path; and the whole contact part of the
    evaluation (f_ext, the contact state) on both paths."""
    from mpmx import octree_compiled as oc

    system = _system(setup, True)
    c = system.corners
    rng = np.random.default_rng(10)
    du, force = 1e-3 * rng.normal(size=system.num_dofs), rng.normal(size=(c.size, 3))
    x = np.empty((c.size, 3))
    oc.corner_positions(c.X, np.ascontiguousarray(c.N), np.ascontiguousarray(c.nodes), du, x)
    cd = system.dofs(c.nodes)
    assert np.abs(x - (c.X + np.einsum("ca,cai->ci", c.N, du[cd]))).max() < 1e-15
    f = np.zeros(system.num_dofs)
    oc.add_corner_forces(np.ascontiguousarray(c.nodes), np.ascontiguousarray(c.N), force, f)
    ref = np.bincount(cd.ravel(), minlength=system.num_dofs, weights=np.einsum("ca,ci->cai", c.N, force).ravel())
    assert np.abs(f - ref).max() < 1e-14 * np.abs(ref).max()
    out = [_system(setup, compiled).evaluate(du) for compiled in (False, True)]
    (_, _, e0, _, _, c0), (_, _, e1, _, _, c1) = out
    assert c0.active.sum() > 10 and np.array_equal(c0.active, c1.active)
    assert np.abs(e1 - e0).max() < 1e-13 * np.abs(e0).max()
    assert np.abs(c1.x - c0.x).max() < 1e-15 and np.abs(c1.stiffness - c0.stiffness).max() < 1e-12 * np.abs(c0.stiffness).max()


def test_compiled_kernel_matches_numpy_twin(setup):
    rng = np.random.default_rng(6)
    out = []
    for compiled in (False, True):
        system = _system(setup, compiled)
        du = 1e-3 * np.random.default_rng(7).normal(size=system.num_dofs)
        r, f_int, f_ext, K, trial, _ = system.evaluate(du)
        out.append((f_int, to_scipy(K).toarray(), trial.sigma))
    (f0, K0, s0), (f1, K1, s1) = out
    assert np.abs(f1 - f0).max() < 1e-12 * np.abs(f0).max()
    assert np.abs(K1 - K0).max() < 1e-12 * np.abs(K0).max()
    assert np.abs(s1 - s0).max() < 1e-12 * np.abs(s0).max()
    del rng


def test_compiled_gimp_basis_matches_numpy_twin(setup):
    tree, mesh, st, *_ = setup
    rng = np.random.default_rng(8)
    x = st.x + rng.uniform(-0.01, 0.01, st.x.shape)  # off the lattice: cut pieces everywhere
    out = [gimp_basis(tree, mesh.conn, x, st.l, pieces=True, compiled=c) for c in (False, True)]
    (n0, S0, G0, l0, w0), (n1, S1, G1, l1, w1) = out
    assert np.array_equal(l0, l1) and np.abs(w1 - w0).max() < 1e-15
    live = np.repeat(w0 > 0, 8, axis=1)  # the empty pieces' nodes carry no weight
    assert np.array_equal(n0[live], n1[live]) and np.all(S1[~live] == 0)
    assert np.abs(S1 - S0).max() < 1e-15 and np.abs(G1 - G0).max() < 1e-12
    assert (w0 > 0).sum() > 2 * len(x)  # boxes cut into several pieces


def test_split_goes_down_to_leaf_over_gimps_per_element_and_spares_stretched_gimps():
    """A GIMP whose initial domain is wider than a leaf it overlaps over `GIMPs per element`
    (2) is halved until its initial domain is at most leaf / 2 wide (2 x 2 x 2 per leaf, as
    the GIMPs born there: a whole-leaf GIMP is a one-point rule); its stretch is kept, and a
    stretched GIMP that is wider than leaf / 2 now but was born at leaf / 2 is left as it is.
    Volume and the stress integral are conserved exactly."""
    tree = Octree.uniform([0.0, 0.0, 0.0], [1, 1, 1], 0.4, 2)
    tree = tree.refine(np.ones(1, bool))  # 8 leaves of 0.2 m
    tree = tree.refine(np.arange(8) == 0).balance()  # the one at the origin in 0.1 m leaves
    st = fill_block([0.0, 0.0, 0.0], [0.4, 0.4, 0.4], 0.4, 4)  # 64 GIMPs of 0.1 m
    st.l[:, 0] *= 1.5  # stretched along x: 0.15 m wide (in 0.2 m leaves: > 0.2 / 2, < 0.2)
    st.sigma[:] = np.diag([1.0, 2.0, 3.0])
    out = split_to_leaves(tree, st.copy(), st.size, per_cell=2)
    # every GIMP whose box reaches the 0.1 m leaves (x, y, z < 0.2) was born at most 0.05 m
    # wide, and is 1.5 times that along x
    fine = np.all(out.x - out.l < 0.2 - 1e-12, axis=1)
    assert np.all(2 * out.l0[fine] <= 0.05 + 1e-12)
    assert np.allclose(out.l[fine] / out.l0[fine], [1.5, 1.0, 1.0])
    # the 64 - 12 GIMPs that do not reach them keep their stretched width (> 0.2 / 2)
    whole = np.all(np.isclose(2 * out.l, [0.15, 0.1, 0.1]), axis=1)
    assert whole.sum() == st.size - 12
    assert out.v.sum() == pytest.approx(st.v.sum(), rel=1e-15)
    integral = (st.v[:, None, None] * st.sigma).sum(0)
    assert np.abs((out.v[:, None, None] * out.sigma).sum(0) - integral).max() < 1e-14 * np.abs(integral).max()
    assert np.unique(out.gid).size == out.size


def test_compiled_sample_location_matches_numpy_twin(setup):
    """octree_compiled.locate_samples (the 3 x 3 x 3 sample of the GIMP boxes that decides the
    splits) against the numpy twin, on the graded tree with boxes off the lattice, some
    reaching out of the domain; and the splits of the two paths agree."""
    from mpmx.octree import _sample_leaves

    tree, mesh, st, *_ = setup
    rng = np.random.default_rng(11)
    x = st.x + rng.uniform(-0.05, 0.05, st.x.shape)
    l = st.l * rng.uniform(0.5, 1.5, st.l.shape)
    cand = np.flatnonzero(rng.random(st.size) < 0.7)
    a, b = (_sample_leaves(tree, x, l, cand, compiled=c) for c in (False, True))
    assert np.array_equal(a, b) and (a < 0).any() and np.unique(a[a >= 0]).size > 10
    coarse = fill_block([0.0, 0.0, 0.0], [0.8, 0.8, 0.8], 0.4, 2)
    s0, s1 = (split_to_leaves(tree, coarse.copy(), coarse.size, 2, compiled=c) for c in (False, True))
    assert s0.size > coarse.size and np.array_equal(s0.gid, s1.gid) and np.array_equal(s0.x, s1.x)


def test_a_gimp_born_in_a_base_cell_is_split_in_a_leaf_of_its_size():
    """GIMPs born 0.2 m wide in 0.4 m base cells (2 per edge) whose cells are refined to 0.2 m
    leaves are split to 0.1 m (2 per leaf edge), though they are no wider than the leaf: left
    whole, each refined leaf would be a one-point rule (a singular Newton matrix, seen when a
    stage switched the refinement on)."""
    tree = Octree.uniform([0.0, 0.0, 0.0], [1, 1, 1], 0.4, 1)
    st = fill_block([0.0, 0.0, 0.0], [0.4, 0.4, 0.4], 0.4, 2)  # 8 GIMPs of 0.2 m
    assert split_to_leaves(tree, st.copy(), st.size, per_cell=2).size == 8  # base cells: kept
    out = split_to_leaves(tree.refine(np.ones(1, bool)), st.copy(), st.size, per_cell=2)
    assert out.size == 64 and np.allclose(2 * out.l, 0.1)
    assert out.v.sum() == pytest.approx(st.v.sum(), rel=1e-15)


def test_compiled_reduction_matches_numpy_twin(setup):
    tree, mesh, st, *_ = setup
    nodes, S, G, leaf, w = gimp_basis(tree, mesh.conn, st.x, st.l, pieces=True)
    b0, b1 = (reduce_stencils(mesh, nodes, S, G, w, compiled=c) for c in (False, True))
    assert [(g.s, g.size) for g in b0.groups] == [(g.s, g.size) for g in b1.groups]
    for g0, g1 in zip(b0.groups, b1.groups):
        assert np.array_equal(g0.gimps, g1.gimps) and np.array_equal(g0.stencils, g1.stencils)
        assert np.abs(g1.S - g0.S).max() < 1e-15 and np.abs(g1.gradS - g0.gradS).max() < 1e-12


def test_compiled_locate_matches_numpy_twin(setup):
    tree = setup[0]
    rng = np.random.default_rng(9)
    top = tree.n << tree.max_level
    pts = rng.integers(-2, top + 2, size=(5000, 3))  # inside and outside the domain
    near = np.repeat(rng.integers(0, top, size=(500, 3)), 8, axis=0) + rng.integers(0, 2, (4000, 3))
    for p in (pts, near, np.zeros((0, 3), dtype=np.int64)):
        a, b = (tree.locate_lattice(p, compiled=c) for c in (False, True))
        assert np.array_equal(a, b)
    found = tree.locate_lattice(pts)
    assert np.any(found < 0) and len(np.unique(tree.levels[found[found >= 0]])) == 3
    st = setup[2]
    x = st.x + rng.uniform(-0.01, 0.01, st.x.shape)  # the 8 corners of each GIMP box
    (x0, l0, c0), (x1, l1, c1) = (clipped_boxes(tree, x, st.l, compiled=c) for c in (False, True))
    assert np.array_equal(x0, x1) and np.array_equal(l0, l1) and np.array_equal(c0, c1)
    assert np.any(c1[:, 0] != c1[:, 7])


def test_compiled_pattern_matches_numpy_twin(setup):
    s0, s1 = (_system(setup, c) for c in (False, True))
    for name in ("indptr", "indices", "keys", "block_base", "aij_indptr", "aij_indices", "row_stride"):
        a, b = getattr(s0, name), getattr(s1, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert all(np.array_equal(a, b) for a, b in zip(s0.group_posmap, s1.group_posmap))
    assert s1.ghost is not None and s1.corners is not None  # the ghost's and corners' pairs count


def test_compiled_leaf_basis_matches_numpy_twin(setup):
    """The fused compiled basis and reduction (octree_compiled.folded_pieces) against
    gimp_basis + reduce_stencils in numpy, on boxes cut by leaf faces and next to hanging nodes."""
    tree, mesh, st, *_ = setup
    x = st.x + np.random.default_rng(10).uniform(-0.01, 0.01, st.x.shape)
    (b0, l0, w0), (b1, l1, w1) = (leaf_basis(mesh, x, st.l, compiled=c) for c in (False, True))
    assert np.array_equal(l0, l1) and np.abs(w1 - w0).max() < 1e-15
    assert [(g.s, g.size) for g in b0.groups] == [(g.s, g.size) for g in b1.groups] and len(b0.groups) > 5
    for g0, g1 in zip(b0.groups, b1.groups):
        assert np.array_equal(g0.gimps, g1.gimps) and np.array_equal(g0.stencils, g1.stencils)
        assert np.array_equal(g0.which, g1.which) and g0.table_offset == g1.table_offset
        assert np.abs(g1.S - g0.S).max() < 1e-15 and np.abs(g1.gradS - g0.gradS).max() < 1e-12
    with pytest.raises(ValueError):
        leaf_basis(mesh, x + 10.0, st.l)


def test_compiled_reduce_matches_numpy_twin(setup):
    """OctreeMesh.reduce of the contact corners' Q1 weights (k = 8) through T, compiled
    (octree_compiled.fold_entries) against numpy, on leaves with hanging nodes."""
    tree, mesh, *_ = setup
    rng = np.random.default_rng(11)
    leaf = rng.integers(0, tree.num_leaves, 300)
    values = rng.uniform(size=(300, 8, 2))
    (r0, c0, v0), (r1, c1, v1) = (mesh.reduce(mesh.conn[leaf], values, compiled=c) for c in (False, True))
    assert np.array_equal(r0, r1) and np.array_equal(c0, c1) and np.array_equal(v0, v1)
    hanging = np.setdiff1d(np.arange(len(mesh.lattice)), mesh.free)
    assert np.isin(mesh.conn[leaf], hanging).any(axis=1).sum() > 30  # rows through hanging nodes
    (n0, w0), (n1, w1) = (mesh.reduce_padded(mesh.conn[leaf], values, compiled=c) for c in (False, True))
    assert np.array_equal(n0, n1) and np.array_equal(w0, w1)


def test_compiled_corner_weights_match_numpy_twin(setup):
    """corners_on_leaves: the corners' Q1 basis folded through T and padded, compiled
    (octree_compiled.corner_weights) against numpy, for the corners of a sphere pressed into
    the refined corner of the graded tree."""
    tree, mesh, st, *_ = setup
    sphere = trimesh.creation.icosphere(3, radius=0.3)
    sphere.apply_translation([-0.3 + 0.05, 0.3, 0.3])
    body = RigidBody(sphere, normal_penalty=10.0)
    out = []
    for c in (False, True):
        corners = broad_phase(mesh.grid, st.x, st.l, st.gid, body.corner_stiffness(np.full(st.size, 1e6), st.v0),
                              [body], [0.05], np.zeros((1, 3)))
        out.append(corners_on_leaves(mesh, corners, compiled=c))
    a, b = out
    assert np.array_equal(a.cell, b.cell) and np.array_equal(a.nodes, b.nodes) and np.array_equal(a.N, b.N)
    hanging = np.setdiff1d(np.arange(len(mesh.lattice)), mesh.free)
    assert a.size > 50 and np.isin(mesh.conn[a.cell], hanging).any(axis=1).sum() > 10  # through hanging nodes


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("past", [0.0, 3e-10, 8e-10, -8e-10])
def test_a_box_within_the_face_tolerance_of_a_leaf_face_keeps_its_leaf(compiled, past):
    """A GIMP box whose face lies within the face tolerance (1e-9 h) past a leaf face is not
    cut there, and its one piece is in the leaf that holds it: its basis is that of the box
    that just touches the face, to the offset. (Its corners were located only 1e-9 of the
    half-width inside, so a face 2.5e-10 h to 1e-9 h past a leaf face put the whole box in the
    neighbour leaf with an extrapolated basis: cells filled 0.27 to 2.1 times after a
    compression with 1e-9 m of lateral noise, and a wrong equilibrium, 1.6 % off.)"""
    tree = Octree.uniform([0.0, 0.0, 0.0], [4, 4, 4], 0.1, 0)
    mesh = OctreeMesh(tree, MPI.COMM_SELF)
    h = tree.h
    touching = np.array([[0.2 + 0.025, 0.15, 0.15]])  # [0.2, 0.25] x ...: its lower face on x = 0.2
    l = np.full((1, 3), 0.025)
    shifted = touching - np.array([[past * h, 0.0, 0.0]])
    (n0, S0, G0, leaf0, w0), (n1, S1, G1, leaf1, w1) = (
        gimp_basis(tree, mesh.conn, x, l, pieces=True, compiled=compiled) for x in (touching, shifted))
    assert w1[0].max() == pytest.approx(1.0) and leaf1[0, np.argmax(w1[0])] == leaf0[0, np.argmax(w0[0])]

    def by_node(n, S):
        out = {}
        for node, s in zip(n[0], S[0]):
            out[int(node)] = out.get(int(node), 0.0) + s
        return {k: v for k, v in out.items() if v != 0.0}
    a, b = by_node(n0, S0), by_node(n1, S1)
    assert a.keys() == b.keys()
    assert max(abs(a[k] - b[k]) for k in a) < 1e-8
