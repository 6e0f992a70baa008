"""Free rigid-body dofs solved with the MPM body (issue 16, part B).

* the coupled Newton matrix (MPM and body dofs, every coupling block, friction with the slip
  against the turning body point and the stored tangential force turning with it, the weight's
  moment, the Newmark inertia) against central differences of the residual, and that it
  fails without the rotation's Jacobian;
* a free block settles where its weight is carried, at the Hencky height; an eccentric
  footing tilts toward its load; tilted gravity: stick below the friction angle, no static
  solution above; mixed prescribed rotation and free translation;
* restart bit for bit, mpirun -n 2 = serial, the search margin, bad input (exit 2).
"""
import numpy as np
import pytest

from conftest import deformed_model, drop_plate_input, offset_block, residual_fd_error, write_input
from mpmx.config import load_config
from mpmx.log import RunLog
from mpmx.simulation import setup_step

FREE6 = {f"{a} dof": "free" for a in "xyz"} | {f"{a} rotation dof": "free" for a in "xyz"}


def free_plate_model(tmp_path, mu):
    """test_tangent's straddling model, its plate free in all 6 dofs (mass 80 kg, its centre of
    rotation off its centroid so that its weight has a moment), with friction ``mu``."""
    import trimesh

    plate = trimesh.creation.box(extents=(2.0, 2.0, 0.5))
    plate.apply_translation((0.5, 0.5, 1.0))
    plate.export(tmp_path / "plate.stl")

    def edit(d):
        d["Rigid body"] = {"geometry": "plate.stl", "normal penalty factor": 1000,
                           "friction coefficient": mu, "tangential penalty factor": 300,
                           "mass": 80.0, "centre of rotation x": 0.6, "centre of rotation y": 0.4,
                           "centre of rotation z": 0.8, **FREE6}
        offset_block(d)
        d["Solver"]["gravity z"] = -9.81
        d["Solver"].pop("load type")
    return deformed_model(tmp_path, edit)


@pytest.mark.parametrize("mu", [0.0, 0.4])
def test_coupled_tangent_matches_finite_difference(tmp_path, mu):
    model = free_plate_model(tmp_path, mu)
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    n = system.n_mpm
    assert system.num_dofs == n + 6 and not np.isin(np.arange(n, n + 6), setup.fixed).any()
    rng = np.random.default_rng(5)
    free = np.setdiff1d(np.arange(system.num_dofs), setup.fixed)
    du = np.zeros(system.num_dofs)
    du[free] = 1e-3 * rng.normal(size=free.size)
    du[n:n + 6] = [2e-3, -1e-3, -0.03, 0.012, -0.008, 0.02]  # pressed in, turned
    if mu > 0:  # stored tangential forces, turned with the body in each evaluation
        system._f_T_base[:] = 2e6 * rng.normal(size=system._f_T_base.shape)
    r, f_int, f_ext, K, _, contact = system.evaluate(du)
    assert contact.active.sum() >= 40
    if mu > 0:
        a = contact.active
        assert 10 < contact.slip[a].sum() < a.sum() - 10  # stick and slip
    # the body residual is the contact force and torque against the weight and its moment
    W = np.array([0.0, 0.0, -80.0 * 9.81])
    assert np.allclose(r[n:n + 3], contact.force.sum(axis=0) - W, rtol=1e-12)
    results = {}
    for part, cols in (("all", free), ("body columns", np.arange(n, n + 6)),
                       ("MPM columns", free[free < n])):
        direction = np.zeros(system.num_dofs)
        direction[cols] = rng.normal(size=cols.size)
        if part != "MPM columns":
            direction[n + 3:n + 6] *= 0.1  # rad against m
        results[part], fd, Kd, _ = residual_fd_error(system, free, du, direction, 1e-7,
                                                     system.evaluate(du)[3])
        if part == "MPM columns":  # the body rows' share
            body_rows = np.linalg.norm((fd - Kd)[n:]) / np.linalg.norm(Kd[n:])
            results["body rows"] = body_rows
    print({k: f"{v:.1e}" for k, v in results.items()})
    assert max(results.values()) < 1e-5, results


def test_coupled_tangent_needs_the_rotation_jacobian(tmp_path, monkeypatch):
    """The check has teeth: with J_l(dtheta) taken as I (dtheta = 0.02 rad) the body columns are
    off by about |dtheta| / 2."""
    from mpmx.contact import pose

    model = free_plate_model(tmp_path, 0.0)
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    n = system.n_mpm
    free = np.setdiff1d(np.arange(system.num_dofs), setup.fixed)
    du = np.zeros(system.num_dofs)
    du[n:n + 6] = [2e-3, -1e-3, -0.03, 0.012, -0.008, 0.02]
    direction = np.zeros(system.num_dofs)
    direction[n + 3:n + 6] = [1.0, -0.5, 0.7]
    monkeypatch.setattr(pose, "left_jacobian", lambda phi: np.eye(3))
    rel = residual_fd_error(system, free, du, direction, 1e-7, system.evaluate(du)[3])[0]
    print(f"without J_l: {rel:.1e}")
    assert rel > 1e-3


# ------------------------------------------------------------------ a block settling on a layer
E, H, L, G = 1e6, 0.4, 0.8, 10.0


def resting_block(tmp_path, mass, dofs=None, geometry=None, increments=5, solver=None):
    """A rigid plate (1 m x 1 m x 0.1 m, wider than the 0.8 m x 0.8 m x 0.4 m elastic layer,
    E = 1 MPa, nu = 0, x and y dofs fixed) free to move vertically, of ``mass`` under gravity
    ramped over ``increments``; the layer itself is weightless."""
    import trimesh

    if geometry is None:
        geometry = trimesh.creation.box(extents=(1.0, 1.0, 0.1))
        geometry.apply_translation((0.4, 0.4, 0.0))
    geometry.export(tmp_path / "block.stl")

    def edit(d):
        d["Mesh"].update({"domain size z": 0.6, "dx refined": 0.2})
        d["Initial GIMP distribution"]["Initial GIMP distribution z"] = H
        d["Rigid body"] = {"geometry": "block.stl", "normal penalty factor": 1000, "mass": mass,
                           **{f"{a} dof": "fixed" for a in "xyz"},
                           **{f"{a} rotation dof": "fixed" for a in "xyz"}, "z dof": "free",
                           **(dofs or {})}
        d["Solver"].update({"gravity z": -G, "number of increments": increments, **(solver or {})})
        d["Solver"].pop("load type")
        d["Output Data"] = {"vtu data": "no", "vtk data": "yes"}
    return write_input(tmp_path, edit)


def hencky_stretch(p: float) -> float:
    """lambda with E ln(lambda) / lambda = -p (1D, nu = 0, lateral strain zero), by Newton."""
    lam = 1.0
    for _ in range(50):
        f = E * np.log(lam) / lam + p
        lam -= f / (E * (1.0 - np.log(lam)) / lam**2)
    return lam


def test_free_block_settles_where_its_weight_is_carried(tmp_path):
    import mpmx

    mass = 6400.0  # W = 64 kN on 0.64 m^2: p = 0.1 E
    result = mpmx.run(resting_block(tmp_path, mass), quiet=True)
    last = result.increments[-1]
    W = mass * G
    force = -last.body_forces[0]  # on the block
    print(f"contact force on the block {force} N, weight {W} N; iterations "
          f"{[r.iterations for r in result.increments]}")
    assert abs(force[2] - W) < 1e-6 * W and np.abs(force[:2]).max() < 1e-6 * W
    lam = hencky_stretch(W / L**2)
    print(f"final height {result.final_height:.7f} m, Hencky {H * lam:.7f} m "
          f"(settlement {H * (1 - lam):.5f} m); block at {last.translation[0]}")
    assert result.final_height == pytest.approx(H * lam, rel=1e-9)  # measured 1e-13
    # the block moved by the settlement and sinks into the layer by the penalty overlap
    # sigma l0 / (4 p_f E) = 2.5e-6 m (docs/method.md; measured 2.5001e-6 m)
    overlap = W / L**2 * 0.1 / (4 * 1000 * E)
    assert abs(-last.translation[0][2] - H * (1 - lam) - overlap) < 0.01 * overlap
    assert np.all(last.translation[0][:2] == 0.0)
    # Newton converges quadratically on the coupled system
    errs = result.increments[1].errors
    assert len(errs) <= 8 and errs[-1] < 1e-9


def eccentric_footing():
    """A 1 m x 1 m x 0.1 m footing (centred on the layer) with a 0.2 m x 1 m x 0.2 m block on
    its +x edge: its centroid is e = 0.114 m on the +x side of the footing's centre (voxels of
    0.1 m)."""
    from test_contact_geometry import voxel_surface

    filled = np.zeros((10, 10, 3), dtype=bool)
    filled[:, :, 0] = True
    filled[8:, :, 1:] = True
    body = voxel_surface(filled, 0.1)
    body.apply_translation((-0.1, -0.1, 0.0))
    return body


ECCENTRIC = {"z dof": "free", "y rotation dof": "free"}


def test_footing_free_to_turn_tilts_toward_the_eccentric_load(tmp_path):
    """Free in z and about y (about its centroid, where its weight acts), the footing tilts
    toward the heavy side (+x goes down: a positive rotation about y), its contact torque about
    the centroid vanishes and the contact force carries the weight. On independent columns
    (Winkler, k = E / H) the tilt would be W e H / (E I) = 0.040 rad with I = L^4 / 12; the
    layer's shear spreads the load and makes it stiffer."""
    import mpmx

    mass = 3000.0
    result = mpmx.run(resting_block(tmp_path, mass, ECCENTRIC, eccentric_footing(), 4), quiet=True)
    last = result.increments[-1]
    W = mass * G
    theta = 2.0 * last.rotation[0][2] / last.rotation[0][0]  # small: the quaternion's y part
    winkler = W * 0.114 * H / (E * L**4 / 12)
    print(f"tilt {theta:.5f} rad (Winkler {winkler:.5f}), torque {last.torque[0]} N m, "
          f"force {-last.body_forces[0]} N")
    assert np.allclose(last.rotation[0][[1, 3]], 0.0, atol=0) and theta > 0.2 * winkler
    assert theta < 1.2 * winkler
    assert abs(-last.body_forces[0][2] - W) < 1e-6 * W
    assert np.abs(last.torque[0]).max() < 1e-6 * W * 0.114
    # rbData shows the turned footing: its lowest point is on the +x side
    import meshio

    out = result.output_dir
    pts = meshio.read(max(out.glob("rbData_*.vtk"), key=lambda p: int(p.stem.split("_")[-1]))).points
    assert pts[np.argmin(pts[:, 2]), 0] > 0.8


def test_restart_with_a_free_body_is_bit_for_bit(tmp_path):
    import shutil

    import mpmx

    import json

    folder = tmp_path / "a"
    folder.mkdir()
    inp = resting_block(folder, 3000.0, ECCENTRIC, eccentric_footing(), 4)
    data = json.loads(inp.read_text())
    data["Output Data"]["checkpoint every"] = 2
    data["Rigid body"]["geometry"] = str(folder / "block.stl")  # the same file for both runs
    inp.write_text(json.dumps(data))
    full = mpmx.run(inp, quiet=True)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    out_b = tmp_path / "b" / "output"
    for p in out_b.glob("rbData_*.vtk"):  # as a run killed after increment 2
        if int(p.stem.split("_")[-1]) > 2:
            p.unlink()
    table = out_b / "rigid_body.csv"
    table.write_text("\n".join(table.read_text().splitlines()[:3]) + "\n")
    again = mpmx.run(tmp_path / "b" / "input_data.json", quiet=True, restart=out_b / "checkpoint_2")
    assert [h.errors for h in again.increments] == [h.errors for h in full.increments]
    assert np.array_equal(again.increments[-1].rotation, full.increments[-1].rotation)
    assert np.array_equal(again.state.x, full.state.x)
    assert (out_b / "rigid_body.csv").read_text() == (full.output_dir / "rigid_body.csv").read_text()


def test_free_body_on_2_ranks_is_serial(tmp_path):
    """The eccentric footing (free in z and about y) under mpirun -n 2: the body dofs are owned
    by the last rank, each rank adds its corners' share. The same forces, positions and Newton
    history as in serial."""
    from test_parallel import MPIRUN, run_ranks

    if MPIRUN is None:
        pytest.skip("no mpirun")
    inp = resting_block(tmp_path, 3000.0, ECCENTRIC, eccentric_footing(), 4)
    res = run_ranks(tmp_path, inp, (1, 2))
    np.testing.assert_allclose(res[2]["body_forces"], res[1]["body_forces"], rtol=1e-9)
    np.testing.assert_allclose(res[2]["x"], res[1]["x"], rtol=0, atol=1e-12)
    assert [len(e) for e in res[2]["errors"]] == [len(e) for e in res[1]["errors"]]
    a = (tmp_path / "out1" / "rigid_body.csv").read_text().splitlines()
    b = (tmp_path / "out2" / "rigid_body.csv").read_text().splitlines()
    rows = np.array([list(map(float, r.split(","))) for r in a[1:]])
    rows2 = np.array([list(map(float, r.split(","))) for r in b[1:]])
    torque = np.array([c.startswith("torque_") for c in a[0].split(",")])
    np.testing.assert_allclose(rows2[:, ~torque], rows[:, ~torque], rtol=1e-8, atol=1e-9)
    # the torque about the centroid is zero to the Newton tolerance: W e = 3420 N m times 1e-9
    np.testing.assert_allclose(rows2[:, torque], rows[:, torque], rtol=0, atol=3420 * 1e-9)


def test_coupled_tangent_with_inertia_matches_finite_difference(tmp_path):
    """The Newmark inertia of the body (contact.body_dynamics) inside the coupled system, with
    friction: the hook that dynamic stages use."""
    from mpmx.contact.body_dynamics import BodyMotion, Newmark

    model = free_plate_model(tmp_path, 0.4)
    model.bodies[0].inertia = np.array([15.0, 25.0, 40.0])
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    n = system.n_mpm
    rng = np.random.default_rng(8)
    system.steps[0].newmark = Newmark(BodyMotion(*rng.normal(size=(4, 3))), dt=1e-4, beta=0.3, gamma=0.6)
    free = np.setdiff1d(np.arange(system.num_dofs), setup.fixed)
    du = np.zeros(system.num_dofs)
    du[free] = 1e-3 * rng.normal(size=free.size)
    du[n:n + 6] = [2e-3, -1e-3, -0.03, 0.012, -0.008, 0.02]
    r, _, _, K, _, contact = system.evaluate(du)
    inertia = system._inertia(0, du[n:])[0]
    assert np.abs(inertia).max() > 1e-2 * np.abs(r[n:]).max()  # it matters
    direction = np.zeros(system.num_dofs)
    direction[free] = rng.normal(size=free.size)
    direction[n + 3:] *= 0.1
    rel = residual_fd_error(system, free, du, direction, 1e-7, K)[0]
    print(f"coupled tangent with inertia vs finite difference: {rel:.1e}")
    assert rel < 1e-5


@pytest.mark.parametrize("angle", [0.2, 0.6])
def test_free_block_under_tilted_gravity_sticks_below_the_friction_angle(tmp_path, angle):
    """Free in x and z on a rough layer (mu = 0.5), gravity tilted by ``angle``: below the
    friction angle (tan 0.2 = 0.20) the block sticks, the contact carries both components of
    the weight (1e-6) and moves it only by the tangential penalty's give; above it (tan 0.6 =
    0.68) no static equilibrium exists and the run fails (exit status 3)."""
    import mpmx
    from mpmx.errors import SolverError

    mass = 3200.0
    W = mass * G * np.array([-np.sin(angle), 0.0, -np.cos(angle)])
    inp = resting_block(tmp_path, mass, {"x dof": "free", "friction coefficient": 0.5}, None, 4,
                        {"gravity x": -G * np.sin(angle), "gravity z": -G * np.cos(angle),
                         "max increment cuts": 2})
    if np.tan(angle) > 0.5:
        with pytest.raises(SolverError):
            mpmx.run(inp, quiet=True)
        return
    result = mpmx.run(inp, quiet=True)
    last = result.increments[-1]
    force = -last.body_forces[0]
    print(f"force on the block {force} N, weight {W} N, block moved {last.translation[0]}")
    assert np.abs(force + W).max() < 1e-6 * mass * G
    assert force[0] / force[2] == pytest.approx(np.tan(angle), rel=1e-6)
    assert -1e-3 < last.translation[0][0] < 0.0  # a stick: the penalty's give, along the slope


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["Rigid body"].update({"z dof": "free"}),  # with the tutorial's -0.2 m
     "Rigid body.prescribed displacement z: the z dof is 'free', so it takes no prescribed motion"),
    (lambda d: d["Rigid body"].update({"x rotation dof": "fixed", "prescribed rotation x": 0.1}),
     "Rigid body.prescribed rotation x: the x rotation dof is 'fixed'"),
    (lambda d: d["Rigid body"].update({"y dof": "loose"}), "Rigid body.y dof"),
    (lambda d: d["Rigid body"].update({"mass": -1.0}), "Rigid body.mass"),
    (lambda d: d["Rigid body"].update({"rotational inertia": 4.0, "inertia z": 1.0}),
     "Rigid body.rotational inertia: give either"),
    (lambda d: (d["Rigid body"].update({"prescribed displacement z": 0.0, "y rotation dof": "free"}),
                d.update({"Stages": [{"rigid bodies": [{"rotation y": 0.1}]}]})),
     "Stages[0].rigid bodies[0].rotation y: the body's y rotation dof is 'free'"),
    (lambda d: (d["Rigid body"].update({"prescribed displacement z": 0.0, "prescribed rotation z": 0.1}),
                d.update({"Stages": [{"rigid bodies": [{"rotation y": 0.1}]}]})),
     "Rigid body.prescribed rotation z: with 'Stages' each stage gives the bodies' rotation"),
])
def test_bad_body_dofs_name_the_key(tmp_path, edit, message):
    """(also: both inertia keys)"""
    from mpmx.errors import InputError

    with pytest.raises(InputError) as info:
        load_config(write_input(tmp_path, edit))
    assert message in str(info.value), str(info.value)


def test_bad_body_dof_exits_2_without_traceback(tmp_path):
    import subprocess
    import sys

    inp = write_input(tmp_path, lambda d: d["Rigid body"].update({"z dof": "free"}))
    proc = subprocess.run([sys.executable, "-m", "mpmx", "run", str(inp)], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "prescribed displacement z" in proc.stderr


def test_the_fem_twin_refuses_a_free_body(tmp_path):
    import mpmx
    from mpmx.errors import InputError

    inp = write_input(tmp_path, lambda d: d["Rigid body"].update(
        {"prescribed displacement z": 0.0, "z dof": "free", "mass": 10.0}))
    with pytest.raises(InputError, match="FEM twin takes a body that translates"):
        mpmx.compare(inp, quiet=True)


def test_free_block_turned_about_z_while_it_settles(tmp_path):
    """Free in z under its weight while a prescribed rotation turns it by 0.1 rad about the
    vertical axis through its centroid (mixed dofs; the turned plate still covers the layer,
    frictionless): it settles exactly as the block that does not turn."""
    import mpmx

    mass = 6400.0
    inp = resting_block(tmp_path, mass, {"z rotation dof": "prescribed", "prescribed rotation z": 0.1})
    result = mpmx.run(inp, quiet=True)
    last = result.increments[-1]
    lam = hencky_stretch(mass * G / L**2)
    assert result.final_height == pytest.approx(H * lam, rel=1e-9)
    assert abs(-last.body_forces[0][2] - mass * G) < 1e-6 * mass * G
    assert last.rotation[0][3] == pytest.approx(np.sin(0.05), rel=1e-12)  # q_z = sin(theta / 2)
    assert last.angular_velocity[0][2] == pytest.approx(0.1, rel=1e-9)  # per unit pseudo-time


def test_inertia_keys(tmp_path):
    """AMPSSIE's `rotational inertia` (one moment) or `inertia x|y|z` (principal moments)."""
    from mpmx.config import rigid_bodies
    from mpmx.contact.rigid import RigidBody

    for extra, expect in (({"rotational inertia": 4000.0}, [4000.0] * 3),
                          ({"inertia x": 1.0, "inertia z": 3.0}, [1.0, 0.0, 3.0]), ({}, [0.0] * 3)):
        cfg = load_config(write_input(tmp_path, lambda d: d["Rigid body"].update(extra)))
        body = RigidBody.from_block(rigid_bodies(cfg)[0], 0.8)
        assert np.array_equal(body.inertia, expect)


def test_a_free_body_beyond_the_search_margin_cuts_the_step(tmp_path):
    """The broad phase looked 0.25 h + 2 max(last motion, h / 4) around the free plate; a
    converged solution that moved it further could have missed contacts: the step fails
    (retried, cut) and the body keeps its committed pose."""
    from mpmx.contact import free_body
    from mpmx.errors import StepFailure

    model = free_plate_model(tmp_path, 0.0)
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    n = system.n_mpm
    st = system.steps[0]
    du = np.zeros(system.num_dofs)
    du[n + 2] = -0.49 * (st.margin - 0.25 * model.grid.h)  # within
    free_body.commit(system, du)
    assert model.bodies[0].committed[0][2] == du[n + 2]
    du[n + 2] = -0.51 * (st.margin - 0.25 * model.grid.h)  # beyond
    before = model.bodies[0].committed
    with pytest.raises(StepFailure, match="beyond the contact search margin"):
        free_body.commit(system, du)
    assert model.bodies[0].committed is before


def test_free_body_falls_under_gravity_in_a_dynamic_stage(tmp_path):
    """A plate free in z, 5 cm above an elastic block, released at rest in a dynamic stage
    (trapezoidal Newmark, 20 steps of 2 ms): its Newmark inertia (contact.body_dynamics) makes
    it fall as z = -g (t^2 - dt t + dt^2 / 2) / 2, trapezoidal Newmark's exact answer from a
    start at rest with a_0 = 0 (its first step averages a_0 = 0 and a_1 = g), to round-off,
    and its velocity column is the Newmark velocity -g (t - dt / 2). (Gravity on from the start
    through the K0 initial stress: a stage's loads ramp over its pseudo-time.)"""
    import trimesh

    import mpmx

    g, dt, n = 10.0, 0.002, 20
    plate = trimesh.creation.box(extents=(1.0, 1.0, 0.1))
    plate.apply_translation((0.4, 0.4, 0.45 + 0.05))  # 5 cm above the block's top (0.4 m)
    plate.export(tmp_path / "plate.stl")

    def edit(d):
        d["Mesh"].update({"domain size z": 0.6, "dx refined": 0.2})
        d["Initial GIMP distribution"]["Initial GIMP distribution z"] = 0.4
        d["Material"]["layers"][0]["assigned material properties"]["density"] = 1000.0
        d["Rigid body"] = {"geometry": "plate.stl", "placement": "as given", "mass": 100.0,
                           "z dof": "free", "normal penalty factor": 1000}
        d["Solver"] = {"solve type": "dynamic", "gravity z": -g, "dt": dt, "final time": n * dt,
                       "initial stress": "K0"}  # gravity on from the start, not ramped
        d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    result = mpmx.run(write_input(tmp_path, edit), quiet=True)
    z = np.array([h.translation[0][2] for h in result.increments])
    t = dt * np.arange(1, n + 1)
    exact = -0.5 * g * (t**2 - dt * t + dt**2 / 2)
    print(f"free fall: max |z - exact| {np.abs(z - exact).max():.1e} m of {abs(exact[-1]):.2e} m")
    assert len(z) == n and np.abs(z - exact).max() < 1e-12
    assert np.all([np.abs(h.body_forces[0]).max() == 0.0 for h in result.increments])  # no contact
    v = np.array([h.velocity[0][2] for h in result.increments])  # Newmark's, m/s
    assert np.abs(v + g * (t - dt / 2)).max() < 1e-12


#: gravity [m/s^2], time step [s], steps, mass [kg] of the dropped plate
DROP = (10.0, 0.002, 60, 100.0)


def drop_plate(tmp_path, **newmark):
    """Run :func:`conftest.drop_plate_input` (a 100 kg plate dropped 2 mm onto an elastic
    block, 60 steps of 2 ms) with the Newmark parameters ``newmark`` (default trapezoidal)."""
    import mpmx

    return mpmx.run(drop_plate_input(tmp_path, DROP, **newmark), quiet=True)


def test_momentum_change_of_a_dropped_body_is_the_contact_impulse(tmp_path):
    """A 100 kg plate released 2 mm above an elastic block (dynamic, 60 steps of 2 ms): it
    falls, hits and is thrown back. Over the run its momentum change equals the impulse of
    its weight, integrated as trapezoidal Newmark does (m a_0 = 0 at the release from rest,
    then m a_k = W), plus that of the contact, dt times the step-average contact force of
    each step, to 1e-9."""
    g, dt, n, m = DROP
    result = drop_plate(tmp_path)
    F = np.array([-h.body_forces[0][2] for h in result.increments])  # contact force on the body
    v = np.array([h.velocity[0][2] for h in result.increments])
    ma = np.r_[0.0, np.full(n, -m * g)]  # m a_k without the contact, k = 0 .. n
    impulse = dt * 0.5 * (ma[:-1] + ma[1:]).sum() + dt * F.sum()
    print(f"m dv {m * v[-1]:.10f} N s, impulse {impulse:.10f} N s; peak contact force {F.max():.0f} N")
    assert F.max() > 2 * m * g and v.max() > 0.0  # it hit and was thrown back
    assert m * v[-1] == pytest.approx(impulse, rel=1e-9)


def drop_energy(result):
    """Total energy [J] per increment of a :func:`drop_plate` run (the plate's kinetic and
    potential, the block's kinetic, strain and potential), its value at the release, and
    the increments when the plate is off the block."""
    g, dt, n, m = DROP
    dy = result.dynamics
    z = np.array([h.translation[0][2] for h in result.increments])
    v = np.array([h.velocity[0][2] for h in result.increments])
    F = np.array([-h.body_forces[0][2] for h in result.increments])
    block_mass = 1000.0 * 0.8 * 0.8 * 0.4
    E = (0.5 * m * v**2 + m * g * z + np.asarray(dy["kinetic_energy"]) + np.asarray(dy["strain_energy"])
         + block_mass * g * np.asarray(dy["mean_uz"]))
    E0 = np.asarray(dy["strain_energy"])[0]  # at rest, 2 mm above: the K0 state's strain energy
    off = F == 0.0  # no contact: no penalty energy stored
    assert F.max() > 2 * m * g and np.any(off[np.argmax(F):])  # it hit, and left the block
    return E, E0, off


def test_energy_of_a_dropped_body_is_kept_by_the_energy_conserving_contact(tmp_path):
    """The plate of the impulse test (100 kg, 2 mm above the block, 60 steps of 2 ms) with
    trapezoidal Newmark and ``"contact integration": "energy conserving"``: it bounces several
    times (the time step does not resolve the penalty contact), and every time it is off the
    block the total energy is the initial one to 0.5 % of the drop's m g h, and never above it
    by more than 1e-3 of it. (The normal force is the discrete gradient of the penalty energy
    over the step, acting as an impulse; with the end-point force carried in the accelerations,
    the scheme before it, the same run gained +1.34 J of the 2 J drop.)"""
    g, dt, n, m = DROP
    E, E0, off = drop_energy(drop_plate(tmp_path, **{"contact integration": "energy conserving"}))
    drop = m * g * 0.002
    print(f"energy change off the block: max {np.max(E[off] - E0):.3e} J, min {np.min(E[off] - E0):.3e} J "
          f"of {drop:.2f} J")
    assert np.max(E[off] - E0) < 1e-3 * drop
    assert np.min(E[off] - E0) > -5e-3 * drop


def test_energy_of_a_dropped_body_never_grows_with_the_end_of_step_contact(tmp_path):
    """The same drop with the default ``"contact integration": "end of step"`` (backward Euler
    for the contact impulse): the energy off the block never exceeds the initial one (by 1e-3
    of m g h) and the bounces lose a part of it (0.56 J of 2 J measured)."""
    g, dt, n, m = DROP
    E, E0, off = drop_energy(drop_plate(tmp_path))
    drop = m * g * 0.002
    print(f"energy change off the block: max {np.max(E[off] - E0):.3e} J, last {E[off][-1] - E0:.3e} J")
    assert np.max(E[off] - E0) < 1e-3 * drop
    assert E[off][-1] - E0 < -0.05 * drop


def test_energy_of_a_dropped_body_decays_with_damped_newmark(tmp_path):
    """The same drop with Newmark's gamma = 0.6, beta = 0.3025 (the contact force at the step's
    end, the accelerations carried by the GIMPs): the total energy never exceeds its initial
    value while the plate is off the block, and is below it at the end."""
    g, dt, n, m = DROP
    E, E0, off = drop_energy(drop_plate(tmp_path, beta=0.3025, gamma=0.6))
    print(f"energy change off the block: max {np.max(E[off] - E0):.3e} J, last {E[off][-1] - E0:.3f} J")
    assert np.max(E[off] - E0) < 1e-6 * m * g * 0.002
    assert E[off][-1] - E0 < -0.1 * m * g * 0.002  # damped
