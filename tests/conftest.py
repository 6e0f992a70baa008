import json
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "examples" / "contact_cube" / "input_data.json"


def write_input(folder: Path, edit=None, name: str = "input_data.json") -> Path:
    """Copy the tutorial's input into ``folder`` with ``edit(dict)`` applied; returns its path."""
    data = json.loads(TUTORIAL.read_text())
    if edit is not None:
        edit(data)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(json.dumps(data, indent=2))
    return path


def offset_block(d: dict) -> None:
    """Edit a tutorial input into the straddling test block: 3^3 cells of 0.4 m, the GIMP box
    0.8 x 0.8 x 0.6 m offset by 0.1 m (GIMPs straddling cell faces, outer cells partly filled),
    a roller at the base, Hencky E = 1 MPa, nu = 0.3, ghost factor 0.5."""
    d["Mesh"].update({"domain size x": 1.2, "domain size y": 1.2, "domain size z": 1.2})
    d["Initial GIMP distribution"] = {
        "Initial GIMP distribution x": 0.8, "Initial GIMP distribution y": 0.8,
        "Initial GIMP distribution z": 0.6, "Initial GIMP distribution origin x": 0.1,
        "Initial GIMP distribution origin y": 0.1, "Initial GIMP distribution origin z": 0.1}
    d["Boundary conditions"] = {"neg z-plane": "roller"}
    d["Material"]["layers"][0]["assigned material properties"] = {"E": 1e6, "nu": 0.3}
    d["Solver"]["ghost factor"] = 0.5


def deform_randomly(state, rng, scale: float = 0.05) -> None:
    """Give every GIMP of ``state`` a random deformation F = I + scale N(0, 1) (b_e = F F^T,
    v = det F v0), so that the stress and tangent are not trivial."""
    import numpy as np

    F = np.eye(3) + scale * rng.normal(size=(state.size, 3, 3))
    state.F, state.be = F, F @ F.transpose(0, 2, 1)
    state.v = np.linalg.det(F) * state.v0


def deformed_model(folder: Path, edit, seed: int = 3):
    """The model of the tutorial input edited by ``edit`` (written to ``folder``), serial, with
    its GIMPs deformed by :func:`deform_randomly` (numpy's generator seeded by ``seed``)."""
    import numpy as np
    from mpi4py import MPI

    from mpmx.config import load_config
    from mpmx.model import build_model

    model = build_model(load_config(write_input(folder, edit)), MPI.COMM_WORLD)
    deform_randomly(model.state, np.random.default_rng(seed))
    return model


@pytest.fixture(scope="session")
def tutorial_run(tmp_path_factory):
    """The tutorial's input exactly as it stands, run once for the whole session."""
    import mpmx

    folder = tmp_path_factory.mktemp("tutorial")
    shutil.copy(TUTORIAL, folder / "input_data.json")
    return mpmx.run(folder / "input_data.json", quiet=True)


def tangent_fd_error(update, model, dF, be_n, J, h):
    """Largest |central difference of tau - A : H| over the nine unit perturbations
    dF -> (I +/- h H) dF of a kernel ``update(model, dF, be_n, J, tangent)`` (Hencky interface:
    tau second, A fourth), and A itself (N, 3, 3, 3, 3)."""
    import numpy as np

    A = update(model, dF, be_n, J)[3]
    err = 0.0
    for k in range(3):
        for l_ in range(3):
            H = np.zeros((3, 3))
            H[k, l_] = 1.0
            tp = update(model, (np.eye(3) + h * H) @ dF, be_n, J, tangent=False)[1]
            tm = update(model, (np.eye(3) - h * H) @ dF, be_n, J, tangent=False)[1]
            err = max(err, float(np.max(np.abs((tp - tm) / (2 * h) - A[:, :, :, k, l_]))))
    return err, A


def free_increment(system, fixed, rng, scale):
    """The free dofs of a step, a random increment ``du`` of size ``scale`` on them and a random
    direction for a finite difference (drawn in that order)."""
    import numpy as np

    free = np.setdiff1d(np.arange(system.num_dofs), fixed)
    du = np.zeros(system.num_dofs)
    du[free] = scale * rng.normal(size=free.size)
    direction = np.zeros(system.num_dofs)
    direction[free] = rng.normal(size=free.size)
    return free, du, direction


def residual_fd_error(system, free, du, direction, h, K):
    """Relative error on the ``free`` dofs between the central difference of the residual along
    ``direction`` (step ``h``) and ``K @ direction``; returns it with the difference ``fd``, the
    product ``Kd`` and ``K`` as a scipy matrix."""
    import numpy as np

    from mpmx.fem import to_scipy

    fd = (system.evaluate(du + h * direction, tangent=False)[0]
          - system.evaluate(du - h * direction, tangent=False)[0]) / (2 * h)
    K = to_scipy(K)
    Kd = K @ direction
    return np.linalg.norm((fd - Kd)[free]) / np.linalg.norm(Kd[free]), fd, Kd, K


def drop_plate_input(folder: Path, drop: tuple, **newmark) -> Path:
    """The input of a plate of mass m free in z, released at rest 2 mm above an elastic block
    (0.8 m wide, 0.4 m deep, cells of 0.2 m; gravity on from the start by K0), dynamic for n
    steps of dt; ``drop`` = (g, dt, n, m); ``newmark``: Solver keys (beta, gamma)."""
    import trimesh

    g, dt, n, m = drop
    folder.mkdir(parents=True, exist_ok=True)
    plate = trimesh.creation.box(extents=(1.0, 1.0, 0.1))
    plate.apply_translation((0.4, 0.4, 0.45 + 0.002))
    plate.export(folder / "plate.stl")

    def edit(d):
        d["Mesh"].update({"domain size z": 0.6, "dx refined": 0.2})
        d["Initial GIMP distribution"]["Initial GIMP distribution z"] = 0.4
        d["Material"]["layers"][0]["assigned material properties"]["density"] = 1000.0
        d["Rigid body"] = {"geometry": "plate.stl", "placement": "as given", "mass": m,
                           "z dof": "free", "normal penalty factor": 10}
        d["Solver"] = {"solve type": "dynamic", "gravity z": -g, "dt": dt, "final time": n * dt,
                       "initial stress": "K0", **newmark}
        d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    return write_input(folder, edit)


def pressed_block(folder: Path, solver: str = "auto") -> Path:
    """A rigid sphere (R = 0.2 m, centred over the middle of the 0.2 m block, so that the contact
    patch and the refined leaves straddle the ranks' slabs) pressed 20 mm into the block in 3
    increments, on base cells of 0.1 m refined to 25 mm around the sphere: every increment
    refines anew and splits GIMPs. ``solver``: the linear solver."""
    import trimesh

    folder.mkdir(parents=True, exist_ok=True)
    sphere = trimesh.creation.icosphere(3, radius=0.2)
    sphere.apply_translation([0.1, 0.1, 0.4])
    sphere.export(folder / "sphere.stl")
    d = {
        "Mesh": {"domain size x": 0.3, "domain size y": 0.3, "domain size z": 0.2, "dx refined": 0.025,
                 "adaptivity": "rigid body surface", "base element size": 0.1},
        "Initial GIMP distribution": {f"Initial GIMP distribution {a}": 0.2 for a in "xyz"},
        "Boundary conditions": {"neg x-plane": "roller", "neg y-plane": "roller", "neg z-plane": "roller"},
        "Material": {"number of layers": 1, "layers": [{"type": "Elastic", "assigned material properties":
                                                        {"E": 1e6, "nu": 0.3, "density": 1000.0}}]},
        "Rigid body": {"geometry": str(folder / "sphere.stl"), "placement": "as given",
                       "prescribed displacement z": -0.02, "normal penalty factor": 50},
        "Solver": {"solve type": "static", "number of increments": 3, "linear solver": solver},
        "Output Data": {"vtu data": "yes", "vtk data": "no"},
    }
    path = folder / "input_data.json"
    path.write_text(json.dumps(d))
    return path
