"""The octree mesh under mpirun (issue 14, mpmx/octree_parallel.py): serial and 2 / 3 ranks give
the same answer, with refinement and GIMP splitting during the run, and on the uniform octree;
a failure on one rank ends every rank."""
import json
import subprocess
import sys

import meshio
import numpy as np
import pytest

from conftest import pressed_block, write_input
from test_parallel import ENV, MPIRUN, larger_variant, run_ranks

pytestmark = pytest.mark.skipif(MPIRUN is None, reason="no mpirun")

#: relative agreement asked of N ranks against 1 (issue 14)
RTOL = 1e-8
#: round-off of a Newton error |r| / |f| between rank counts
ERROR_FLOOR = 1e-11


def relative(a, b) -> float:
    """max |a - b| / max |b| over the arrays."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = np.abs(b).max()
    return float(np.abs(a - b).max() / scale) if scale > 0 else float(np.abs(a - b).max())


def assert_same(res, ref):
    """The same GIMPs (ids, count, volume), summary row, forces, positions and Newton history."""
    assert res["count"] == ref["count"] and res["gids"] == ref["gids"]
    assert res["volume"] == pytest.approx(ref["volume"], rel=1e-12)
    assert relative(res["summary"][1:3], ref["summary"][1:3]) <= RTOL
    assert relative(res["force"], ref["force"]) <= RTOL
    assert relative(res["x"], ref["x"]) <= RTOL
    assert relative(res["szz"], ref["szz"]) <= RTOL
    assert [len(e) for e in res["errors"]] == [len(e) for e in ref["errors"]]
    # an error is |r| / |f|: the solves' round-off (other pivots, measured up to 4e-13) is on
    # that scale, whatever the error
    for e, f in zip(res["errors"], ref["errors"]):
        assert np.all(np.abs(np.subtract(e, f)) <= RTOL * np.abs(f) + ERROR_FLOOR), (e, f)


def test_refined_run_on_1_2_3_ranks_gives_the_serial_answer(tmp_path):
    """Refinement around a pressing sphere, GIMPs split every increment on every rank: the split
    GIMPs get the serial ids, and the forces, stresses, positions, Newton history, the leaves'
    fill and the nodal displacement in Octree_<n>.vtu (written once) are the serial ones."""
    from mpi4py import MPI

    import mpmx
    from mpmx.octree_model import build_octree_model

    inp = pressed_block(tmp_path / "input")
    born = build_octree_model(mpmx.load_config(inp), MPI.COMM_SELF).state.size
    res = run_ranks(tmp_path, inp, (1, 2, 3))
    assert res[1]["count"] > born + 500 and max(res[1]["gids"]) == res[1]["count"] - 1  # splits
    assert res[1]["force"][-1][2] < 0.0
    for n in (2, 3):
        assert_same(res[n], res[1])
    one, three = (meshio.read(tmp_path / f"out{n}" / "Octree_3.vtu") for n in (1, 3))
    for key in ("fill fraction", "level"):
        assert relative(three.cell_data[key][0], one.cell_data[key][0]) <= RTOL
    assert relative(three.point_data["displacement"], one.point_data["displacement"]) <= RTOL
    fill, size = three.cell_data["fill fraction"][0], three.cell_data["cell size"][0]
    assert np.sum(fill * size**3) == pytest.approx(res[3]["volume"], rel=1e-12)  # every rank's GIMPs
    assert len(list((tmp_path / "out3").glob("Octree_*.vtu"))) == 4


def test_uniform_octree_on_3_ranks_gives_the_serial_answer(tmp_path):
    """``"uniform"``: the 8^3 straddling block of tests/test_parallel.py (cut leaves, ghost faces,
    lateral expansion) on the octree path, 2 increments, on 1 and 3 ranks."""
    def edit(d):
        larger_variant(d)
        d["Mesh"]["adaptivity"] = "uniform"
        d["Solver"]["number of increments"] = 2
        d["Output Data"] = {"vtu data": "no", "vtk data": "no", "text data": "contact cube"}
    res = run_ranks(tmp_path, write_input(tmp_path / "input", edit), (1, 3))
    assert res[1]["count"] == 11 * 9 * 10
    assert_same(res[3], res[1])
    rows = (tmp_path / "out3" / "cube_summary.csv").read_text().splitlines()
    assert len(rows) == 2  # written once, by rank 0


def test_a_gimp_leaving_the_mesh_on_one_rank_ends_every_rank_with_one_message(tmp_path):
    """The block of the refined run filling the domain in x, on rollers at +y, nu = 0.45: the
    GIMPs bulging out at +x are rank 1's alone; the other rank does not wait in a collective,
    the increment is retried on both and the run ends with exit 3 and one message."""
    path = pressed_block(tmp_path)
    d = json.loads(path.read_text())
    d["Mesh"]["domain size x"] = 0.2
    d["Boundary conditions"]["pos y-plane"] = "roller"
    d["Material"]["layers"][0]["assigned material properties"]["nu"] = 0.45
    d["Solver"].update({"number of increments": 2, "max increment cuts": 0})
    d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    path.write_text(json.dumps(d))
    proc = subprocess.run([MPIRUN, "-n", "2", "--oversubscribe", sys.executable, "-m", "mpmx", "run", "-q",
                           str(path)], capture_output=True, text=True, timeout=300, env=ENV)
    assert proc.returncode == 3, proc.stderr[-3000:]
    assert proc.stderr.count("left the background mesh") == 1 and "(rank 1)" in proc.stderr
    assert "Traceback" not in proc.stderr
