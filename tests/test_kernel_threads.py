"""The compiled passes in slabs that threads do side by side (mpmx.kernel_runs.slab_split): each
GIMP done once, no two slabs of a phase on the same matrix rows, the same bits on 1 and 3
threads, and the plain visit order's residual, tangent and trial state to round-off."""
import numpy as np
import pytest
from conftest import deformed_model, offset_block

from mpmx.fem import to_scipy
from mpmx import kernel_runs
from mpmx.kernel_runs import slab_split
from mpmx.log import RunLog
from mpmx.simulation import setup_step


def straddling_model(tmp_path):
    """The straddling block of tests/test_tangent.py on 12^3 cells of 0.1 m (3,072 GIMPs), its
    GIMP box shifted by a quarter cell so that they straddle the cell faces, the plate pushed in."""
    import trimesh

    plate = trimesh.creation.box(extents=(2.0, 2.0, 0.5))
    plate.apply_translation((0.5, 0.5, 0.94))
    plate.export(tmp_path / "plate.stl")

    def edit(d):
        offset_block(d)
        d["Mesh"]["dx refined"] = 0.1
        for axis in "xyz":
            d["Initial GIMP distribution"][f"Initial GIMP distribution origin {axis}"] = 0.125
        d["Rigid body"]["geometry"] = "plate.stl"
        d["Rigid body"]["prescribed displacement z"] = -0.03
    return deformed_model(tmp_path, edit)


def assert_threads_agree(results):
    """``results``: (r, K, trial) on 1 thread, 3 threads and in the plain order: the threads'
    the same bits, the plain order's to round-off (the sums run in another order). Returns the
    1-thread trial state."""
    (r1, K1, t1), (r3, K3, t3), (rp, Kp, tp) = results
    names = ("F", "J", "be", "sigma", "deps_p")
    assert np.array_equal(r1, r3) and np.array_equal(K1.data, K3.data)  # the same bits
    assert all(np.array_equal(getattr(t1, name), getattr(t3, name)) for name in names)
    assert np.linalg.norm(r1 - rp) <= 1e-13 * np.linalg.norm(rp)  # the plain order: round-off
    assert abs(K1 - Kp).max() <= 1e-13 * abs(Kp).max()
    for name in names:
        a, b = getattr(t1, name), getattr(tp, name)
        assert np.allclose(a, b, rtol=1e-13, atol=1e-13 * max(np.abs(b).max(), 1e-300)), name
    return t1


def test_slabs_share_the_entries_without_overlap(tmp_path):
    system = setup_step(straddling_model(tmp_path), 1.0, 1.0, RunLog(quiet=True)).system
    runs = system.kernel_runs
    split = slab_split(runs, system.grid)
    assert len(split) == 2 and len(split[0]) >= 2  # really shared
    seen = [np.zeros(run.order.size, dtype=int) for run in runs]
    for phase in split:
        owner = {}
        for k, tasks in enumerate(phase):
            for r, positions in tasks:
                run = runs[r]
                seen[r][positions] += 1
                assert np.all(np.diff(positions) > 0)  # in the run's order
                e = run.order[positions]
                anchor = np.where(e >= 0, run.group.anchor_node[np.maximum(e, 0)],
                                  run.guest_anchor[np.maximum(-1 - e, 0)] if run.guest_anchor.size else 0)
                for node in np.unique(anchor[:, None] + run.group.node_shift[None, :]):
                    assert owner.setdefault(int(node), k) == k, "two slabs of a phase share a node"
    assert all(np.all(s == 1) for s in seen)


@pytest.mark.parametrize("plastic", [False, True])
def test_threads_give_the_one_thread_result(tmp_path, monkeypatch, plastic):
    """Hencky (its own kernel) and von Mises with F-bar (the plastic kernel): r, K and the trial
    state of the slabs are the same bits on 1 and 3 threads, and those of the plain visit order
    to round-off (the sums run in another order)."""
    from test_plastic_kernel import _mixed

    model = straddling_model(tmp_path)
    du = 1e-3 * np.random.default_rng(3).normal(size=setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system.num_dofs)
    if plastic:  # about half of the GIMPs yield
        model.config["Solver"]["F-bar"] = "yes"
        elastic = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system.evaluate(du, tangent=False)[4]
        model.materials = [_mixed("VonMises", elastic.sigma, elastic.J)]
    system = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system
    assert system.compiled != plastic and (system.compiled_plastic or not plastic)
    results = []
    for threads, plain in (("1", False), ("3", False), ("1", True)):
        monkeypatch.setenv("MPMX_THREADS", threads)
        monkeypatch.setattr(kernel_runs, "MIN_SPLIT_ENTRIES", 10**9 if plain else 1024)
        system.__dict__.pop("_kernel_plan", None)
        if system.eig_hint is not None:  # the eigenvectors of b_e start from the last's
            system.eig_hint[:] = np.eye(3)
        r, _, _, K, trial, _ = system.evaluate(du)
        results.append((r, to_scipy(K), trial))
        assert system.kernel_plan()[3] == int(threads) and (len(system.kernel_plan()[2]) == 1) == plain
    t1 = assert_threads_agree(results)
    if plastic:
        assert 0.0 < np.mean(t1.deps_p > 0) < 1.0


@pytest.mark.parametrize("value", ["abc", "0", "-2", "1.5"])
def test_a_bad_thread_count_is_bad_input(tmp_path, monkeypatch, capsys, value):
    """MPMX_THREADS that is not a whole number >= 1: exit status 2, one message naming the
    variable, no traceback, nothing written."""
    from conftest import write_input

    from mpmx.cli import main

    monkeypatch.setenv("MPMX_THREADS", value)
    path = write_input(tmp_path)
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert "MPMX_THREADS" in err and repr(value) in err and "Traceback" not in err
    assert not (tmp_path / "output").exists()


# ----------------------------------------------------------------------------------- the octree
def octree_system(materials=None):
    """An octree of 8^3 base cells of 0.1 m, the half x < 0.4 m refined once (hanging faces at
    x = 0.4), tiled by 14^3 straddling GIMPs split at the leaves; Hencky unless ``materials``."""
    from mpi4py import MPI

    from mpmx.materials import Hencky
    from mpmx.octree import Octree, gimp_basis, split_to_leaves
    from mpmx.octree_system import OctreeMesh, OctreeStepSystem, reduce_stencils
    from mpmx.points import fill_block

    tree = Octree.uniform([0.0, 0.0, 0.0], [8, 8, 8], 0.1, 1)
    tree = tree.refine(tree.centres()[:, 0] < 0.4).balance()
    mesh = OctreeMesh(tree, MPI.COMM_SELF)
    st = fill_block([0.0, 0.0, 0.0], [0.8, 0.8, 0.8], 0.8 / 7, 2)
    st = split_to_leaves(tree, st, st.size)
    st.be[:] = np.diag([1.01, 0.99, 1.02])  # a prestress
    nodes, S, G, _, _ = gimp_basis(tree, mesh.conn, st.x, st.l, pieces=True)
    return OctreeStepSystem(st, materials or [Hencky(E=1e6, nu=0.3)], mesh, reduce_stencils(mesh, nodes, S, G),
                            None, None, [], compiled=True)


def test_octree_slabs_share_the_gimps_without_overlap():
    """Each GIMP of each stencil group once, and no free node in two slabs of a phase (coarse
    leaves' stencils span several fine layers; the slabs are thicker)."""
    system = octree_system()
    groups = system.basis.groups
    split = system.kernel_plan()[1]
    assert len(split) == 2 and len(split[0]) >= 2  # really shared
    seen = [np.zeros(g.size, dtype=int) for g in groups]
    for phase in split:
        owner = {}
        for k, tasks in enumerate(phase):
            for gi, positions in tasks:
                seen[gi][positions] += 1
                assert np.all(np.diff(positions) > 0)
                for node in np.unique(groups[gi].stencils[groups[gi].which[positions]]):
                    assert owner.setdefault(int(node), k) == k, "two slabs of a phase share a node"
    assert all(np.all(s == 1) for s in seen)


@pytest.mark.parametrize("plastic", [False, True])
def test_octree_threads_give_the_one_thread_result(monkeypatch, plastic):
    """On the octree (Hencky, and von Mises through the plastic kernel): r, K and the trial
    state the same bits on 1 and 3 threads, the plain order's to round-off."""
    from mpmx.materials import VonMises

    system = octree_system()
    du = 2e-3 * np.random.default_rng(4).normal(size=system.num_dofs)
    if plastic:  # about half of the GIMPs yield
        t = system.evaluate(du, tangent=False)[4]
        tau = t.sigma * t.J[:, None, None]
        dev = tau - np.trace(tau, axis1=1, axis2=2)[:, None, None] / 3.0 * np.eye(3)
        q = np.sqrt(1.5 * np.sum(dev ** 2, axis=(1, 2)))
        system = octree_system([VonMises(E=1e6, nu=0.3, yield_stress=float(np.median(q)))])
    results = []
    for threads, plain in (("1", False), ("3", False), ("1", True)):
        monkeypatch.setenv("MPMX_THREADS", threads)
        monkeypatch.setattr(kernel_runs, "MIN_SPLIT_ENTRIES", 10**9 if plain else 1024)
        system.__dict__.pop("_kernel_plan", None)
        system.eig_hint = None
        r, _, _, K, trial, _ = system.evaluate(du)
        results.append((r, to_scipy(K), trial))
        assert system.kernel_plan()[2] == int(threads) and (len(system.kernel_plan()[1]) == 1) == plain
    t1 = assert_threads_agree(results)
    if plastic:
        assert 0.2 < np.mean(t1.deps_p > 0) < 0.8
