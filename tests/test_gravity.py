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
