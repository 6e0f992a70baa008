"""Implicit Newmark dynamics of the MPM body (issue 16 part A), on an elastic bar of 80 GIMPs.

The bar (examples/free_vibration): L = 1 m, E = 1e7 Pa, nu = 0, rho = 1000 kg/m^3, fixed at
its base, axial motion only; c = sqrt(E / rho) = 100 m/s, fundamental period T = 4 L / c =
0.04 s. Stage 1 (static) hangs it under its weight, stage 2 (one dynamic step) releases the
weight, stage 3 lets it vibrate for 10 periods at dt = T / 40.
"""
import copy
import json
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

import mpmx
from conftest import deform_randomly, offset_block
from mpmx.config import load_config
from mpmx.errors import InputError
from mpmx.log import RunLog
from mpmx.simulation import build_model, setup_step

ROOT = Path(__file__).resolve().parents[1]
BAR = json.loads((ROOT / "examples" / "free_vibration" / "input_data.json").read_text())
T_EXACT = 4.0 * 1.0 / np.sqrt(1e7 / 1000.0)  # [s]
DT = 0.001


def bar(edit=None, output=None) -> dict:
    d = copy.deepcopy(BAR)
    d["Output Data"] = output or {"vtu data": "no", "vtk data": "no"}
    if edit is not None:
        edit(d)
    return d


def run(d, tmp_path, **kw):
    return mpmx.run(d, base_dir=tmp_path, quiet=True, **kw)


def zero_crossings(t, u):
    """Times where u changes sign (linear interpolation)."""
    i = np.flatnonzero(np.sign(u[1:]) != np.sign(u[:-1]))
    return t[i] - u[i] * (t[i + 1] - t[i]) / (u[i + 1] - u[i])


def period(dy):
    tc = zero_crossings(dy["time"], dy["mean_uz"])
    return 2.0 * (tc[-1] - tc[0]) / (tc.size - 1), tc.size


def newmark_spectral_radius(omega, dt, beta, gamma):
    """Largest |eigenvalue| of Newmark's amplification matrix of u'' + omega^2 u = 0."""
    A = np.zeros((3, 3))
    for j in range(3):
        u0, v0, a0 = np.eye(3)[j]
        u1 = (u0 + dt * v0 + dt * dt * (0.5 - beta) * a0) / (1.0 + beta * (omega * dt) ** 2)
        a1 = -omega**2 * u1
        A[:, j] = [u1, v0 + dt * ((1 - gamma) * a0 + gamma * a1), a1]
    return float(np.max(np.abs(np.linalg.eigvals(A))))


@pytest.fixture(scope="module")
def free_run(tmp_path_factory):
    return run(bar(), tmp_path_factory.mktemp("free"))


def test_free_vibration_period_and_energy(free_run):
    dy = free_run.dynamics
    T, n = period(dy)
    print(f"period {T:.6f} s, analytical {T_EXACT:.6f} s ({T / T_EXACT - 1:+.3%}), {n} crossings")
    assert n == 20  # 10 periods
    assert abs(T / T_EXACT - 1.0) < 0.01  # measured +0.06 %
    # the static stage: the mean displacement of a bar under its weight, rho g L^2 / (3 E)
    assert dy["mean_uz"][0] == pytest.approx(-1000 * 10 * 1.0**2 / (3 * 1e7), rel=0.01)
    # trapezoidal rule: kinetic + strain energy constant after the release (drift 0.023 %)
    free = dy["time"] > 1.5 * DT
    E = dy["total_energy"][free]
    drift = (E.max() - E.min()) / E[0]
    print(f"energy drift over 10 periods: {drift:.2e}")
    assert drift < 0.005
    # the energy is really exchanged: the kinetic part reaches about half of it
    assert dy["kinetic_energy"][free].max() > 0.4 * E[0]
    # and the strain energy at the release is the static one, (rho g)^2 A L^3 / (6 E)
    assert dy["strain_energy"][0] == pytest.approx((1e4) ** 2 * 0.01 / 6e7, rel=0.01)


def test_gamma_above_one_half_damps_at_newmarks_rate(tmp_path):
    beta, gamma = 0.3025, 0.6
    res = run(bar(lambda d: d["Solver"].update({"beta": beta, "gamma": gamma})), tmp_path)
    dy = res.dynamics
    t, u = dy["time"], dy["mean_uz"]
    T, _ = period(dy)
    peaks = [np.abs(u[(t > DT + k * T) & (t <= DT + (k + 1) * T)]).max() for k in range(10)]
    assert np.all(np.diff(peaks) < 0)  # decays every period
    ratio = peaks[9] / peaks[0]
    expected = newmark_spectral_radius(2 * np.pi / T, DT, beta, gamma) ** (9 * T / DT)
    print(f"amplitude after 9 periods: {ratio:.4f}, Newmark's rate for the fundamental {expected:.4f}")
    assert ratio == pytest.approx(expected, rel=0.02)  # measured 0.639 against 0.643
    assert dy["total_energy"][-1] < 0.5 * dy["total_energy"][1]


def test_slow_dynamic_loading_gives_the_static_answer(tmp_path):
    static = run(bar(lambda d: d.pop("Stages")), tmp_path / "static")
    u_static = float(np.mean(static.state.x[:, 2] - static.state.X0[:, 2]))

    def slow(d):  # gravity ramped over 20 periods, 10 steps per period, numerical damping
        d.pop("Stages")
        d["Solver"].update({"solve type": "dynamic", "dt": 0.004, "final time": 0.8,
                            "beta": 0.3025, "gamma": 0.6})
    res = run(bar(slow), tmp_path / "slow")
    u = res.dynamics["mean_uz"]
    print(f"slow dynamic loading: {u[-1]:.6e} m, static {u_static:.6e} m")
    assert u[-1] == pytest.approx(u_static, rel=0.005)  # measured 6e-5
    assert len(u) == 200
    # a sudden load overshoots to about twice the static deflection (teeth for the check above)
    def sudden(d):
        d["Stages"] = [{"solve type": "dynamic", "gravity factor": 1.0, "final time": DT},
                       {"solve type": "dynamic", "final time": T_EXACT}]
    peak = np.max(np.abs(run(bar(sudden), tmp_path / "sudden").dynamics["mean_uz"]))
    assert peak / abs(u_static) == pytest.approx(2.0, rel=0.05)


def test_falling_block_crosses_cells_exactly(tmp_path):
    """A free block (no boundary condition: the mass holds the rigid-body modes) under gravity
    ramped from 0 to g over 0.5 s falls 0.42 m, four cells: the uniform velocity survives
    every projection and interpolation (it is in the nodal space), the trapezoidal rule
    integrates the linear acceleration exactly, and no stress appears."""
    d = {"Mesh": {"domain size x": 0.4, "domain size y": 0.4, "domain size z": 2.0, "dx refined": 0.1},
         "Initial GIMP distribution": {
             "Initial GIMP distribution x": 0.2, "Initial GIMP distribution y": 0.2,
             "Initial GIMP distribution z": 0.2, "Initial GIMP distribution origin x": 0.1,
             "Initial GIMP distribution origin y": 0.1, "Initial GIMP distribution origin z": 1.6},
         "Material": {"number of layers": 1, "layers": [{"type": "Elastic", "assigned material "
                      "properties": {"E": 1e6, "nu": 0.3, "density": 1000.0}}]},
         "Solver": {"solve type": "dynamic", "gravity z": -10.0,
                    "dt": 0.01, "final time": 0.5},
         "Output Data": {"vtu data": "no", "vtk data": "no"}}
    res = run(d, tmp_path)
    dy, st = res.dynamics, res.state
    t = dy["time"]
    g = lambda s: -10.0 * s / 0.5  # noqa: E731 (the ramped gravity)
    assert np.max(np.abs(dy["mean_vz"] - (-10.0 * t**2))) < 1e-12  # v = int g, exact
    u, v, a, expected = 0.0, 0.0, 0.0, []
    for k in range(t.size):  # u by the trapezoidal rule, exact for the rule
        a1 = g(t[k])
        u, v, a = u + DT * 10 * v + (DT * 10) ** 2 / 4 * (a + a1), v + DT * 10 / 2 * (a + a1), a1
        expected.append(u)
    assert np.max(np.abs(dy["mean_uz"] - np.array(expected))) < 1e-12
    assert dy["mean_uz"][-1] < -0.4  # four cells
    assert np.ptp(st.velocity[:, 2]) < 1e-10 and np.max(np.abs(st.velocity[:, :2])) < 1e-10  # [m/s], of 2.5
    assert np.max(np.abs(st.acceleration[:, 2] - g(0.5))) < 1e-8  # [m/s^2], of 10
    assert dy["strain_energy"][-1] < 1e-15


def cut_cell_model(tmp_path):
    """3x3x3 cells; GIMPs offset so that they straddle cell faces and fill the outer cells
    partly; a dynamic stage; pre-deformed GIMPs with random velocities and accelerations."""
    def edit(d):
        d.pop("Rigid body")
        offset_block(d)
        d["Material"]["layers"][0]["assigned material properties"]["density"] = 2000.0
        d["Solver"].update({"solve type": "dynamic", "dt": 0.01, "final time": 0.1,
                            "gravity z": -10.0})
    d = json.loads((ROOT / "examples" / "contact_cube" / "input_data.json").read_text())
    edit(d)
    model = build_model(load_config(d, base_dir=tmp_path), MPI.COMM_WORLD)
    rng = np.random.default_rng(7)
    st = model.state
    deform_randomly(st, rng)
    st.velocity = rng.normal(size=(st.size, 3))
    st.acceleration = 10.0 * rng.normal(size=(st.size, 3))
    return model


def test_inertial_tangent_matches_finite_difference(tmp_path):
    from conftest import free_increment, residual_fd_error
    from mpmx.dynamics.newmark import DynamicSystem

    model = cut_cell_model(tmp_path)
    setup = setup_step(model, 0.1, 0.1, RunLog(quiet=True))
    system = setup.system
    assert isinstance(system, DynamicSystem) and system.newmark.dt == pytest.approx(0.01)
    assert np.any(system.v) and np.any(system.a)  # projected from the GIMPs
    free, du, direction = free_increment(system, setup.fixed, np.random.default_rng(5), 1e-3)
    r, _, _, K, _, _ = system.evaluate(du)
    rel, fd, Kd, _ = residual_fd_error(system, free, du, direction, 1e-7, K)
    print(f"dynamic tangent vs finite difference: relative error {rel:.2e}")
    assert rel < 1e-6
    # the inertial part is a large share of the tangent here: without it the check fails
    inertia = system.newmark.mass_factor * (system.M @ direction)
    assert np.linalg.norm((fd - (Kd - inertia))[free]) / np.linalg.norm(Kd[free]) > 0.1
    # and of the residual: r = r_static + M a(du)
    r_static = system.system.evaluate(du, tangent=False)[0]
    assert np.allclose(r - r_static, system.M @ system.acceleration(du), rtol=1e-12, atol=1e-9)


def test_projection_inverts_the_interpolation(tmp_path):
    """With M = sum_p m_p S_p S_p^T, a nodal field sampled at the GIMPs and projected back is
    itself on every free dof (cut cells included); the mass is sum m_p on each axis."""
    from mpmx.dynamics.newmark import gimp_mass, gimp_to_nodes, mass_values, nodes_to_gimps, project

    model = cut_cell_model(tmp_path)
    setup = setup_step(model, 0.1, 0.1, RunLog(quiet=True))
    system = setup.system.system
    m = gimp_mass(model)
    data = mass_values(system, m)
    M = setup.system.M
    ones = np.tile([1.0, 0.0, 0.0], system.num_dofs // 3)
    assert ones @ (M @ ones) == pytest.approx(m.sum(), rel=1e-12)  # partition of unity
    free = np.setdiff1d(np.arange(system.num_dofs), setup.fixed)
    w = np.zeros(system.num_dofs)
    w[free] = np.random.default_rng(1).normal(size=free.size)
    wp = nodes_to_gimps(system, w, model.state.size)
    [back] = project(system, data, setup.fixed, [gimp_to_nodes(system, m[:, None] * wp)])
    err = np.max(np.abs(back - w)) / np.max(np.abs(w))
    print(f"projection round trip: {err:.2e}")
    assert err < 1e-8


def test_restart_of_a_dynamic_run_is_bit_for_bit(tmp_path):
    def short(d):
        d["Stages"][2]["final time"] = 0.06
    out = {"vtu data": "yes", "vtk data": "no", "csv data": "yes", "output every": 20,
           "checkpoint every": 25}
    full = run(bar(short, out), tmp_path, output_dir=tmp_path / "full")
    again = run(bar(short, out), tmp_path, output_dir=tmp_path / "full",
                restart=tmp_path / "full" / "checkpoint_25")
    for name in ("x", "velocity", "acceleration", "sigma", "F"):
        a, b = getattr(full.state, name), getattr(again.state, name)
        assert np.array_equal(a, b), name
    assert np.any(full.state.velocity)
    assert np.array_equal(full.dynamics["total_energy"], again.dynamics["total_energy"])
    # the GIMP VTU (and CSV) hold the velocities and accelerations
    g = mpmx.read_output(tmp_path / "full").gimps()
    assert np.array_equal(g["velocity"], full.state.velocity)
    assert np.array_equal(g["acceleration"], full.state.acceleration)
    last = max((tmp_path / "full").glob("mpData_*.csv"), key=lambda p: int(p.stem.split("_")[1]))
    csv = np.genfromtxt(last, delimiter=",", names=True)
    order = np.argsort(csv["id"])
    assert np.allclose(csv["vz"][order], full.state.velocity[:, 2], rtol=1e-12, atol=0)


def test_log_shows_the_time_in_dynamic_stages(tmp_path, capsys):
    def short(d):
        d["Stages"][2]["final time"] = 0.003
    mpmx.run(bar(short), base_dir=tmp_path)
    text = capsys.readouterr().out
    assert "time 1.00000e+00 ---" in text  # the static stage: pseudo-time
    assert "time 3.00000e-03 ---" in text  # the dynamic stages: seconds
    assert "dt: 1.000e-03" in text
    assert "stage 1 of 3 (own weight): 1 increments, time 0 to 1" in text
    assert "stage 3 of 3 (free vibration): dynamic, 2 time steps of 0.001 s, time 0.001 s to " \
           "0.003 s" in text


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["Stages"][1].pop("final time"),
     "Stages[1].final time: a dynamic stage needs its final time [s]; give it in Stages[1] (or Solver)"),
    (lambda d: d["Solver"].pop("dt"), "Stages[1].dt: a dynamic stage needs its dt [s]"),
    (lambda d: d["Stages"][2].update({"final time": 0.001}),
     "Stages[2].final time: 0.001 s is not after the start of the stage (0.001 s"),
    (lambda d: d["Solver"].update({"gamma": 0.6}),
     "Stages[1].beta: 0.25 with gamma = 0.6 is only conditionally stable; expected beta >= "
     "gamma / 2 = 0.3"),
    (lambda d: d["Stages"][2].update({"number of increments": 10}),
     "Stages[2].number of increments: not in a dynamic stage"),
    (lambda d: d["Material"]["layers"][0]["assigned material properties"].pop("density"),
     "Material.layers[0].assigned material properties.density: a dynamic stage needs the mass "
     "density; expected a number > 0"),
    (lambda d: d["Solver"].update({"gamma": 0.4}), "Solver.gamma: expected a number between 0.5 and 1"),
    (lambda d: d["Stages"][2].update({"solve type": "explicit"}), "Stages[2].solve type: expected one of"),
])
def test_bad_time_stepping_keys(tmp_path, edit, message):
    with pytest.raises(InputError) as info:
        load_config(bar(edit), base_dir=tmp_path)
    assert any(line.startswith(message) for line in str(info.value).splitlines()), str(info.value)


def test_bad_key_exits_2_without_traceback(tmp_path):
    import subprocess
    import sys

    path = tmp_path / "input_data.json"
    path.write_text(json.dumps(bar(lambda d: d["Solver"].pop("dt"))))
    proc = subprocess.run([sys.executable, "-m", "mpmx", "run", str(path)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert "Stages[1].dt: a dynamic stage needs its dt" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_compare_refuses_a_dynamic_input(tmp_path):
    def dynamic(d):
        d.pop("Stages")
        d["Solver"].update({"solve type": "dynamic", "final time": 0.01})
    with pytest.raises(InputError, match="Solver.solve type: the FEM twin is quasi-static"):
        mpmx.compare(load_config(bar(dynamic), base_dir=tmp_path), output_dir=tmp_path / "cmp",
                     quiet=True)


def test_a_failed_projection_is_reported(tmp_path):
    """A singular mass (here: massless GIMPs, which no input can give) is a SolverError (exit
    status 3) that names the projection; the real mass of the same cut cells projects."""
    from mpmx.dynamics.newmark import gimp_mass, gimp_to_nodes, mass_values, project
    from mpmx.errors import SolverError

    model = cut_cell_model(tmp_path)
    setup = setup_step(model, 0.1, 0.1, RunLog(quiet=True))
    system = setup.system.system
    m = gimp_mass(model)
    b = gimp_to_nodes(system, m[:, None] * model.state.velocity)
    with pytest.raises(SolverError, match="the projection of the GIMP velocities and "
                       "accelerations to the nodes failed: the consistent mass matrix is "
                       "singular or ill-conditioned"):
        project(system, mass_values(system, np.zeros_like(m)), setup.fixed, [b])
    [v] = project(system, mass_values(system, m), setup.fixed, [b])
    assert np.all(np.isfinite(v)) and np.any(v)


def test_dynamic_then_static_stage(tmp_path):
    """The reverse order: the bar loaded dynamically (its weight ramped over a third of a
    period: it is still moving at the end), then a static stage:
    the GIMPs are set at rest and reach the static answer."""
    static = run(bar(lambda d: d.pop("Stages")), tmp_path / "static")

    def reverse(d):
        d["Stages"] = [{"solve type": "dynamic", "gravity factor": 1.0, "final time": 0.013},
                       {"solve type": "static", "number of increments": 1}]
    res = run(bar(reverse), tmp_path / "reverse")
    dy = res.dynamics
    assert np.max(np.abs(dy["mean_vz"][:-1])) > 0.01  # it moves (0.037 m/s at the end)
    assert dy["time"][-1] == dy["time"][-2] == pytest.approx(0.013)  # static: no time
    assert not np.any(res.state.velocity) and not np.any(res.state.acceleration)
    u, u_static = (np.mean(r.state.x[:, 2] - r.state.X0[:, 2]) for r in (res, static))
    assert abs(dy["mean_uz"][-2] / u_static - 1) > 0.1  # where the dynamic stage left it
    # the static answer, up to the MPM's path dependence (GIMPs moved in between): 4e-5
    assert u == pytest.approx(u_static, rel=2e-4)


def test_cut_dynamic_steps_halve_the_time_step(tmp_path):
    """One Newton iteration allowed at a loose tolerance: most steps are cut, and a cut step is
    a halved time step (then doubled back); the time adds up, the energy is kept."""
    def loose(d):
        d["Solver"].update({"tolerance": 3e-6, "max iterations": 1})
        d["Stages"][2]["final time"] = 0.011
    res = run(bar(loose), tmp_path)
    dy = res.dynamics
    dynamic = dy["time"] > 0.0
    assert sum(h.cuts for h, k in zip(res.increments, dynamic) if k) > 10
    dts = dy["dt"][dynamic]
    assert dts.min() < DT / 2 and dts.max() == pytest.approx(DT)
    assert np.sum(dts) == pytest.approx(0.011, rel=1e-12)
    assert np.all(np.diff(dy["time"][dynamic]) > 0)
    E = dy["total_energy"][dy["time"] > 1.5 * DT]
    assert (E.max() - E.min()) / E[0] < 1e-3  # measured 3.6e-4 over 10 periods so cut


class _Wrapper:
    """A system with dofs after the MPM ones around the step's StepSystem, as ``inner`` (the
    pattern of part B's free rigid bodies): evaluates the inner system on the MPM dofs."""

    def __init__(self, inner, extra=6):
        self.inner, self.extra = inner, extra

    def __getattr__(self, name):
        return getattr(self.__dict__["inner"], name)

    @property
    def num_dofs(self):
        return self.inner.num_dofs + self.extra

    def evaluate(self, du, tangent=True):
        return self.inner.evaluate(du[:self.inner.num_dofs], tangent)


def test_a_wrapping_system_gets_the_inertia_on_its_inner_one(tmp_path):
    from mpmx.dynamics.newmark import DynamicSystem, end_step
    from mpmx.dynamics.stepping import step_newmark, step_system

    model = cut_cell_model(tmp_path)
    plain = setup_step(model, 0.1, 0.1, RunLog(quiet=True))
    model2 = cut_cell_model(tmp_path / "b")
    setup = setup_step(model2, 0.1, 0.1, RunLog(quiet=True))
    wrapped = step_system(model2, _Wrapper(setup.system.system), setup.fixed, 0.1, 0.1)
    assert isinstance(wrapped, _Wrapper) and isinstance(wrapped.inner, DynamicSystem)
    assert step_newmark(model2, 0.1, 0.1).dt == pytest.approx(0.01)
    n = plain.system.num_dofs
    du = np.zeros(n + 6)
    du[:n] = 1e-4 * np.random.default_rng(2).normal(size=n)
    du[setup.fixed] = 0.0
    r_w, r_p = wrapped.evaluate(du, tangent=False)[0], plain.system.evaluate(du[:n], tangent=False)[0]
    print("wrapped vs plain residual:", np.max(np.abs(r_w[:n] - r_p)) / np.max(np.abs(r_p)))
    assert np.allclose(r_w[:n], r_p, rtol=0.0, atol=1e-13 * np.max(np.abs(r_p)))
    end_step(model, plain.system, du[:n])
    end_step(model2, wrapped, du)
    # (to round-off: each setup evaluated the step's start forces on its own, test doc)
    assert np.allclose(model.state.velocity, model2.state.velocity, rtol=0.0,
                       atol=1e-12 * np.max(np.abs(model.state.velocity)))
    assert np.any(model2.state.velocity)


def test_tutorial_cube_pushed_slowly_gives_the_static_answer(tmp_path, tutorial_run):
    """The tutorial's rigid cube pushed in over 1 s (about 10 periods of the block, 20 steps):
    the dynamic run with contact gives the static summary row."""
    d = json.loads((ROOT / "examples" / "contact_cube" / "input_data.json").read_text())
    d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    d["Material"]["layers"][0]["assigned material properties"]["density"] = 1000.0
    d["Solver"].update({"solve type": "dynamic", "dt": 0.05, "final time": 1.0,
                        "beta": 0.3025, "gamma": 0.6})
    (tmp_path / "cube.stl").write_bytes((ROOT / "meshes" / "cube.stl").read_bytes())
    res = run(d, tmp_path)
    print(res.summary, tutorial_run.summary)
    assert res.avg_stress_zz == pytest.approx(tutorial_run.avg_stress_zz, rel=1e-4)  # 2e-6
    assert res.final_height == pytest.approx(tutorial_run.final_height, rel=1e-6)
    assert res.dynamics["kinetic_energy"][-1] > 0.0  # it is a dynamic run


def test_a_thrown_block_flies_straight_across_cells(tmp_path):
    """A free block with an initial velocity of (2, 0, -1) m/s and no load crosses 4 cells in
    0.2 s: uniform velocity, x = x0 + v t exactly, no stress."""
    d = {"Mesh": {"domain size x": 0.8, "domain size y": 0.4, "domain size z": 0.6, "dx refined": 0.1},
         "Initial GIMP distribution": {
             "Initial GIMP distribution x": 0.2, "Initial GIMP distribution y": 0.2,
             "Initial GIMP distribution z": 0.2, "Initial GIMP distribution origin x": 0.1,
             "Initial GIMP distribution origin y": 0.1, "Initial GIMP distribution origin z": 0.3,
             "initial velocity x": 2.0, "initial velocity z": -1.0},
         "Material": {"number of layers": 1, "layers": [{"type": "Elastic", "assigned material "
                      "properties": {"E": 1e6, "nu": 0.3, "density": 1000.0}}]},
         "Solver": {"solve type": "dynamic", "dt": 0.01, "final time": 0.2},  # no increments
         "Output Data": {"vtu data": "no", "vtk data": "no"}}
    res = run(d, tmp_path)
    st, dy = res.state, res.dynamics
    assert np.max(np.abs(st.x - st.X0 - np.array([0.4, 0.0, -0.2]))) < 1e-12
    assert np.max(np.abs(st.velocity - np.array([2.0, 0.0, -1.0]))) < 1e-10
    assert dy["kinetic_energy"][-1] == pytest.approx(0.5 * 8.0 * 5.0, rel=1e-12)  # m = 8 kg
    assert dy["strain_energy"][-1] < 1e-15
    d["Solver"]["solve type"] = "static"
    with pytest.raises(InputError) as info:
        load_config(d, base_dir=tmp_path)
    lines = str(info.value).splitlines()
    assert any(line.startswith("Initial GIMP distribution.initial velocity x: 2 m/s, but the "
                               "first stage is static") for line in lines), lines
    # a static run needs its increments (a dynamic one, above, did not)
    assert "Solver.number of increments: required key is missing" in lines


def test_interpolation_kernel_matches_its_numpy_twin(tmp_path, monkeypatch):
    from mpmx import compiled
    from mpmx.dynamics.newmark import nodes_to_gimps

    if not compiled.AVAILABLE:
        pytest.skip("numba not installed")
    model = cut_cell_model(tmp_path)
    system = setup_step(model, 0.1, 0.1, RunLog(quiet=True)).system.system
    w = np.random.default_rng(4).normal(size=system.num_dofs)
    fast = nodes_to_gimps(system, w, model.state.size)
    monkeypatch.setattr(compiled, "AVAILABLE", False)
    slow = nodes_to_gimps(system, w, model.state.size)
    assert np.max(np.abs(fast - slow)) < 1e-13 and np.any(fast)


def test_prescribed_body_velocity_in_a_dynamic_stage(tmp_path):
    """The tutorial's cube pushed at a prescribed velocity (-0.4 m/s over 0.5 s) is the run with
    the displacement it adds up to (-0.2 m) bit for bit, and the body's position is v t at each
    step; in a static stage, or given with the displacement, a velocity is an input error."""
    from mpmx.errors import InputError

    def cube(**body):
        d = json.loads((ROOT / "examples" / "contact_cube" / "input_data.json").read_text())
        d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
        d["Material"]["layers"][0]["assigned material properties"]["density"] = 1000.0
        d["Solver"].update({"solve type": "dynamic", "dt": 0.05, "final time": 0.5,
                            "beta": 0.3025, "gamma": 0.6})
        d["Rigid body"].pop("prescribed displacement z")
        d["Rigid body"].update(body)
        return d

    (tmp_path / "cube.stl").write_bytes((ROOT / "meshes" / "cube.stl").read_bytes())
    by_v = run(cube(**{"prescribed velocity z": -0.4}), tmp_path / "v")
    by_d = run(cube(**{"prescribed displacement z": -0.2}), tmp_path / "d")
    assert by_v.summary == by_d.summary
    t = np.array(by_v.dynamics["time"])
    z = np.array([h.translation[0][2] for h in by_v.increments])
    assert np.allclose(z, -0.4 * t[-len(z):], rtol=0, atol=1e-15)
    d = cube(**{"prescribed velocity z": -0.4, "prescribed displacement z": -0.2})
    with pytest.raises(InputError, match="give either 'prescribed velocity z' or 'prescribed displacement z'"):
        load_config(d, base_dir=tmp_path)
    d = cube(**{"prescribed velocity z": -0.4})
    d["Solver"]["solve type"] = "static"
    d["Solver"]["number of increments"] = 5
    with pytest.raises(InputError, match="a velocity is prescribed in a dynamic stage; this one is static"):
        load_config(d, base_dir=tmp_path)


def test_stage_body_velocity_is_the_displacement_over_the_stage(tmp_path):
    """Stages: a static one moving the body 0.01 m down, then a dynamic one of 0.3 s at -0.5 m/s
    and 0.2 rad/s about y: the load path's translation and rotation at the stage ends."""
    from mpmx.config import rigid_bodies
    from mpmx.loading import load_path

    d = json.loads((ROOT / "examples" / "contact_cube" / "input_data.json").read_text())
    d["Material"]["layers"][0]["assigned material properties"]["density"] = 1000.0
    d["Rigid body"].pop("prescribed displacement z")
    d["Stages"] = [{"number of increments": 2, "rigid bodies": [{"displacement z": -0.01}]},
                   {"solve type": "dynamic", "dt": 0.1, "final time": 0.3,
                    "rigid bodies": [{"velocity z": -0.5, "angular velocity y": 0.2}]}]
    (tmp_path / "cube.stl").write_bytes((ROOT / "meshes" / "cube.stl").read_bytes())
    config = load_config(d, base_dir=tmp_path)
    path = load_path(config, rigid_bodies(config))
    assert path.body_translation(1.0)[0] == pytest.approx([0, 0, -0.01], abs=1e-15)
    assert path.body_translation(2.0)[0] == pytest.approx([0, 0, -0.01 - 0.15], abs=1e-15)
    assert path.stage_rotation[1, 0] == pytest.approx([0, 0.06, 0], abs=1e-15)
