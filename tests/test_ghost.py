"""Ghost stabilisation keeps the Newton matrix well conditioned when a cell is barely filled."""
import numpy as np

from conftest import write_input
from mpi4py import MPI
from mpmx.config import load_config
from mpmx.fem import to_scipy
from mpmx.log import RunLog
from mpmx.simulation import build_model, setup_step


def condition_number(tmp_path, sliver: float, ghost_factor: float) -> float:
    """cond(K_free) for the tutorial's GIMP block lifted by ``sliver`` m into a third cell layer."""
    def edit(d):
        d["Mesh"]["domain size z"] = 1.2
        del d["Rigid body"]
        d["Boundary conditions"] = {"neg z-plane": "roller", "x dof": "fixed", "y dof": "fixed"}
        d["Solver"]["ghost factor"] = ghost_factor
    model = build_model(load_config(write_input(tmp_path / f"{sliver}_{ghost_factor}", edit)),
                        MPI.COMM_WORLD)
    model.state.x[:, 2] += sliver
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    K = to_scipy(setup.system.evaluate(np.zeros(setup.system.num_dofs))[3]).toarray()
    free = np.setdiff1d(np.arange(K.shape[0]), setup.fixed)
    return float(np.linalg.cond(K[np.ix_(free, free)]))


def test_ghost_penalty_bounds_the_condition_number(tmp_path):
    slivers = [0.04, 0.004, 0.0004]  # top cells 10 %, 1 %, 0.1 % filled
    plain = [condition_number(tmp_path, s, 0.0) for s in slivers]
    ghost = [condition_number(tmp_path, s, 1.0) for s in slivers]
    print("cond without ghost", ["%.2e" % c for c in plain], "with ghost", ["%.2e" % c for c in ghost])
    # without the ghost term the conditioning degrades like 1 / fill fraction ...
    assert plain[1] > 5 * plain[0] and plain[2] > 5 * plain[1]
    # ... with it, it stays bounded
    assert max(ghost) < 3 * min(ghost)
    assert ghost[2] < plain[2] / 100
