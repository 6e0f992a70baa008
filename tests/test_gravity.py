"""Column under its own weight (small strain): sigma_zz = -rho g (L - z) at the material points."""
import numpy as np
import pytest

import mpmx
from conftest import write_input

RHO, G, L = 2000.0, 9.81, 1.0


def column(h):
    def edit(d):
        d["Mesh"] = {"domain size x": 0.2, "domain size y": 0.2, "domain size z": L, "dx refined": h}
        d["Initial GIMP distribution"] = {"Initial GIMP distribution x": 0.2,
                                          "Initial GIMP distribution y": 0.2,
                                          "Initial GIMP distribution z": L}
        d["Boundary conditions"] = {p: "roller" for p in (
            "neg x-plane", "pos x-plane", "neg y-plane", "pos y-plane", "neg z-plane")}
        d["Material"]["layers"][0]["assigned material properties"] = {"E": 1e9, "nu": 0.3, "density": RHO}
        del d["Rigid body"]
        d["Solver"].update({"load type": "gravity", "gravity z": -G, "number of increments": 1})
        d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    return edit


def max_error(tmp_path, h):
    res = mpmx.run(write_input(tmp_path / str(h), column(h)), quiet=True)
    st = res.state
    exact = -RHO * G * (L - st.X0[:, 2])
    return np.max(np.abs(st.sigma[:, 2, 2] - exact)) / (RHO * G * L), res


def test_column_under_self_weight(tmp_path):
    e1, res = max_error(tmp_path, 0.1)
    e2, _ = max_error(tmp_path, 0.05)
    print(f"max |sigma_zz - rho g (L - z)| / (rho g L): h = 0.1: {e1:.2e}, h = 0.05: {e2:.2e}")
    assert e2 < 0.02
    assert e2 < 0.7 * e1  # falls under refinement
    # the base carries the whole weight: mean sigma_zz over the column is -rho g L / 2
    st = res.state
    assert np.sum(st.v * st.sigma[:, 2, 2]) / np.sum(st.v) == pytest.approx(-RHO * G * L / 2, rel=1e-3)


def test_a_column_one_cell_across_is_the_wide_one(tmp_path):
    """On rollers all round the column is one-dimensional. One cell across (x and y held at every
    node: the kernels leave those components out of the element matrices) it settles as the
    column two cells across (h = 0.1), to round-off, at every height."""
    def narrow(d):
        column(0.1)(d)
        d["Mesh"].update({"domain size x": 0.1, "domain size y": 0.1})
        d["Initial GIMP distribution"].update({"Initial GIMP distribution x": 0.1,
                                               "Initial GIMP distribution y": 0.1})
    wide = mpmx.run(write_input(tmp_path / "wide", column(0.1)), quiet=True).state
    one = mpmx.run(write_input(tmp_path / "one", narrow), quiet=True).state
    assert wide.size == 4 * one.size

    def by_height(st):  # (heights, settlement at each, its spread over the GIMPs of that height)
        z0, uz = np.round(st.X0[:, 2], 9), st.x[:, 2] - st.X0[:, 2]
        heights = np.unique(z0)
        per = [uz[z0 == z] for z in heights]
        return heights, np.array([u.mean() for u in per]), max(np.ptp(u) for u in per)

    zw, uw, spread_w = by_height(wide)
    zo, uo, spread_o = by_height(one)
    np.testing.assert_array_equal(zo, zw)
    assert np.abs(uo).max() > 1e-6  # it settles (rho g L^2 / (2 M): about 1e-5 m)
    np.testing.assert_allclose(uo, uw, rtol=1e-9, atol=0)
    assert max(spread_w, spread_o) < 1e-9 * np.abs(uw).max()


def test_uniform_traction_on_a_named_plane(tmp_path):
    """A 1e5 Pa nominal pressure on the top face of a confined column: sigma_zz = -1e5 Pa
    everywhere (the area does not change), and the FEM twin agrees."""
    from mpmx.fem.reference import solve_reference

    def edit(d):
        column(0.1)(d)
        d["Material"]["layers"][0]["assigned material properties"] = {"E": 1e7, "nu": 0.3}
        d["Solver"].update({"load type": "traction", "gravity z": 0.0, "traction plane": "pos z-plane",
                            "traction z": -1e5, "number of increments": 2})
    path = write_input(tmp_path, edit)
    res = mpmx.run(path, quiet=True)
    szz = res.state.sigma[:, 2, 2]
    assert np.allclose(szz, -1e5, rtol=1e-8)
    fem = solve_reference(path)
    assert fem.sigma_zz_mean[-1] == pytest.approx(-1e5, rel=1e-8)
    top = res.final_height
    assert top < L  # compressed


def test_two_layers_under_a_traction(tmp_path):
    """A soft layer (E = 1e7 Pa, 0.4 m) over a stiff one (E = 2e7 Pa, 0.6 m), confined, loaded by
    1e5 Pa on top: sigma_zz = -1e5 Pa in both; each layer shortens by its own Hencky stretch
    lambda_i with E_i ln(lambda_i) / lambda_i = -p, and the top settles by their sum."""
    from scipy.optimize import brentq

    p = 1e5

    def edit(d):
        column(0.1)(d)
        soft = {"type": "Elastic", "depth from": 0.0, "depth to": 0.4,
                "assigned material properties": {"E": 1e7, "nu": 0.0}}
        stiff = {"type": "Elastic", "depth from": 0.4, "depth to": 1.0,
                 "assigned material properties": {"E": 2e7, "nu": 0.0}}
        d["Material"] = {"number of layers": 2, "layers": [soft, stiff]}
        d["Solver"].update({"load type": "traction", "gravity z": 0.0, "traction plane": "pos z-plane",
                            "traction z": -p, "number of increments": 2})
    res = mpmx.run(write_input(tmp_path, edit), quiet=True)
    st = res.state
    depth = L - st.X0[:, 2]
    assert np.array_equal(st.material, (depth > 0.4).astype(int))
    # The interface leaves its cell face as the soft layer shortens: a cell then holds both
    # layers and its linear field cannot kink there. Measured: stretches within 4e-5, which at
    # 0.5 % strain is 0.4 % in stress; the settlement within 4e-6.
    assert np.allclose(st.sigma[:, 2, 2], -p, rtol=1e-2)
    lam = [brentq(lambda x, E=E: E * np.log(x) / x + p, 0.5, 1.0) for E in (1e7, 2e7)]
    assert np.allclose(st.F[st.material == 0, 2, 2], lam[0], rtol=1e-4)
    assert np.allclose(st.F[st.material == 1, 2, 2], lam[1], rtol=1e-4)
    settlement = L - (0.4 * lam[0] + 0.6 * lam[1])
    assert L - res.final_height == pytest.approx(settlement, rel=1e-5)


def test_k0_geostatic_state_of_two_layers_is_in_equilibrium(tmp_path):
    """Two layers (0.4 m of rho 1800, K0 0.5 over 0.6 m of rho 2200, K0 = nu / (1 - nu) = 3/7):
    with ``"initial stress": "K0"`` the GIMPs start at sigma_zz = -g int rho, sigma_xx = sigma_yy =
    K0 sigma_zz, gravity on. One equilibrium increment barely moves them (0.1 % of the settlement
    of the same column when gravity is ramped from a stress-free start) and keeps the stresses."""
    rho1, rho2, d1 = 1800.0, 2200.0, 0.4

    def edit(d, k0=True):
        column(0.1)(d)
        top = {"type": "Elastic", "depth from": 0.0, "depth to": d1,
               "assigned material properties": {"E": 1e7, "nu": 0.3, "density": rho1, "K0": 0.5}}
        low = {"type": "Elastic", "depth from": d1, "depth to": L,
               "assigned material properties": {"E": 1e7, "nu": 0.3, "density": rho2}}
        d["Material"] = {"number of layers": 2, "layers": [top, low]}
        d["Solver"]["initial stress"] = "K0" if k0 else "none"
    res = mpmx.run(write_input(tmp_path / "k0", edit), quiet=True)
    st = res.state
    depth = L - st.X0[:, 2]
    exact_v = -G * np.where(depth < d1, rho1 * depth, rho1 * d1 + rho2 * (depth - d1))
    k0 = np.where(depth < d1, 0.5, 0.3 / 0.7)
    scale = G * (rho1 * d1 + rho2 * (L - d1))
    err_v = np.max(np.abs(st.sigma[:, 2, 2] - exact_v)) / scale
    err_h = np.max(np.abs(st.sigma[:, 0, 0] - k0 * exact_v)) / scale
    print(f"K0 state after the equilibrium increment: sigma_zz error {err_v:.2e}, sigma_xx {err_h:.2e}")
    assert err_v < 0.02 and err_h < 0.02
    np.testing.assert_allclose(st.sigma[:, 1, 1], st.sigma[:, 0, 0], rtol=1e-9)
    u_k0 = np.abs(st.x[:, 2] - st.X0[:, 2]).max()
    ramped = mpmx.run(write_input(tmp_path / "ramp", lambda d: edit(d, k0=False)), quiet=True)
    u_ramp = np.abs(ramped.state.x[:, 2] - ramped.state.X0[:, 2]).max()
    print(f"settlement: K0 start {u_k0:.2e} m, ramped gravity {u_ramp:.2e} m")
    assert u_ramp > 5e-4 and u_k0 < 1e-3 * u_ramp
    # ramped gravity gives the elastic K0 = nu / (1 - nu) in both layers, not the given 0.5
    s = ramped.state
    upper = (L - s.X0[:, 2] < d1) & (L - s.X0[:, 2] > 0.1)
    ratio = s.sigma[upper, 0, 0] / s.sigma[upper, 2, 2]
    assert np.allclose(ratio, 0.3 / 0.7, rtol=0.05)


def test_k0_needs_gravity_along_minus_z(tmp_path):
    from mpmx.config import load_config
    from mpmx.errors import InputError

    def edit(d):
        column(0.1)(d)
        d["Solver"].update({"initial stress": "K0", "gravity z": 0.0, "gravity x": -9.81})
    with pytest.raises(InputError, match="Solver.initial stress: 'K0' needs gravity along -z"):
        load_config(write_input(tmp_path, edit))


# --- K0 and the yield surface (issue 13) ---------------------------------------------------

def sand_column(k0=None, kind="DruckerPrager", **props):
    """The 1 m column as one layer of ``kind`` (phi = 30, nu = 0.2, rho 2000) starting in its
    K0 state; ``k0`` None: the model's default."""
    def edit(d):
        column(0.1)(d)
        d["Material"]["layers"][0]["type"] = kind
        d["Material"]["layers"][0]["assigned material properties"] = {
            "E": 1e7, "nu": 0.2, "density": RHO, "friction angle": 30.0, **props,
            **({} if k0 is None else {"K0": k0})}
        d["Solver"].update({"initial stress": "K0", "gravity z": -G, "number of increments": 1})
    return edit


def test_jaky_k0_is_the_drucker_prager_default_and_stays_elastic(tmp_path):
    """Sand with phi = 30 and nu = 0.2: nu / (1 - nu) = 0.25 would start outside the cone and
    yield in the geostatic increment; Jaky's K0 = 1 - sin(phi) = 0.5 starts inside and stays."""
    res = mpmx.run(write_input(tmp_path, sand_column()), quiet=True)
    st = res.state
    assert np.all(st.eps_p == 0.0)
    deep = L - st.X0[:, 2] > 0.2
    np.testing.assert_allclose(st.sigma[deep, 0, 0] / st.sigma[deep, 2, 2], 0.5, rtol=0.02)


@pytest.mark.parametrize("edit, message", [
    (sand_column(k0=0.25), "K0: 0.25 puts the initial stress outside the Drucker-Prager yield "
                           "surface (sigma_zz = -1.913e+04 Pa at the layer's deepest GIMP, 0.975 m "
                           "deep); expected a K0 between 0.3333 and 7; absent, K0 is Jaky's "
                           "1 - sin(phi) = 0.5"),
    (sand_column(k0=8.0), "K0: 8 puts the initial stress outside the Drucker-Prager"),
    (sand_column(kind="VonMises", **{"yield stress": 1e4}),
     "K0: 0.25 (absent: nu / (1 - nu)) puts the initial stress outside the von Mises yield surface "
     "(sigma_zz = -1.913e+04 Pa at the layer's deepest GIMP, 0.975 m deep); expected a K0 between "
     "0.4772 and 1.523"),
], ids=["DP below", "DP above", "von Mises default"])
def test_k0_outside_the_yield_surface_is_refused(tmp_path, edit, message):
    from mpmx.errors import InputError

    with pytest.raises(InputError) as info:
        mpmx.run(write_input(tmp_path, edit), quiet=True)
    [line] = str(info.value).splitlines()
    assert line.startswith("Material.layers[0].assigned material properties." + message), line
    assert not (tmp_path / "output").exists()
