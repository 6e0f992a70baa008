"""Coulomb friction between GIMP corners and rigid bodies.

* the return mapping and its tangent, corner by corner (stick, slip) against finite differences;
* the assembled Newton matrix with frictional contact (non-symmetric) against finite differences;
* a block on a rigid base under its own weight, pushed by a rigid wall: the tangential reaction
  of the base is mu times the normal load once the block slides; under a side traction below
  mu N it sticks and the base carries exactly that traction.
"""
import json
from pathlib import Path

import numpy as np
import pytest

import mpmx
from mpmx.contact.penalty import coulomb

RHO, G, MU = 2000.0, 10.0, 0.3
BLOCK = (0.4, 0.2, 0.4)  # x, y (one cell, rollers: plane strain), z [m]
WEIGHT = RHO * G * np.prod(BLOCK)  # 640 N


def test_coulomb_return_mapping_and_tangent():
    rng = np.random.default_rng(0)
    n = 200
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    eps_N, eps_T, mu = np.full(n, 3e6), np.full(n, 2e6), np.full(n, 0.4)
    f_old = rng.normal(size=(n, 3)) * 1000.0
    g0 = -np.abs(rng.normal(size=n)) * 1e-4 - 1e-3  # penetrating, also after dx
    X = rng.normal(size=(n, 3))
    dx = rng.normal(size=(n, 3)) * 1e-4

    def forces(x):
        gap = g0 + np.einsum("ci,ci->c", x - X, normal)
        f_N = -eps_N * gap
        u = f_old - eps_T[:, None] * (x - X)
        f_tr = u - np.einsum("ci,ci->c", u, normal)[:, None] * normal
        f_T, slip, K_T = coulomb(f_N, normal, f_tr, mu, eps_N, eps_T)
        return f_N[:, None] * normal + f_T, f_T, slip, f_N, K_T + eps_N[:, None, None] * normal[:, :, None] * normal[:, None, :]

    x = X + dx
    f, f_T, slip, f_N, K = forces(x)
    assert 20 < slip.sum() < n - 20  # both branches are exercised
    np.testing.assert_allclose(np.linalg.norm(f_T[slip], axis=1), mu[slip] * f_N[slip], rtol=1e-12)
    assert np.all(np.linalg.norm(f_T[~slip], axis=1) <= mu[~slip] * f_N[~slip])
    assert np.allclose(np.einsum("ci,ci->c", f_T, normal), 0.0, atol=1e-9)
    h = 1e-9
    fd = np.empty((n, 3, 3))
    for k in range(3):
        e = np.zeros(3); e[k] = h
        fd[:, :, k] = -(forces(x + e)[0] - forces(x - e)[0]) / (2 * h)
    ok = np.abs(np.linalg.norm(forces(x)[1], axis=1) - mu * f_N) > 1e-3 * mu * f_N  # off the cone edge
    err = np.abs(fd - K)[ok].max() / np.abs(K).max()
    print(f"corner stiffness vs finite difference: {err:.2e}")
    assert err < 1e-6
    # the slip tangent is not symmetric (the t n^T term)
    assert np.abs(K[slip] - K[slip].transpose(0, 2, 1)).max() > 1e-3 * np.abs(K).max()


def test_frictional_tangent_matches_finite_difference(tmp_path):
    """Straddling GIMPs pressed by a plate that also slides in x: sticking and slipping
    corners, old tangential forces; the assembled (non-symmetric) matrix is the derivative."""
    from mpmx.contact.penalty import FrictionHistory
    from conftest import free_increment, residual_fd_error
    from mpmx.log import RunLog
    from mpmx.simulation import setup_step
    from test_tangent import straddling_model

    model = straddling_model(tmp_path)
    body = model.bodies[0]
    body.friction, body.tangential_penalty = 0.1, 500.0
    # the plate slides 0.005 m in x this step (it is pressed 0.03 m in z)
    model.path.translation[1, 0] = [0.005, 0.0, -0.03]
    rng = np.random.default_rng(1)
    st = model.state
    keys = np.sort(8 * st.gid[:, None] + np.arange(8)).ravel()
    model.friction = [FrictionHistory(keys, rng.normal(size=(keys.size, 3)) * 1.5e5)]
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    free, du, direction = free_increment(system, setup.fixed, rng, 1e-3)
    r, _, _, K, _, contact = system.evaluate(du)
    slip, stick = contact.slip, contact.active & ~contact.slip
    print(f"{contact.active.sum()} corners in contact: {slip.sum()} slip, {stick.sum()} stick")
    assert slip.sum() >= 10 and stick.sum() >= 10
    h = 1e-8
    plus = system.evaluate(du + h * direction, tangent=False)[5]
    assert np.array_equal(plus.slip, contact.slip) and np.array_equal(plus.active, contact.active)
    rel, _, _, K = residual_fd_error(system, free, du, direction, h, K)
    print(f"frictional tangent vs finite difference: {rel:.2e}")
    assert rel < 1e-5, rel
    asym = abs(K - K.T).max() / abs(K).max()
    assert asym > 1e-4  # it is really non-symmetric


# ------------------------------------------------------------------------ block on a rigid base
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sliding_block" / "input_data.json"


def block_input(folder, push: str, mu: float = MU) -> Path:
    """examples/sliding_block: a 0.4 x 0.2 x 0.4 m elastic block (h = 0.2 m, 2x2x2 GIMPs per
    cell) on a rigid base (meshes/sliding_base.stl, 0.2 mm into the block); stage 1 ramps its
    weight, stage 2 pushes it: ``"wall"`` moves a rigid wall (meshes/sliding_wall.stl, 0.02 m
    from the block) 0.1 m in +x, or ``"traction"`` applies a uniform x traction on its left face
    (0.5 MU N in total, whatever ``mu``)."""
    folder.mkdir(parents=True, exist_ok=True)
    data = json.loads(EXAMPLE.read_text())
    data["Rigid bodies"][0]["friction coefficient"] = mu
    data["Output Data"] = {"vtu data": "no", "vtk data": "yes"}
    if push == "traction":
        area = BLOCK[1] * BLOCK[2]
        data["Solver"].update({"traction plane": "neg x-plane", "traction x": 0.5 * MU * WEIGHT / area})
        data["Stages"][0]["traction factor"] = 0.0
        data["Stages"][1] = {"name": "push", "number of increments": 4, "traction factor": 1.0}
    path = folder / "input_data.json"
    path.write_text(json.dumps(data, indent=1))
    return path


@pytest.fixture(scope="module")
def sliding(tmp_path_factory):
    return mpmx.run(block_input(tmp_path_factory.mktemp("slide"), "wall"), quiet=True)


def test_block_slides_with_tangential_reaction_mu_N(sliding):
    res = sliding
    end = res.increments[-1]
    base, wall = -end.body_forces  # forces on the bodies
    print(f"base force {base}, wall force {wall}, weight {WEIGHT} N")
    assert base[2] == pytest.approx(-WEIGHT, rel=1e-3)  # the base carries the weight
    assert base[0] == pytest.approx(MU * WEIGHT, rel=0.01)  # Coulomb: T = mu N, dragged along +x
    assert wall[0] == pytest.approx(-MU * WEIGHT, rel=0.01)  # the wall pushes with mu N
    # during the weight stage nothing pushes sideways: no tangential force
    assert abs(res.increments[1].body_forces[0][0]) < 1e-6 * WEIGHT
    # the split of the base's force (rigid_body.csv's normal_force, friction_*): on the flat
    # base each corner's normal is -z, so N is the force's z and T its x and y; every corner
    # on the cone, |T| = mu N
    N, T = end.normal_force[0], end.friction[0]
    print(f"base N {N} N, T {T} N, slipping share {end.slip_fraction[0]}")
    assert N == pytest.approx(-base[2], rel=1e-9)
    np.testing.assert_allclose(T[:2], base[:2], rtol=1e-9)
    assert end.slip_fraction[0] == 1.0
    assert np.linalg.norm(T) == pytest.approx(MU * N, rel=1e-9)
    # the block slid most of the wall's travel after the wall reached it (0.02 m gap)
    ux = res.state.x[:, 0] - res.state.X0[:, 0]
    assert 0.075 < ux.mean() < 0.085
    # the table and the files of both bodies
    import csv

    rows = list(csv.DictReader(open(res.output_dir / "rigid_body_base.csv")))
    assert len(rows) == len(res.increments) >= 12 and float(rows[-1]["force_x"]) == pytest.approx(base[0])
    assert float(rows[-1]["time"]) == pytest.approx(2.0)
    assert (res.output_dir / "rigid_body_wall.png").is_file()
    assert (res.output_dir / f"rbData_wall_{len(res.increments)}.vtk").is_file() and (res.output_dir / "rbData_base.pvd").is_file()


def test_block_sticks_below_the_friction_limit(tmp_path):
    res = mpmx.run(block_input(tmp_path, "traction"), quiet=True)
    push = 0.5 * MU * WEIGHT
    base = -res.increments[-1].body_forces[0]
    assert base[0] == pytest.approx(push, rel=1e-6)  # the base carries all of the push
    assert base[2] == pytest.approx(-WEIGHT, rel=1e-3)
    ux = res.state.x[:, 0] - res.state.X0[:, 0]
    # it sticks: the block only shears, as on a base 300 times rougher (up to the partial slip
    # of the corners whose own share of the push exceeds their own mu f_N: 4 % here)
    rough = mpmx.run(block_input(tmp_path / "rough", "traction", mu=100.0), quiet=True)
    ux_rough = rough.state.x[:, 0] - rough.state.X0[:, 0]
    print(f"stick: block moves {ux.mean():.3e} m, on a rough base {ux_rough.mean():.3e} m")
    assert 1e-4 < ux.mean() < 2e-3  # elastic shear under the push, no sliding
    assert ux.mean() == pytest.approx(ux_rough.mean(), rel=0.1)
