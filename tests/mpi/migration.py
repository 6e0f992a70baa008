"""Translate a GIMP body rigidly across the rank partition and migrate: every GIMP exactly once.

usage: migration.py INPUT   (prints OK on rank 0, exits 1 on failure)
"""
import sys

import numpy as np
from mpi4py import MPI

from mpmx.config import load_config
from mpmx.simulation import build_model, migrate

comm = MPI.COMM_WORLD
model = build_model(load_config(sys.argv[1]), comm)
n0 = comm.allreduce(model.state.size)
v0 = comm.allreduce(float(model.state.v.sum()))
st = model.state
st.F = np.eye(3) + 1e-3 * st.gid[:, None, None] * np.ones((1, 3, 3))  # state that must travel
moved_any = 0
for shift in ([0.3, 0.0, 0.0], [0.0, 0.25, 0.1], [-0.3, -0.25, -0.1]):
    before = model.state.size
    model.state.x = model.state.x + np.array(shift)
    migrate(model)
    st, grid = model.state, model.grid
    gids = np.concatenate(comm.allgather(st.gid))
    assert gids.size == n0 and np.unique(gids).size == n0, "a GIMP was lost or duplicated"
    owner = model.background.cell_owner[grid.cell_id(grid.locate(st.x)[0])]
    assert np.all(owner == comm.rank), "a GIMP sits on the wrong rank"
    assert np.allclose(st.F, np.eye(3) + 1e-3 * st.gid[:, None, None]), "state did not travel"
    assert comm.allreduce(float(st.v.sum())) == v0 or abs(comm.allreduce(float(st.v.sum())) - v0) < 1e-15 * v0
    moved_any += comm.allreduce(abs(st.size - before))
assert comm.size == 1 or moved_any > 0, "the shifts moved no GIMP between ranks: the test is void"
if comm.rank == 0:
    print("OK", n0, moved_any)
