"""FEM twin (mpmx.fem.reference): closed-form solutions of the tutorial's cube, the quadrature
(kernel) path against the pure UFL path, Newton's quadratic convergence, loads and sampling."""
import copy

import numpy as np
import pytest

from mpmx.config import load_config
from mpmx.fem.reference import solve_reference
from mpmx.fem.twin_quadrature import piola_and_tangent
from mpmx.materials import Hencky, NeoHookean, hencky_update, neohookean_update

from conftest import ROOT, TUTORIAL
from mpmx.errors import InputError

E = 1e6


@pytest.fixture(scope="module")
def tutorial_config():
    return load_config(TUTORIAL)


def edited(config, kind=None, nu=None, **bcs):
    c = copy.deepcopy(config)
    layer = c["Material"]["layers"][0]
    if kind is not None:
        layer["type"] = kind
    if nu is not None:
        layer["assigned material properties"]["nu"] = nu
    c["Boundary conditions"].update(bcs)
    return c


@pytest.fixture(scope="module")
def hencky_cube(tutorial_config):
    """The tutorial: 0.8 m Hencky cube (nu = 0, rollers, x/y fixed) compressed 25 %, 4 increments."""
    return solve_reference(tutorial_config, increments=4)


@pytest.fixture(scope="module")
def punch_stl(tmp_path_factory):
    """A 0.4 m rigid cube over one quarter of the body's top face: non-uniform deformation."""
    import trimesh

    box = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    box.apply_translation((0.2, 0.2, 1.0))
    path = tmp_path_factory.mktemp("punch") / "punch.stl"
    box.export(path)
    return str(path)


def punch_config(config, stl, kind):
    c = edited(config, kind=kind, nu=0.3, **{"x dof": "free", "y dof": "free"})
    c["Rigid body"]["geometry"] = stl
    c["Rigid body"]["prescribed displacement z"] = -0.1
    return c


# ------------------------------------------------------------------------------ kernel -> P, dP/dF
@pytest.mark.parametrize("model,kernel", [(Hencky(E, 0.3), hencky_update),
                                          (NeoHookean(E, 0.3), neohookean_update)])
def test_piola_tangent_matches_finite_differences(model, kernel):
    rng = np.random.default_rng(2)
    n = 5
    F = np.eye(3) + 0.25 * rng.normal(size=(n, 3, 3))
    I = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()

    def piola(F):
        _, tau, _, A = kernel(model, F, I, np.linalg.det(F))
        return piola_and_tangent(F, tau, A)

    P, C = piola(F)
    # P = tau F^-T is the first Piola stress: sigma = P F^T / J
    _, _, sigma, _ = kernel(model, F, I, np.linalg.det(F), tangent=False)
    assert np.allclose(sigma, P @ F.transpose(0, 2, 1) / np.linalg.det(F)[:, None, None], rtol=1e-12)
    eps = 1e-6
    worst = 0.0
    for k in range(3):
        for L in range(3):
            dF = np.zeros((3, 3)); dF[k, L] = eps
            fd = (piola(F + dF)[0] - piola(F - dF)[0]) / (2 * eps)
            worst = max(worst, np.max(np.abs(fd - C[:, :, :, k, L])) / np.max(np.abs(C)))
    assert worst < 1e-6, worst
    # hyperelastic: dP/dF has major symmetry (symmetric Newton matrix)
    assert np.allclose(C, C.transpose(0, 3, 4, 1, 2), rtol=0, atol=1e-8 * np.max(np.abs(C)))


# ------------------------------------------------------------------------------ tutorial cube
def test_hencky_cube_stress_is_the_closed_form_and_uniform(hencky_cube):
    r = hencky_cube
    assert r.path == "quadrature" and r.n_cells == (2, 2, 2)
    s = 1.0 + r.prescribed_uz / 0.8
    assert s[-1] == pytest.approx(0.75, rel=1e-14)
    exact = E * np.log(s) / s  # nu = 0, x/y fixed: sigma_zz = E ln(L/L0) L0/L
    assert exact[-1] == pytest.approx(-3.836e5, rel=1e-3)
    assert np.max(np.abs(r.sigma_zz_mean / exact - 1)) < 1e-6
    assert np.max(np.abs(r.sigma_zz_min / exact - 1)) < 1e-6  # uniform over the Gauss points
    assert np.max(np.abs(r.sigma_zz_max / exact - 1)) < 1e-6
    assert np.allclose(r.volume, 0.64 * 0.8 * s, rtol=1e-12)
    assert np.allclose(r.top_centre_displacement[:, 2], r.prescribed_uz, rtol=1e-12)


def test_hencky_cube_reaction_is_stress_times_current_area(hencky_cube):
    r = hencky_cube
    assert np.allclose(r.time, [0.25, 0.5, 0.75, 1.0])
    # nu = 0 and rollers: the current area stays 0.64 m^2; the force on the body points down
    assert np.all(r.reaction[:, 2] < 0)
    assert np.max(np.abs(r.reaction[:, 2] / (0.64 * r.sigma_zz_mean) - 1)) < 1e-9
    assert np.all(r.reaction[:, :2] == 0.0)


def test_hencky_cube_sampling(hencky_cube):
    r = hencky_cube
    X = np.array([[0.4, 0.4, 0.8], [0.1, 0.7, 0.4], [0.8, 0.0, 0.2], [1.5, 0.4, 0.4]])
    u = r.sample(X)
    s = 0.75
    assert np.allclose(u[:3], np.c_[np.zeros((3, 2)), (s - 1) * X[:3, 2]], atol=1e-12)
    assert np.all(np.isnan(u[3]))
    u_half = r.sample(X[:1], increment=1)  # t = 0.5
    assert u_half[0, 2] == pytest.approx(-0.1, rel=1e-12)


@pytest.mark.parametrize("nu", [0.0, 0.3])
def test_neohookean_uniaxial_strain_closed_form(tutorial_config, nu):
    r = solve_reference(edited(tutorial_config, kind="NeoHookean", nu=nu), increments=2)
    assert r.path == "ufl"
    m = NeoHookean(E, nu)
    lam, mu = m.lame
    s = 1.0 + r.prescribed_uz / 0.8
    exact = (mu * (s**2 - 1) + lam * np.log(s)) / s  # F = diag(1, 1, s), J = s
    if nu == 0.0:
        assert np.allclose(exact, E * (s**2 - 1) / (2 * s), rtol=1e-14)
    for stat in (r.sigma_zz_mean, r.sigma_zz_min, r.sigma_zz_max):
        assert np.max(np.abs(stat / exact - 1)) < 1e-9
    assert np.max(np.abs(r.reaction[:, 2] / (0.64 * exact) - 1)) < 1e-9


# ------------------------------------------------------------------------------ Newton and paths
@pytest.fixture(scope="module")
def hencky_punch(tutorial_config, punch_stl):
    return solve_reference(punch_config(tutorial_config, punch_stl, "Elastic"), n_cells=4,
                           increments=2)


def test_hencky_quadrature_newton_is_quadratic(hencky_punch):
    r = hencky_punch
    assert r.notes == []
    # the punch really deforms the body non-uniformly
    assert r.sigma_zz_min[-1] < 3 * r.sigma_zz_mean[-1] < 0 < r.sigma_zz_max[-1]
    for hist in r.residuals:
        rel = np.asarray(hist) / hist[0]
        assert rel[-1] < 1e-9 and len(rel) <= 7
        orders = [np.log(b) / np.log(a) for a, b in zip(rel[:-1], rel[1:]) if a < 0.2 and b > 1e-13]
        assert len(orders) >= 2
        assert min(orders) > 1.8, rel  # e_{k+1} ~ e_k^2


def test_neohookean_quadrature_path_equals_ufl_path(tutorial_config, punch_stl):
    """The kernel-at-Gauss-points pipeline (P, dP/dF from neohookean_update) reproduces the
    pure-UFL neo-Hookean solution: same points, same ordering, same tangent."""
    c = punch_config(tutorial_config, punch_stl, "NeoHookean")
    ufl_r = solve_reference(c, n_cells=4, increments=2, path="ufl")
    quad_r = solve_reference(c, n_cells=4, increments=2, path="quadrature")
    assert ufl_r.path == "ufl" and quad_r.path == "quadrature"
    assert np.allclose(quad_r.reaction, ufl_r.reaction, rtol=1e-9, atol=0)
    assert np.allclose(quad_r.sigma_zz_min, ufl_r.sigma_zz_min, rtol=1e-9)
    assert np.allclose(quad_r.sigma_zz_max, ufl_r.sigma_zz_max, rtol=1e-9)
    X = np.array([[0.6, 0.6, 0.8], [0.3, 0.5, 0.6]])
    assert np.allclose(quad_r.sample(X), ufl_r.sample(X), rtol=1e-9, atol=1e-14)
    assert quad_r.sample(X)[0, 0] != 0.0  # the free corner really moves sideways
    assert list(quad_r.iterations) == list(ufl_r.iterations)


# ------------------------------------------------------------------------------ loads
def no_rigid_body(config, **bcs):
    c = edited(config, **bcs)
    c["Rigid body"] = None
    return c


def test_traction_gives_its_own_cauchy_stress(tutorial_config):
    """A nominal dead pressure p on the top with rollers (nu = 0): F = diag(1, 1, s) with
    E ln(s) = -p s, and sigma_zz = P_zz = -p since the area does not change."""
    p = 2e5
    r = solve_reference(no_rigid_body(tutorial_config), increments=2,
                        traction=("pos z-plane", (0.0, 0.0, -p)))
    assert np.allclose(r.sigma_zz_min, -p * r.time, rtol=1e-9)
    assert np.allclose(r.sigma_zz_max, -p * r.time, rtol=1e-9)
    s = 0.8
    for _ in range(50):  # Newton on E ln s + p s = 0
        s -= (E * np.log(s) + p * s) / (E / s + p)
    assert r.top_centre_displacement[-1, 2] == pytest.approx((s - 1) * 0.8, rel=1e-9)
    assert np.all(r.reaction == 0.0)


def test_gravity_column(tutorial_config):
    """Self-weight of a 0.8 m Hencky column on rollers, nu = 0, 4 cells in z (a 1D problem).

    The column is statically determinate: with the consistent nodal loads every cell carries the
    nominal stress P_zz = -rho g (L - Z_c) of its centre (dead load, reference configuration), so
    at its Gauss points s = F_zz solves E ln s = P s, sigma_zz = P_zz (the area does not change),
    and the top moves by sum h (s - 1). Small strain: within rho g L / E of rho g (L - z)."""
    c = no_rigid_body(tutorial_config)
    rho, g, L, h = 2000.0, 10.0, 0.8, 0.2
    c["Material"]["layers"][0]["assigned material properties"]["density"] = rho
    r = solve_reference(c, n_cells=(1, 1, 4), increments=1, gravity=(0.0, 0.0, -g))
    P = -rho * g * (L - (np.arange(4) + 0.5) * h)
    s = np.ones(4)
    for _ in range(50):  # Newton on E ln s - P s = 0
        s -= (E * np.log(s) - P * s) / (E / s - P)
    assert r.sigma_zz_min[-1] == pytest.approx(P.min(), rel=1e-9)
    assert r.sigma_zz_max[-1] == pytest.approx(P.max(), rel=1e-9)
    assert r.sigma_zz_mean[-1] == pytest.approx(np.sum(P * s) / np.sum(s), rel=1e-9)  # current volume
    assert r.top_centre_displacement[-1, 2] == pytest.approx(h * np.sum(s - 1), rel=1e-9)
    strain = rho * g * L / E  # 1.6e-2
    assert r.sigma_zz_mean[-1] == pytest.approx(-rho * g * L / 2, rel=strain)
    assert r.top_centre_displacement[-1, 2] == pytest.approx(-rho * g * L**2 / (2 * E), rel=strain)


def test_roller_off_the_body_is_skipped_with_a_note(tutorial_config):
    c = copy.deepcopy(tutorial_config)
    c["Mesh"]["domain size z"] = 1.2  # the mesh reaches above the body: a pos z roller misses it
    c["Boundary conditions"]["pos z-plane"] = "roller"
    r = solve_reference(c, increments=1)
    assert any("pos z-plane roller skipped" in n for n in r.notes)
    assert r.sigma_zz_mean[-1] == pytest.approx(E * np.log(0.75) / 0.75, rel=1e-9)


def test_rigid_body_without_a_flat_face_is_refused(tutorial_config, tmp_path):
    import trimesh

    from mpmx.errors import InputError

    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    ball.apply_translation((0.4, 0.4, 1.2))
    ball.export(tmp_path / "ball.stl")
    c = copy.deepcopy(tutorial_config)
    c["Rigid body"]["geometry"] = str(tmp_path / "ball.stl")
    with pytest.raises(InputError, match="flat face"):
        solve_reference(c, increments=1)


def test_fem_twin_refuses_what_it_cannot_model(tmp_path):
    """Several bodies, stages, friction: a clear InputError, not a silently different problem."""
    import json

    from mpmx.fem.reference import solve_reference

    example = json.loads((ROOT / "examples" / "sliding_block" / "input_data.json").read_text())
    path = tmp_path / "input_data.json"
    path.write_text(json.dumps(example))
    with pytest.raises(InputError, match="Rigid bodies: the FEM twin takes one 'Rigid body'"):
        solve_reference(path)
