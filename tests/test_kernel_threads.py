"""The compiled passes shared among threads (mpmx.kernel_runs.thread_split): each GIMP done once,
no two threads of a phase on the same matrix rows, and the residual, tangent and trial state of
one thread."""
import numpy as np
import pytest
from conftest import deformed_model, offset_block

from mpmx.fem import to_scipy
from mpmx.kernel_runs import thread_split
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


@pytest.mark.parametrize("threads", [2, 3])
def test_threads_share_the_entries_without_overlap(tmp_path, threads):
    system = setup_step(straddling_model(tmp_path), 1.0, 1.0, RunLog(quiet=True)).system
    runs = system.kernel_runs
    split = thread_split(runs, system.grid, threads)
    assert len(split[0]) >= 2  # really shared
    seen = [np.zeros(run.order.size, dtype=int) for run in runs]
    for phase in split:
        owner = {}
        for t, tasks in enumerate(phase):
            for r, positions in tasks:
                run = runs[r]
                seen[r][positions] += 1
                e = run.order[positions]
                anchor = np.where(e >= 0, run.group.anchor_node[np.maximum(e, 0)],
                                  run.guest_anchor[np.maximum(-1 - e, 0)] if run.guest_anchor.size else 0)
                for node in np.unique(anchor[:, None] + run.group.node_shift[None, :]):
                    assert owner.setdefault(int(node), t) == t, "two threads of a phase share a node"
    assert all(np.all(s == 1) for s in seen)


@pytest.mark.parametrize("plastic", [False, True])
def test_threads_give_the_one_thread_result(tmp_path, monkeypatch, plastic):
    """Hencky (its own kernel) and von Mises with F-bar (the plastic kernel): r, K and the trial
    state with 3 threads are those of one, to round-off (the sums run in another order)."""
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
    for threads in ("1", "3"):
        monkeypatch.setenv("MPMX_THREADS", threads)
        system.__dict__.pop("_kernel_plan", None)
        results.append(system.evaluate(du))
        assert len(system.kernel_plan()[2][0]) == 1 if threads == "1" else len(system.kernel_plan()[2][0]) >= 2
    (r1, _, _, K1, t1, _), (r3, _, _, K3, t3, _) = results
    assert np.linalg.norm(r3 - r1) <= 1e-13 * np.linalg.norm(r1)
    K1, K3 = to_scipy(K1), to_scipy(K3)
    assert abs(K3 - K1).max() <= 1e-13 * abs(K1).max()
    for name in ("F", "J", "be", "sigma", "deps_p"):  # (b_e's eigenvectors start from the last's)
        a, b = getattr(t3, name), getattr(t1, name)
        assert np.allclose(a, b, rtol=1e-13, atol=1e-13 * max(np.abs(b).max(), 1e-300)), name
    if plastic:
        assert 0.0 < np.mean(t1.deps_p > 0) < 1.0
