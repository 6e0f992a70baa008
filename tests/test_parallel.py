"""mpirun -n N gives the serial answer: same summary row, Newton history, GIMP count and volume."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import write_input

HERE = Path(__file__).parent / "mpi"
MPIRUN = shutil.which("mpirun")
pytestmark = pytest.mark.skipif(MPIRUN is None, reason="no mpirun")
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1")


def mpirun(n, *args, timeout=600):
    cmd = [MPIRUN, "-n", str(n), "--oversubscribe", sys.executable, *map(str, args)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=ENV)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def larger_variant(d):
    """8x8x8 cells; a 3D body not aligned with the cells (cut cells, ghost faces) on rollers at
    -x, -y, -z, free on +x, +y, nu = 0.3 (lateral expansion)."""
    d["Mesh"].update({"domain size x": 0.8, "domain size y": 0.8, "domain size z": 0.8, "dx refined": 0.1})
    d["Initial GIMP distribution"] = {
        "Initial GIMP distribution x": 0.55, "Initial GIMP distribution y": 0.45,
        "Initial GIMP distribution z": 0.5}
    d["Boundary conditions"] = {"neg x-plane": "roller", "neg y-plane": "roller", "neg z-plane": "roller"}
    d["Material"]["layers"][0]["assigned material properties"]["nu"] = 0.3
    d["Rigid body"]["prescribed displacement z"] = -0.05
    d["Solver"]["number of increments"] = 4


def run_ranks(tmp_path, inp, ranks):
    """run_case.py on ``inp`` with each rank count: {ranks: its JSON result}."""
    out = {}
    for n in ranks:
        mpirun(n, HERE / "run_case.py", inp, tmp_path / f"out{n}", tmp_path / f"res{n}.json")
        out[n] = json.loads((tmp_path / f"res{n}.json").read_text())
    return out


def run_all(tmp_path, edit, ranks):
    return run_ranks(tmp_path, write_input(tmp_path, edit), ranks)


def run_example(tmp_path, name, edit=None, ranks=(1, 2)):
    """examples/<name> without VTU/VTK output, ``edit(data)`` applied, on each rank count."""
    example = Path(__file__).resolve().parents[1] / "examples" / name / "input_data.json"
    data = json.loads(example.read_text())
    data["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    if edit is not None:
        edit(data)
    inp = tmp_path / "input_data.json"
    inp.write_text(json.dumps(data))
    return run_ranks(tmp_path, inp, ranks)


def assert_same(res, ref):
    for a, b in zip(res["summary"], ref["summary"]):
        assert abs(a - b) <= 1e-8 * abs(b), (res["summary"], ref["summary"])
    assert res["count"] == ref["count"] and res["gids"] == ref["gids"]
    assert res["volume"] == pytest.approx(ref["volume"], rel=1e-12)
    assert len(res["errors"]) == len(ref["errors"])
    for e, f in zip(res["errors"], ref["errors"]):
        assert len(e) == len(f)
        for x, y in zip(e, f):
            if y > 1e-10:  # the final errors are round-off
                # the ranks sum in another order: a round-off of about 1e-12 in the errors
                # (the larger block's third error, 6.9e-7, is 1.1e-12 apart on an AMD EPYC);
                # the predicted start carries the previous increment's last round-off (its
                # final errors 3.8e-12 and 4.7e-12), 1.2e-11 in the tutorial's second error
                assert abs(x - y) <= 1e-6 * y + 3e-11, (e, f)


@pytest.mark.parametrize("case", ["tutorial", "larger"])
def test_same_answer_on_1_2_3_ranks(tmp_path, case):
    edit = None if case == "tutorial" else larger_variant
    res = run_all(tmp_path, edit, (1, 2, 3))
    assert res[1]["count"] == (64 if case == "tutorial" else 11 * 9 * 10)
    for n in (2, 3):
        assert_same(res[n], res[1])
    # the CSV is written once, by rank 0
    rows = (tmp_path / "out3" / "cube_summary.csv").read_text().splitlines()
    assert len(rows) == 2


def test_sliding_block_with_friction_on_2_ranks(tmp_path):
    """Two rigid bodies, stages and Coulomb friction (the corners' tangential forces are carried
    across ranks and steps; the block starts on one rank and slides into the other: 24 of its 32
    GIMPs migrate): the same forces and positions as in serial."""
    res = run_example(tmp_path, "sliding_block")
    assert res[1]["gids"] == res[2]["gids"]
    # (a component zero but for round-off: 6e-8 N apart on an AMD EPYC, of forces up to 640 N)
    scale = np.abs(res[1]["body_forces"]).max()
    np.testing.assert_allclose(res[2]["body_forces"], res[1]["body_forces"], rtol=1e-8, atol=1e-9 * scale)
    np.testing.assert_allclose(res[2]["x"], res[1]["x"], rtol=0, atol=1e-10)
    assert res[1]["body_forces"][-1][0][0] == pytest.approx(-0.3 * 640.0, rel=1e-6)  # mu N on the base


def test_footing_with_fbar_plasticity_and_friction_on_2_ranks(tmp_path):
    """examples/strip_footing (von Mises, F-bar: cells couple their GIMPs; mu = 1: slip, the
    line-search retries), 4 increments: the same forces, positions and Newton history. The
    penalty 5x the GIMP stiffness, as in tests/test_footing.py's slipping footing."""
    def edit(data):
        data["Rigid body"].update({"prescribed displacement z": -0.016, "friction coefficient": 1.0,
                                   "normal penalty factor": 5.0})
        data["Solver"]["number of increments"] = 4
    res = run_example(tmp_path, "strip_footing", edit)
    np.testing.assert_allclose(res[2]["body_forces"], res[1]["body_forces"], rtol=1e-9)
    np.testing.assert_allclose(res[2]["x"], res[1]["x"], rtol=0, atol=1e-12)
    assert [len(e) for e in res[2]["errors"]] == [len(e) for e in res[1]["errors"]]


def test_migration_keeps_every_gimp_once(tmp_path):
    inp = write_input(tmp_path, larger_variant)
    for n in (2, 3):
        proc = mpirun(n, HERE / "migration.py", inp)
        assert proc.stdout.startswith("OK")


def test_errors_end_every_rank_with_one_message(tmp_path):
    bad = write_input(tmp_path / "bad", lambda d: d["Mesh"].update({"dx refined": -0.4}))
    cmd = [MPIRUN, "-n", "2", "--oversubscribe", sys.executable, "-m", "mpmx", "run", str(bad)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 2
    assert proc.stderr.count("Mesh.dx refined") == 1 and "Traceback" not in proc.stderr
    stuck = write_input(tmp_path / "stuck", lambda d: d["Solver"].update(
        {"number of increments": 2, "max iterations": 1, "max increment cuts": 1}))
    cmd[-1] = str(stuck)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 3
    assert proc.stderr.count("did not converge") == 1 and "Traceback" not in proc.stderr


def test_iterative_solver_gives_the_direct_answer(tmp_path, tutorial_run):
    import mpmx

    path = write_input(tmp_path, lambda d: d["Solver"].update({"linear solver": "cg-gamg"}))
    res = mpmx.run(path, quiet=True)
    assert res.avg_stress_zz == pytest.approx(tutorial_run.avg_stress_zz, rel=1e-8)
    assert [h.iterations for h in res.increments] == [h.iterations for h in tutorial_run.increments]


def test_geometric_multigrid_on_2_ranks_gives_the_serial_answer(tmp_path):
    """cg-gmg on 2 ranks (the coarse levels' nodes owned by the ranks of the fine nodes below
    them, ILU(0) per rank in the smoother): the serial run's answer and Newton history."""
    from test_multigrid import cube16

    res = run_all(tmp_path, lambda d: (cube16(d), d["Solver"].update({"linear solver": "cg-gmg"})), (1, 2))
    for a, b in zip(res[2]["summary"], res[1]["summary"]):
        assert abs(a - b) <= 1e-8 * abs(b), (res[2]["summary"], res[1]["summary"])
    assert res[2]["count"] == res[1]["count"] and res[2]["gids"] == res[1]["gids"]
    # the same Newton iterations; cg-gmg's steps are inexact (at most 1e-8 of the true
    # residual), and where each one ends depends on the smoother (the ranks' additive Schwarz
    # ILU(0) or one ICC(0)): the errors between differ by up to a fifth (the second of the
    # first increment: 5.32e-4 on 2 ranks, 6.26e-4 in serial, 5.30e-4 with exact steps; with
    # two grid levels instead of three, before 25 Dec 2026, 5.31e-4 and 5.48e-4: a residual of
    # 1e-8 bounds the error of a penalty-stiffened system loosely); the answer (above) by 1e-8
    for e, f in zip(res[2]["errors"], res[1]["errors"], strict=True):
        assert len(e) == len(f)
        assert np.allclose(e, f, rtol=0.25, atol=1e-8), (e, f)
    serial, two = res[1]["solver"], res[2]["solver"]
    assert serial["kind"] == two["kind"] == "cg-gmg" and serial["solves"] == two["solves"]
    assert serial["krylov_iterations"] <= 10 * serial["solves"], serial
    # additive Schwarz (overlap 1) smooths about as well as one ILU(0); block Jacobi without
    # the overlap took 48 iterations here where the serial run takes 27 (the 32^3 cube: 208
    # against 28)
    assert two["krylov_iterations"] <= 1.25 * serial["krylov_iterations"], (two, serial)


def test_the_near_couplings_smoother_on_2_and_3_ranks():
    """tests/mpi/near_smoother.py: under mpirun the finest smoother's additive Schwarz blocks
    are those of the near couplings (a quarter of the wide pattern's entries), made once per
    pattern, and cg-gmg still solves each matrix to 1e-9 of scipy's answer, in as many Krylov
    iterations as in serial (8 for the two solves on 1, 2 and 3 ranks)."""
    for n in (2, 3):
        ok, iterations, share = mpirun(n, HERE / "near_smoother.py").stdout.split()
        assert ok == "OK" and int(iterations) <= 10 and 0.2 < float(share) < 0.3, (n, iterations, share)


def test_a_direct_solve_whose_fixed_dofs_change_on_one_rank():
    """tests/mpi/fixed_couplings.py: mumps factorises a copy without the fixed dofs' couplings;
    when the fixed dofs change on the last rank alone (the pattern the same), every rank makes
    the copy anew (numeric only for the third solve alone) and each solve is exact."""
    for n in (2, 3):
        ok, numeric_only = mpirun(n, HERE / "fixed_couplings.py", timeout=120).stdout.split()
        assert ok == "OK" and int(numeric_only) == 1, (n, numeric_only)


def pressed_sphere(d):
    """bench/newton_cost.py's sphere on 10^3 cells (3,993 dofs): meshes/sphere.stl pressed
    0.03 m in 3 increments into a Hencky block on rollers, cg-gmg. Its GIMPs straddle cell
    faces in all three directions (a wide pattern: the finest smoother takes the near
    couplings)."""
    d["Mesh"].update({"domain size x": 1.0, "domain size y": 1.0, "domain size z": 1.0, "dx refined": 0.1})
    d["Initial GIMP distribution"] = {"Initial GIMP distribution x": 1.0, "Initial GIMP distribution y": 1.0,
                                      "Initial GIMP distribution z": 0.8}
    d["Boundary conditions"] = {p: "roller" for p in ("neg x-plane", "pos x-plane", "neg y-plane",
                                                      "pos y-plane", "neg z-plane")}
    d["Material"] = {"number of layers": 1, "layers": [{"type": "Hencky",
                     "assigned material properties": {"E": 1.0e6, "nu": 0.3}}]}
    d["Rigid body"] = {"geometry": "sphere.stl", "prescribed displacement z": -0.03, "normal penalty factor": 50}
    d["Solver"] = {"solve type": "static", "number of increments": 3, "linear solver": "cg-gmg"}
    d["Output Data"] = {"vtu data": "no", "vtk data": "no"}


def test_pressed_sphere_with_the_near_smoother_on_2_ranks(tmp_path):
    """The finest smoother on the near couplings, in serial (one ICC(0)) and on 2 ranks
    (additive Schwarz blocks of it, GMRES): the same forces and positions and Newton
    iterations, about as many Krylov iterations."""
    res = run_all(tmp_path, pressed_sphere, (1, 2))
    scale = np.abs(res[1]["body_forces"]).max()
    np.testing.assert_allclose(res[2]["body_forces"], res[1]["body_forces"], rtol=1e-8, atol=1e-9 * scale)
    np.testing.assert_allclose(res[2]["x"], res[1]["x"], rtol=0, atol=1e-10)
    assert [len(e) for e in res[2]["errors"]] == [len(e) for e in res[1]["errors"]]
    serial, two = res[1]["solver"], res[2]["solver"]
    assert two["krylov_iterations"] <= 1.5 * serial["krylov_iterations"], (two, serial)


def test_restart_on_two_ranks_is_bit_for_bit(tmp_path):
    """A restart on 2 ranks finishes as the uninterrupted run, bit for bit. With the multigrid
    solver: parallel MUMPS schedules its tasks by the ranks' load at run time, so that two
    identical mpirun runs with the exact direct solver differ at round-off now and then (2 of
    16 runs of this case on 2 ranks, 25 Dec 2026: 2e-12 in one Newton error, 5e-15 of sigma_zz;
    cg-gmg: 16 of 16 the same)."""
    def edit(d):
        larger_variant(d)
        d["Output Data"]["checkpoint every"] = 2
        d["Solver"]["linear solver"] = "cg-gmg"
    inp = write_input(tmp_path, edit)
    mpirun(2, HERE / "run_case.py", inp, tmp_path / "full", tmp_path / "full.json")
    shutil.copytree(tmp_path / "full", tmp_path / "again")
    (tmp_path / "again" / "cube_summary.csv").unlink()
    mpirun(2, HERE / "run_case.py", inp, tmp_path / "again", tmp_path / "again.json",
           tmp_path / "again" / "checkpoint_2")
    full = json.loads((tmp_path / "full.json").read_text())
    again = json.loads((tmp_path / "again.json").read_text())
    # bit for bit: the partition is deterministic (mpmx.fem.background.slab_partitioner)
    assert again["summary"] == full["summary"] and again["szz"] == full["szz"]
    assert again["errors"] == full["errors"] and again["gids"] == full["gids"]
    # a checkpoint is for the rank count that wrote it
    cmd = [MPIRUN, "-n", "1", sys.executable, "-m", "mpmx", "run", str(inp), "--restart",
           str(tmp_path / "again" / "checkpoint_2")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 2 and "mpirun -n 2" in proc.stderr


def test_a_bug_on_one_rank_ends_every_rank_at_once(tmp_path):
    """A ValueError on rank 1 only: no rank waits in a collective; rank 1's traceback is shown
    (and the run is not retried or cut as a convergence failure, exit 3)."""
    inp = write_input(tmp_path)
    cmd = [MPIRUN, "-n", "2", "--oversubscribe", sys.executable, str(HERE / "rank_failure.py"),
           str(inp), str(tmp_path / "out")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=ENV)
    assert proc.returncode not in (0, 3), proc.stderr[-3000:]
    assert "ValueError: operands could not be broadcast together (injected)" in proc.stderr
    assert "did not converge" not in proc.stderr + proc.stdout


def test_a_singular_matrix_ends_every_rank_with_one_message(tmp_path):
    """No rigid body, nothing holding the cube in z: on 2 ranks too, exit 2 naming the mode."""
    def floating(d):
        del d["Rigid body"]
        d["Boundary conditions"] = {"x dof": "fixed", "y dof": "fixed"}
        d["Material"]["layers"][0]["assigned material properties"]["density"] = 1000.0
        d["Solver"].update({"gravity z": -9.81, "number of increments": 2})
        d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    cmd = [MPIRUN, "-n", "2", "--oversubscribe", sys.executable, "-m", "mpmx", "run", "-q",
           str(write_input(tmp_path, floating))]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert proc.stderr.count("the Newton matrix is singular") == 1 and "Traceback" not in proc.stderr
    assert "not restrained: translation in z; check the Boundary conditions" in proc.stderr


def test_dynamic_run_on_2_ranks_gives_the_serial_answer(tmp_path):
    """The free-vibration bar (its 10 cells along z split over the ranks, so the mass, the
    projection and the inertia cross the partition) for 40 steps."""
    def edit(d):
        d["Stages"][2]["final time"] = 0.041
    example = Path(__file__).resolve().parents[1] / "examples" / "free_vibration" / "input_data.json"
    data = json.loads(example.read_text())
    data["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    edit(data)
    inp = tmp_path / "input_data.json"
    inp.write_text(json.dumps(data))
    res = {}
    for n in (1, 2):
        mpirun(n, HERE / "run_case.py", inp, tmp_path / f"out{n}", tmp_path / f"res{n}.json")
        res[n] = json.loads((tmp_path / f"res{n}.json").read_text())
    one, two = res[1], res[2]
    assert one["gids"] == two["gids"]
    u1, u2 = np.array(one["x"]), np.array(two["x"])
    assert np.max(np.abs(u1 - u2)) <= 1e-12  # [m]; the displacements are ~3e-4 m
    v1, v2 = np.array(one["velocity"]), np.array(two["velocity"])
    assert np.max(np.abs(v1)) > 1e-3
    assert np.max(np.abs(v1 - v2)) <= 1e-8 * np.max(np.abs(v1))
    e1, e2 = np.array(one["dynamics"]["total_energy"]), np.array(two["dynamics"]["total_energy"])
    assert np.allclose(e1, e2, rtol=1e-9, atol=0)
    assert [len(e) for e in one["errors"]] == [len(e) for e in two["errors"]]


def test_dropped_plate_on_2_ranks_gives_the_serial_answer(tmp_path):
    """The free plate dropped onto the elastic block (dynamic contact, ``energy conserving``:
    the discrete-gradient force from the corners' start and end gaps, acting as an impulse;
    30 steps, contact from the 11th): the same plate velocity, contact forces and energies."""
    from conftest import drop_plate_input

    inp = drop_plate_input(tmp_path, (10.0, 0.002, 30, 100.0), **{"contact integration": "energy conserving"})
    res = run_ranks(tmp_path, inp, (1, 2))
    one, two = res[1], res[2]
    F1, F2 = np.array(one["body_forces"]), np.array(two["body_forces"])
    assert np.max(np.abs(F1)) > 2000.0  # [N]: it hit the block
    assert np.max(np.abs(F1 - F2)) <= 1e-8 * np.max(np.abs(F1))
    e1, e2 = np.array(one["dynamics"]["total_energy"]), np.array(two["dynamics"]["total_energy"])
    assert np.allclose(e1, e2, rtol=1e-8, atol=0)
    v1, v2 = np.array(one["velocity"]), np.array(two["velocity"])
    assert np.max(np.abs(v1 - v2)) <= 1e-8 * np.max(np.abs(v1))


def test_restart_of_a_dynamic_run_on_two_ranks_is_bit_for_bit(tmp_path):
    example = Path(__file__).resolve().parents[1] / "examples" / "free_vibration" / "input_data.json"
    data = json.loads(example.read_text())
    data["Output Data"] = {"vtu data": "no", "vtk data": "no", "checkpoint every": 15}
    data["Stages"][2]["final time"] = 0.03
    inp = tmp_path / "input_data.json"
    inp.write_text(json.dumps(data))
    mpirun(2, HERE / "run_case.py", inp, tmp_path / "full", tmp_path / "full.json")
    mpirun(2, HERE / "run_case.py", inp, tmp_path / "full", tmp_path / "again.json",
           tmp_path / "full" / "checkpoint_15")
    full = json.loads((tmp_path / "full.json").read_text())
    again = json.loads((tmp_path / "again.json").read_text())
    for key in ("x", "velocity", "acceleration"):
        assert full[key] == again[key], key
    assert full["dynamics"] == again["dynamics"]
