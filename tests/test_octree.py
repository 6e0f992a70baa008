"""The octree background mesh (mpmx/octree.py): leaves tile the domain, 2:1 balance across faces
and edges, and hanging-node constraints that make the Q1 field conforming (exact on linear
fields, continuous across every hanging face, a patch test through T^T K T)."""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mpmx.octree import CORNERS, Octree, gimp_basis, split_to_leaves
from mpmx.points import fill_block


def refined_tree(rounds: int = 3, centre=(0.3, 0.3, 0.3), radius: float = 0.6) -> Octree:
    """A 2x2x2 base of unit cells, 3 levels below it, refined round after round inside a shrinking
    ball at a domain corner (deep refinement next to coarse cells, so constraints chain)."""
    tree = Octree.uniform([0.0, -1.0, 0.5], [2, 2, 2], 1.0, 3)
    for r in range(rounds):
        c = tree.centres() - tree.origin
        tree = tree.refine(np.linalg.norm(c - np.array(centre), axis=1) < radius / 2**r).balance()
    return tree


def boxes(tree):
    lo = tree.anchors
    return lo, lo + tree.span()[:, None]


def test_leaves_tile_the_domain():
    tree = refined_tree()
    assert len(np.unique(tree.levels)) == 4  # every level is used
    nfine = tree.n << tree.max_level
    cells = np.stack(np.meshgrid(*[np.arange(k) for k in nfine], indexing="ij"), -1).reshape(-1, 3)
    owner = tree.locate_lattice(cells)
    lo, hi = boxes(tree)
    assert np.all(owner >= 0)
    assert np.all((cells >= lo[owner]) & (cells < hi[owner]))
    assert np.array_equal(np.bincount(owner, minlength=tree.num_leaves), tree.span() ** 3)
    assert tree.sizes().__pow__(3).sum() == pytest.approx(8.0, rel=1e-14)
    assert np.all(tree.locate_lattice(np.array([[-1, 0, 0], [0, 0, nfine[2]]])) == -1)


def touching(tree):
    """Pairs (a, b) of leaves sharing a face or an edge (not only a vertex), by brute force."""
    lo, hi = boxes(tree)
    overlap = np.minimum(hi[:, None], hi[None]) - np.maximum(lo[:, None], lo[None])  # (m, m, 3)
    contact = np.all(overlap >= 0, axis=2) & (np.sum(overlap > 0, axis=2) >= 1)
    np.fill_diagonal(contact, False)
    return np.argwhere(contact)


def test_two_to_one_balance_across_faces_and_edges():
    tree = refined_tree()
    pairs = touching(tree)
    assert np.abs(tree.levels[pairs[:, 0]] - tree.levels[pairs[:, 1]]).max() == 1
    assert tree.is_balanced()
    # without balance the same refinement leaves level jumps of 3 (and is detected)
    raw = Octree.uniform([0.0, 0.0, 0.0], [2, 2, 2], 1.0, 3)
    for r in range(3):  # split the leaf at the centre of the domain, three times
        hit = raw.locate_lattice(np.array([[7, 7, 7]]))
        raw = raw.refine(np.isin(np.arange(raw.num_leaves), hit))
    jumps = np.abs(raw.levels[touching(raw)[:, 0]] - raw.levels[touching(raw)[:, 1]])
    assert jumps.max() == 3 and not raw.is_balanced()
    assert raw.balance().is_balanced()


def q1_values(tree, lattice, conn, u, leaf, points):
    """The Q1 field of nodal values ``u`` (q,) on ``leaf`` at ``points`` (k, 3) [m]."""
    lo = tree.origin + tree.anchors[leaf] * tree.h
    xi = (points - lo) / tree.sizes()[leaf]
    N = np.prod(np.where(CORNERS[None] == 1, xi[:, None, :], 1.0 - xi[:, None, :]), axis=2)
    return N @ u[conn[leaf]]


def test_constraints_are_exact_on_linear_fields():
    tree = refined_tree()
    lattice, _ = tree.nodes()
    T, free = tree.constraints(lattice)
    x = tree.node_coordinates(lattice)
    hang = np.setdiff1d(np.arange(len(lattice)), free)
    assert hang.size > 50
    a, B = 0.7, np.array([1.3, -2.1, 0.4])
    u = T @ (a + x[free] @ B)
    assert np.max(np.abs(u - (a + x @ B))) < 1e-12
    # partition of unity: a master that hangs itself (a chain) must be substituted, or its
    # weight is lost with the hanging columns
    assert np.allclose(np.asarray(T.sum(axis=1)).ravel(), 1.0, atol=1e-14)
    assert np.array_equal(np.asarray(T[free].todense()), np.eye(free.size))


def test_q1_field_is_continuous_across_hanging_faces():
    """Random free values: on every face shared by a coarse and a fine leaf, the two leaves'
    Q1 fields agree at random points of the shared part (to round-off)."""
    rng = np.random.default_rng(3)
    tree = refined_tree()
    lattice, conn = tree.nodes()
    T, free = tree.constraints(lattice)
    u = T @ rng.normal(size=free.size)
    lo, hi = boxes(tree)
    worst, checked = 0.0, 0
    for a, b in touching(tree):
        if tree.levels[a] >= tree.levels[b]:
            continue  # a coarse, b fine
        olo, ohi = np.maximum(lo[a], lo[b]), np.minimum(hi[a], hi[b])
        if np.sum(ohi > olo) != 2:
            continue  # an edge, not a face
        p = olo + rng.random((5, 3)) * (ohi - olo)
        pts = tree.origin + p * tree.h
        diff = q1_values(tree, lattice, conn, u, a, pts) - q1_values(tree, lattice, conn, u, b, pts)
        worst = max(worst, float(np.max(np.abs(diff))))
        checked += 1
    assert checked > 40
    assert worst < 1e-12
    # and without the constraints (raw random nodal values) the field jumps
    raw = rng.normal(size=len(lattice))
    a, b = next((a, b) for a, b in touching(tree) if tree.levels[a] < tree.levels[b]
                and np.sum(np.minimum(hi[a], hi[b]) > np.maximum(lo[a], lo[b])) == 2)
    olo, ohi = np.maximum(lo[a], lo[b]), np.minimum(hi[a], hi[b])
    pts = tree.origin + (olo + 0.37 * (ohi - olo)) * tree.h
    assert abs(q1_values(tree, lattice, conn, raw, a, pts[None]) -
               q1_values(tree, lattice, conn, raw, b, pts[None]))[0] > 1e-3


def laplace_reference() -> np.ndarray:
    """(8, 8) Q1 Laplace stiffness of the unit cube (2x2x2 Gauss); a cube of edge s has s times it."""
    g = 0.5 + np.array([-1, 1]) / (2 * np.sqrt(3))
    K = np.zeros((8, 8))
    for q in np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T:
        f = np.where(CORNERS == 1, q, 1 - q)  # (8, 3) factors
        s = np.where(CORNERS == 1, 1.0, -1.0)
        grad = np.stack([s[:, d] * np.prod(np.delete(f, d, axis=1), axis=1) for d in range(3)], axis=1)
        K += grad @ grad.T / 8
    return K


def test_patch_test_through_the_constraints():
    """A linear field on the domain boundary: the Q1 Laplace solution on the constrained space
    (T^T K T) is that linear field everywhere, hanging nodes included, to round-off; its
    residual (the internal 'force') vanishes at every free interior node."""
    tree = refined_tree()
    lattice, conn = tree.nodes()
    T, free = tree.constraints(lattice)
    x = tree.node_coordinates(lattice)
    Kref = laplace_reference()
    rows = np.repeat(conn, 8, axis=1).ravel()
    cols = np.tile(conn, (1, 8)).ravel()
    vals = (tree.sizes()[:, None] * Kref.ravel()[None]).ravel()
    K = sp.csr_matrix((vals, (rows, cols)), shape=(len(lattice),) * 2)
    A = (T.T @ K @ T).tocsr()
    exact = 0.2 + x @ np.array([0.5, -1.5, 2.0])
    nfine = tree.n << tree.max_level
    on_boundary = np.any((lattice[free] == 0) | (lattice[free] == nfine), axis=1)
    inner = ~on_boundary
    uh = np.where(on_boundary, exact[free], 0.0)
    rhs = -(A @ uh)
    uh[inner] = spla.spsolve(A[inner][:, inner].tocsc(), rhs[inner])
    u = T @ uh
    assert np.max(np.abs(u - exact)) < 1e-12
    assert np.max(np.abs((A @ (exact[free]))[inner])) < 1e-12


def test_refinement_follows_a_surface():
    """A sphere of radius 0.7 in a 4 x 4 x 2 m block of 1 m base cells, 3 levels: every leaf the
    surface passes through is at dx refined = 0.125 m, and leaves farther than the buffer
    stay coarser; balanced."""
    centre, R = np.array([2.0, 2.0, 1.0]), 0.7
    def distance(x):
        return np.linalg.norm(x - centre, axis=1) - R
    tree = Octree.uniform([0.0, 0.0, 0.0], [4, 4, 2], 1.0, 3).refine_near(distance, buffer=0.125)
    assert tree.is_balanced()
    rng = np.random.default_rng(0)
    v = rng.normal(size=(2000, 3))
    on_surface = centre + R * v / np.linalg.norm(v, axis=1, keepdims=True)
    leaves = tree.locate(on_surface)
    assert np.all(tree.levels[leaves] == tree.max_level)
    d = np.abs(distance(tree.centres()))
    far = d > 0.5 * np.sqrt(3) * tree.sizes() + 0.125 + 0.5  # well clear of the refined band
    assert far.any() and np.all(tree.levels[far] < tree.max_level)
    assert tree.num_leaves < 0.25 * 32 * 32 * 16  # far fewer than the uniform fine mesh
    print(f"\nsphere R = 0.7: {tree.num_leaves} leaves (uniform at h: {32 * 32 * 16}), "
          f"levels {np.bincount(tree.levels).tolist()}")


def test_gimps_entering_refined_leaves_are_split_conserving_mass_volume_and_stress():
    """A 2 x 2 x 1 m block of 8 GIMPs per 1 m base cell (half-width 0.25 m), deformed (F with
    shear) and stressed, meets leaves refined to 0.25 m near x = 0: the GIMPs there split until
    none is wider than the smallest leaf it overlaps; mass, volume, the first moment and the
    stress integral are unchanged to round-off, the children tile each parent's domain."""
    rng = np.random.default_rng(5)
    tree = Octree.uniform([0.0, 0.0, 0.0], [2, 2, 1], 1.0, 2)
    tree = tree.refine_near(lambda x: x[:, 0] - 0.0, buffer=0.0)  # the plane x = 0
    st = fill_block([0.0, 0.0, 0.0], [2.0, 2.0, 1.0], 1.0, per_cell=2)
    n = st.size
    st.F = np.eye(3) + 0.05 * rng.normal(size=(n, 3, 3))
    st.sigma = rng.normal(size=(n, 3, 3)); st.sigma = st.sigma + st.sigma.transpose(0, 2, 1)
    st.v = st.v0 * np.linalg.det(st.F)
    before = (st.v0.sum(), st.v.sum(), (st.v[:, None] * st.x).sum(0),
              (st.v[:, None, None] * st.sigma).sum(0))
    out = split_to_leaves(tree, st.copy(), first_gid=n)
    after = (out.v0.sum(), out.v.sum(), (out.v[:, None] * out.x).sum(0),
             (out.v[:, None, None] * out.sigma).sum(0))
    assert out.size > n and np.all(np.isin(np.unique(2 * out.l), [0.25, 0.5]))  # 8 children
    for a, b in zip(before, after):
        assert np.allclose(a, b, rtol=1e-14, atol=1e-14)
    assert np.array_equal(np.sort(out.gid), np.arange(out.size))  # ids unique, parents' kept
    # no GIMP wider than the smallest leaf it overlaps; children tile their parent's box
    pts = out.x[:, None, :] + out.l[:, None, :] * np.array([[-1, -1, -1], [1, 1, 1]]) * (1 - 1e-9)
    sizes = tree.sizes()[tree.locate(pts.reshape(-1, 3))].reshape(-1, 2).min(axis=1)
    assert np.all(2 * out.l <= sizes[:, None] * (1 + 1e-9))
    for p in range(n):
        mine = np.flatnonzero(np.all(np.abs(out.x - st.x[p]) <= st.l[p] * (1 + 1e-12), axis=1))
        assert out.v[mine].sum() == pytest.approx(st.v[p], rel=1e-14)
        assert np.prod(2 * out.l[mine], axis=1).sum() == pytest.approx(np.prod(2 * st.l[p]), rel=1e-14)


def gimps_near_hanging_faces(seed=11):
    """The refined tree and GIMPs of random sizes (no wider than the smallest leaf they touch)
    scattered over it, many straddling faces between leaves of different sizes."""
    rng = np.random.default_rng(seed)
    tree = refined_tree()
    lattice, conn = tree.nodes()
    x = tree.origin + rng.random((3000, 3)) * (tree.n * tree.base_h)
    l = 0.5 * tree.h * (0.3 + 0.7 * rng.random((3000, 3)))  # half-width < h / 2
    inside = np.all((x - l > tree.origin) & (x + l < tree.origin + tree.n * tree.base_h), axis=1)
    return rng, tree, lattice, conn, x[inside], l[inside]


def test_gimp_basis_on_leaves_next_to_hanging_faces():
    """Partition of unity and zero gradient sum before and after the constraints; a linear
    field and its gradient reproduced exactly at every GIMP (through T: hanging faces)."""
    rng, tree, lattice, conn, x, l = gimps_near_hanging_faces()
    nodes, S, G = gimp_basis(tree, conn, x, l)
    T, free = tree.constraints(lattice)
    assert np.allclose(S.sum(axis=1), 1.0, atol=1e-14)
    assert np.max(np.abs(G.sum(axis=1))) < 1e-12 / tree.h
    X = tree.node_coordinates(lattice)
    a, B = 0.3, np.array([[1.0, -2.0, 0.5], [0.2, 0.7, -1.1], [3.0, 0.1, 0.4]])
    u = T @ (a + X[free] @ B.T)  # a linear vector field through the free nodes
    assert np.max(np.abs(np.einsum("ps,psi->pi", S, u[nodes]) - (a + x @ B.T))) < 1e-12
    grad = np.einsum("psj,psi->pij", G, u[nodes])
    assert np.max(np.abs(grad - B[None])) < 1e-11
    # after the constraints: S_hat = T^T S is a partition of unity over the free nodes
    rows = np.repeat(np.arange(len(x)), nodes.shape[1])
    S_full = sp.csr_matrix((S.ravel(), (rows, nodes.ravel())), shape=(len(x), len(lattice)))
    S_hat = S_full @ T
    assert np.allclose(np.asarray(S_hat.sum(axis=1)).ravel(), 1.0, atol=1e-14)
    straddling = np.count_nonzero((S > 0).sum(axis=1) > 8)
    assert straddling > 500


def test_gimp_basis_equals_the_box_average_of_the_q1_field():
    """The GIMP value of a random conforming Q1 field (T u_hat) is its mean over the box: summed
    independently over sub-boxes cut at every fine lattice plane (each inside one leaf, where
    the field is trilinear and the centroid rule exact)."""
    rng, tree, lattice, conn, x, l = gimps_near_hanging_faces(seed=4)
    x, l = x[:300], l[:300]
    T, free = tree.constraints(lattice)
    u = T @ rng.normal(size=free.size)
    nodes, S, _ = gimp_basis(tree, conn, x, l)
    fast = np.einsum("ps,ps->p", S, u[nodes])
    h = tree.h
    slow = np.empty(len(x))
    for p in range(len(x)):
        lo, hi = x[p] - l[p], x[p] + l[p]
        cuts = [np.unique(np.concatenate([[lo[d], hi[d]],
                                          tree.origin[d] + h * np.arange(np.ceil((lo[d] - tree.origin[d]) / h),
                                                                         np.floor((hi[d] - tree.origin[d]) / h) + 1)]))
                for d in range(3)]
        total = 0.0
        for i in range(len(cuts[0]) - 1):
            for j in range(len(cuts[1]) - 1):
                for k in range(len(cuts[2]) - 1):
                    b0 = np.array([cuts[0][i], cuts[1][j], cuts[2][k]])
                    b1 = np.array([cuts[0][i + 1], cuts[1][j + 1], cuts[2][k + 1]])
                    vol = np.prod(b1 - b0)
                    if vol <= 0:
                        continue
                    c = 0.5 * (b0 + b1)
                    leaf = tree.locate(c[None])[0]
                    total += vol * q1_values(tree, lattice, conn, u, leaf, c[None])[0]
        slow[p] = total / np.prod(hi - lo)
    assert np.max(np.abs(fast - slow)) < 1e-12


@pytest.mark.parametrize("layers", [1, 2])
def test_refinement_layers_grade_the_leaves_with_the_distance(tmp_path, layers):
    """`refinement layers` n: a leaf of size s that stays coarse has its centre more than
    (1/2 + n) s from the body's surface, so a point at distance t from it lies in a leaf of the
    finest level or of size s < t / (n - sqrt(3)/2 + 1/2) (the 2:1 balance only makes leaves
    smaller); n = 0 is the mesh without the key; more layers, more leaves."""
    import trimesh

    from mpmx.contact.rigid import RigidBody
    from mpmx.octree_model import _refine_around_bodies

    centre, R = np.array([2.0, 2.0, 1.0]), 0.7
    ball = trimesh.creation.icosphere(4, radius=R)
    ball.apply_translation(centre)
    ball.export(tmp_path / "ball.stl")
    body = RigidBody.from_stl(tmp_path / "ball.stl")
    base = Octree.uniform([0.0, 0.0, 0.0], [4, 4, 2], 1.0, 3)
    plain = _refine_around_bodies(base, [body], 0.0)
    graded = _refine_around_bodies(base, [body], 0.0, layers)
    assert graded.is_balanced() and graded.num_leaves > plain.num_leaves
    np.testing.assert_array_equal(_refine_around_bodies(base, [body], 0.0, 0).anchors, plain.anchors)
    rng = np.random.default_rng(1)
    v = rng.normal(size=(20000, 3))
    t = rng.uniform(0.0, 0.9, size=len(v))
    p = centre + (R + t[:, None] * rng.choice([-1.0, 1.0], size=(len(v), 1))) * v / np.linalg.norm(v, axis=1, keepdims=True)
    inside = np.all((p > 1e-9) & (p < np.array([4.0, 4.0, 2.0]) - 1e-9), axis=1)
    p, t = p[inside], t[inside]
    size = graded.sizes()[graded.locate(p)]
    fine = size <= 0.125 * (1 + 1e-9)
    bound = (t + 1e-3) / (layers - np.sqrt(3) / 2 + 0.5)
    assert np.all(fine | (size < bound)), np.max(size[~fine] / bound[~fine])
    # the bound is nearly reached: the grading is not finer than it needs to be
    assert np.max(size[~fine] / bound[~fine]) > 0.5
