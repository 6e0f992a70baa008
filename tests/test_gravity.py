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
