"""Checkpoint and restart: bit for bit the uninterrupted run; killed runs leave complete files."""
import filecmp
import json
import shutil
import signal
import subprocess
import sys
import time

import meshio
import numpy as np
import pytest

import mpmx
from conftest import write_input


def checkpointed(d):
    d["Output Data"]["checkpoint every"] = 5


def truncate_to(folder, n):
    """Make ``folder`` look like a run killed after increment ``n``."""
    for p in folder.iterdir():
        stem = p.stem.rsplit("_", 1)
        if p.suffix in (".vtu", ".vtk") and len(stem) == 2 and int(stem[1]) > n:
            p.unlink()
    (folder / "cube_summary.csv").unlink()


def test_restart_is_bit_for_bit(tmp_path):
    path = write_input(tmp_path / "a", checkpointed)
    full = mpmx.run(path, quiet=True)
    out = full.output_dir
    assert sorted(p.name for p in out.glob("checkpoint_*")) == ["checkpoint_10", "checkpoint_15", "checkpoint_5"]
    meta = json.loads((out / "checkpoint_10" / "meta.json").read_text())
    assert meta["increment"] == 10 and meta["time"] == pytest.approx(0.5)

    shutil.copytree(tmp_path / "a", tmp_path / "b")
    truncate_to(tmp_path / "b" / "output", 10)
    again = mpmx.run(tmp_path / "b" / "input_data.json", quiet=True,
                     restart=tmp_path / "b" / "output" / "checkpoint_10")
    assert again.summary == full.summary  # exactly
    assert [h.errors for h in again.increments] == [h.errors for h in full.increments]
    a, b = meshio.read(out / "mpDataV_20.vtu"), meshio.read(tmp_path / "b" / "output" / "mpDataV_20.vtu")
    for name in ("cauchy stress", "displacement", "volume"):
        assert np.array_equal(a.cell_data[name][0], b.cell_data[name][0])
    for pvd in ("Octree.pvd", "mpDataV.pvd", "rbData.pvd"):
        assert filecmp.cmp(out / pvd, tmp_path / "b" / "output" / pvd, shallow=False)
    assert (out / "cube_summary.csv").read_text() == (tmp_path / "b" / "output" / "cube_summary.csv").read_text()


def test_restart_refuses_another_problem(tmp_path):
    path = write_input(tmp_path, checkpointed)
    mpmx.run(path, quiet=True)
    other = write_input(tmp_path, lambda d: (checkpointed(d), d["Rigid body"].update(
        {"normal penalty factor": 50})), name="other.json")
    proc = subprocess.run([sys.executable, "-m", "mpmx", "run", str(other), "--restart",
                           str(tmp_path / "output" / "checkpoint_5")], capture_output=True, text=True)
    assert proc.returncode == 2 and "different problem" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "mpmx", "run", str(path), "--restart",
                           str(tmp_path / "nowhere")], capture_output=True, text=True)
    assert proc.returncode == 2 and "not a readable mpmx checkpoint" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_sigterm_leaves_only_complete_files(tmp_path):
    path = write_input(tmp_path, lambda d: d["Solver"].update({"number of increments": 400}))
    proc = subprocess.Popen([sys.executable, "-m", "mpmx", "run", str(path), "--quiet"],
                            stderr=subprocess.PIPE, text=True)
    out = tmp_path / "output"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.glob("mpDataV_*.vtu"))) < 5:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "interrupted" in err and "Traceback" not in err
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    files = sorted(out.glob("mpDataV_*.vtu"))
    assert 5 <= len(files) < 401
    for f in files:
        assert len(meshio.read(f).cells[0].data) == 64


def test_restart_with_stages_and_friction_is_bit_for_bit(tmp_path):
    """examples/sliding_block restarted in its push stage: the corners' friction forces and
    slip flags come back from the checkpoint, so the rest of the run is the same bit for bit."""
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "sliding_block" / "input_data.json"
    data = json.loads(example.read_text())
    data["Output Data"] = {"vtu data": "no", "vtk data": "no", "checkpoint every": 6}
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "input_data.json").write_text(json.dumps(data))
    full = mpmx.run(tmp_path / "a" / "input_data.json", quiet=True)
    ckpt = sorted((tmp_path / "a" / "output").glob("checkpoint_*"))[0]
    meta = json.loads((ckpt / "meta.json").read_text())
    assert 1.0 < meta["time"] < 2.0  # inside the push stage, the block sliding
    assert list(ckpt.glob("friction_0.npz"))
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    again = mpmx.run(tmp_path / "b" / "input_data.json", quiet=True,
                     restart=tmp_path / "b" / "output" / ckpt.name)
    assert np.array_equal(again.state.x, full.state.x)
    assert np.array_equal(again.increments[-1].body_forces, full.increments[-1].body_forces)
    assert [h.errors for h in again.increments] == [h.errors for h in full.increments]


def test_restart_goes_on_with_the_solver_the_run_switched_to(tmp_path, monkeypatch):
    """CG with AMG that meets an indefinite matrix switches to GMRES for the rest of the run
    (the pressed icosphere's 19th Newton matrix); the checkpoints after the switch keep it, so
    that the restarted run is the uninterrupted one bit for bit (it went on with CG before)."""
    from petsc4py import PETSc

    from mpmx.fem.linear import LinearSolver

    def edit(d):
        checkpointed(d)
        d["Solver"]["linear solver"] = "cg-gamg"
        d["Output Data"].update({"vtu data": "no", "vtk data": "no"})
    path = write_input(tmp_path / "a", edit)
    solve, calls = LinearSolver._solve, []

    def indefinite_once(self, A, rhs, x, fixed):  # the 8th solve (increment 3) "meets" an indefinite matrix
        calls.append(self.ksp.getType())
        if len(calls) == 8:
            return PETSc.KSP.ConvergedReason.DIVERGED_INDEFINITE_MAT
        return solve(self, A, rhs, x, fixed)
    monkeypatch.setattr(LinearSolver, "_solve", indefinite_once)
    full = mpmx.run(path, quiet=True)
    monkeypatch.undo()
    assert calls[7] == "cg" and calls[8] == "gmres" and calls[-1] == "gmres"
    assert full.solver["kind"] == "cg-gamg"
    meta = json.loads((full.output_dir / "checkpoint_10" / "meta.json").read_text())
    assert meta["solver"] == {"kind": "cg-gamg", "symmetric": False, "fallback": None}

    shutil.copytree(tmp_path / "a", tmp_path / "b")
    truncate_to(tmp_path / "b" / "output", 10)
    again = mpmx.run(tmp_path / "b" / "input_data.json", quiet=True,
                     restart=tmp_path / "b" / "output" / "checkpoint_10")
    assert [h.errors for h in again.increments] == [h.errors for h in full.increments]
    assert again.summary == full.summary
