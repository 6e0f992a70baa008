"""Increments that fail are halved and retried; a final failure exits 3 and keeps what was written."""
import subprocess
import sys

import meshio
import pytest

import mpmx
from conftest import write_input


def test_cut_increments_reach_the_same_elastic_state(tmp_path, tutorial_run):
    # one increment of the whole 0.2 m does not converge in 3 iterations: it is cut and regrown
    path = write_input(tmp_path, lambda d: d["Solver"].update(
        {"number of increments": 1, "max iterations": 3}))
    res = mpmx.run(path, quiet=True)
    assert sum(h.cuts for h in res.history) >= 1
    assert res.history[-1].time == 1.0
    assert res.min_rb_pos == pytest.approx(tutorial_run.min_rb_pos, abs=1e-12)
    # hyperelastic and frictionless: the final state does not depend on the load path
    assert res.avg_stress_zz == pytest.approx(tutorial_run.avg_stress_zz, rel=1e-8)
    assert res.final_height == pytest.approx(tutorial_run.final_height, rel=1e-10)


def test_final_failure_exits_3_and_keeps_written_files(tmp_path):
    path = write_input(tmp_path, lambda d: d["Solver"].update(
        {"number of increments": 2, "max iterations": 1, "max increment cuts": 2}))
    proc = subprocess.run([sys.executable, "-m", "mpmx", "run", str(path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 3, proc.stderr
    assert "did not converge" in proc.stderr and "minimum increment" in proc.stderr
    assert "largest residual" in proc.stderr and " in z at the node (" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    out = tmp_path / "output"
    # the initial state was written and is intact; nothing half-written is left behind
    mesh = meshio.read(out / "mpDataV_0.vtu")
    assert len(mesh.cells[0].data) == 64
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    assert not (out / "cube_summary.csv").exists()
