"""The tutorial: a cube compressed 25 % by a rigid cube against the Hencky solution."""
import csv

import meshio
import numpy as np
import pytest

import mpmx
from conftest import write_input

E, L0, DZ = 1.0e6, 0.8, -0.2


def hencky(height):
    return E * np.log(height / L0) * L0 / height


def test_mean_stress_matches_hencky(tutorial_run):
    r = tutorial_run
    analytic = hencky(L0 + DZ)  # -3.836e5 Pa
    assert analytic == pytest.approx(-3.836e5, rel=1e-3)
    assert abs(r.avg_stress_zz / analytic - 1) < 0.03
    # the mean is the Hencky value at the simulated height (only the penalty overlap differs)
    assert abs(r.avg_stress_zz / hencky(r.final_height) - 1) < 0.005


def test_stress_is_uniform_and_overlap_small(tutorial_run):
    r = tutorial_run
    szz = r.state.sigma[:, 2, 2]
    assert np.max(np.abs(szz / r.avg_stress_zz - 1)) < 0.01
    overlap = r.final_height - r.min_rb_pos
    assert 0 < overlap < 0.01 * (L0 + DZ)
    assert r.min_rb_pos == pytest.approx(L0 + DZ, abs=1e-12)
    # lateral stresses vanish for nu = 0; volumes follow the stretch
    assert np.max(np.abs(r.state.sigma[:, 0, 0])) < 1e-6 * abs(r.avg_stress_zz)
    assert r.state.v.sum() == pytest.approx(0.64 * r.final_height, rel=1e-9)


def test_newton_converges_quadratically(tutorial_run):
    hist = tutorial_run.increments
    assert len(hist) == 20 and all(h.cuts == 0 for h in hist)
    for h in hist:
        e = h.errors
        assert e[-1] < 1e-9
        assert h.iterations <= 4
        # quadratic: each error below a constant times the square of the previous one, or at
        # the round-off floor of the residual (about 1e-11 here: from the predicted start the
        # second error is 7.5e-7 and the third 8.6e-12, not 5.6e-12; with the factorisation
        # of the free dofs' graph alone 1.08e-6 and 1.27e-11, not 1.16e-11). A linear rate
        # would leave 1e-7 or more after 1e-6.
        for prev, nxt in zip(e[1:], e[2:]):
            assert nxt < max(10.0 * prev**2, 2e-11), e


def test_summary_csv_and_output_files(tutorial_run):
    r = tutorial_run
    out = r.output_dir
    rows = list(csv.reader(open(out / "cube_summary.csv")))
    assert rows[0] == ["pen_factor", "final_height", "avg_stress_zz", "min_rb_pos"]
    assert rows[1][0] == "1000"
    assert [float(v) for v in rows[1][1:]] == [r.final_height, r.avg_stress_zz, r.min_rb_pos]
    for series, ext in (("Octree", "vtu"), ("mpDataV", "vtu"), ("rbData", "vtk")):
        assert [p.name for p in r.files[series]] == [f"{series}_{n}.{ext}" for n in range(21)]
        assert (out / f"{series}.pvd").exists()
    gimps = meshio.read(out / "mpDataV_20.vtu")
    assert len(gimps.cells[0].data) == 64
    assert np.isclose(gimps.points[:, 2].max(), r.final_height)
    stress = gimps.cell_data["cauchy stress"][0].reshape(-1, 3, 3)
    assert np.allclose(stress[:, 2, 2], r.state.sigma[:, 2, 2])
    body = meshio.read(out / "rbData_20.vtk")
    assert body.points[:, 2].min() == pytest.approx(r.min_rb_pos)
    mesh = meshio.read(out / "Octree_20.vtu")
    active = mesh.cell_data["Sim active"][0]
    assert len(active) == 8 and active.all()  # the top cells are partly filled, still active
    fill = mesh.cell_data["fill fraction"][0]
    assert np.allclose(np.sort(fill), [0.5] * 4 + [1.0] * 4, atol=0.01)


def test_error_falls_as_penalty_rises(tmp_path):
    analytic = hencky(L0 + DZ)
    errors, overlaps = [], []
    for pf in (50, 1000, 1e4):
        def edit(d, pf=pf):
            d["Rigid body"]["normal penalty factor"] = pf
        res = mpmx.run(write_input(tmp_path / f"pf{pf}", edit), quiet=True)
        errors.append(abs(res.avg_stress_zz / analytic - 1))
        overlaps.append(res.final_height - res.min_rb_pos)
    assert errors[0] > errors[1] > errors[2]
    assert overlaps[0] > overlaps[1] > overlaps[2] > 0
    # penalty error ~ 1 / p_f
    assert errors[0] / errors[1] == pytest.approx(1000 / 50, rel=0.1)


def test_summary_rows_append(tmp_path):
    path = write_input(tmp_path, lambda d: d["Solver"].update({"number of increments": 4}))
    mpmx.run(path, quiet=True)
    mpmx.run(path, quiet=True)
    rows = list(csv.reader(open(tmp_path / "output" / "cube_summary.csv")))
    assert len(rows) == 3 and rows[0][0] == "pen_factor" and rows[1] == rows[2]


def test_gimp_tables_and_rigid_body_reaction(tmp_path):
    """mpData_<n>.csv holds one row per GIMP; rigid_body.csv the reaction per increment, which
    equals the mean stress times the loaded area; the force plot leaves the caller's matplotlib
    backend alone (a notebook's stays)."""
    import matplotlib

    path = write_input(tmp_path, lambda d: (d["Output Data"].update({"csv data": "yes"}),
                                            d["Solver"].update({"number of increments": 4})))
    backend = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        res = mpmx.run(path, quiet=True)
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(backend)
    out = res.output_dir
    table = np.genfromtxt(out / "mpData_4.csv", delimiter=",", names=True)
    assert len(table) == 64
    st = res.state
    assert np.array_equal(table["id"], st.gid) and np.array_equal(table["sigma_zz"], st.sigma[:, 2, 2])
    assert np.allclose(table["uz"], st.x[:, 2] - st.X0[:, 2], rtol=0, atol=1e-15)
    # the elastic log strain of the Hencky model: eps_zz = ln(stretch), eps_xx = 0
    assert np.allclose(table["eps_e_zz"], np.log(st.F[:, 2, 2]), atol=1e-12)
    assert np.allclose(table["eps_e_xx"], 0.0, atol=1e-12)
    rb = np.genfromtxt(out / "rigid_body.csv", delimiter=",", names=True)
    assert rb["increment"].tolist() == [1, 2, 3, 4]
    assert rb["displacement_z"][-1] == pytest.approx(-0.2)
    # the rigid body is pushed back up by sigma_zz times the 0.8 x 0.8 m top face
    assert rb["force_z"][-1] == pytest.approx(-res.avg_stress_zz * 0.64, rel=1e-6)
    # ... through the triangles of its bottom face, as written in its VTK file
    body = meshio.read(out / "rbData_4.vtk")
    per_triangle = body.cell_data["contact_force"][0]
    assert per_triangle.sum(axis=0) == pytest.approx([0, 0, rb["force_z"][-1]], abs=1e-6 * rb["force_z"][-1])
    centres = body.points[body.cells[0].data].mean(axis=1)
    loaded = np.abs(per_triangle[:, 2]) > 0
    assert np.allclose(centres[loaded, 2], body.points[:, 2].min())  # only the bottom face
    assert (out / "rigid_body.png").stat().st_size > 1000


def test_the_run_notes_the_deprecated_load_type(tmp_path, capsys):
    """The tutorial's "load type" still runs (the same summary) and the log says it is ignored;
    without it, no note."""
    import json

    import mpmx
    from conftest import write_input

    res = mpmx.run(write_input(tmp_path / "with", lambda d: d["Solver"].update({"number of increments": 1})))
    out = capsys.readouterr().out
    assert "note: Solver.load type: 'rigid body displacement' is deprecated and ignored" in out
    res_without = mpmx.run(write_input(tmp_path / "without", lambda d: (
        d["Solver"].pop("load type"), d["Solver"].update({"number of increments": 1}))))
    assert "load type" not in capsys.readouterr().out
    assert json.dumps(res_without.summary) == json.dumps(res.summary)
