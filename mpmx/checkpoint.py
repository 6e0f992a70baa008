"""Checkpoints: the whole state of a run every N increments, and restarting from one.

``checkpoint_<n>/`` holds ``meta.json`` (increment, pseudo-time, increment size, history, the
output series written so far, rank count, a fingerprint of the problem) and one
``gimps_rank<r>.npy`` per rank (every GIMP array, packed, float64: exact), and
``friction_<j>.npz`` per frictional rigid body (the corners' tangential forces), ``octree.npz``
on the octree mesh (the leaves, the next split GIMP id, the leaf counts), the committed
pose of each rigid body with free dofs (in ``meta.json``), and
``eig_rank<r>.npy``, the eigenvectors of b_e where the next step's eigen-solves start (they
change the result only at round-off, but a restart continues bit for bit). The folder is
written under a temporary name and renamed, so a killed run never leaves half a checkpoint.
A restart with the same input and the same rank count continues bit for bit.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from mpmx.errors import InputError
from mpmx.points import pack, take, unpack

#: the rigid bodies' pose, rates, torque and contact force parts in each increment record (optional)
BODY_RECORD = ("rotation", "centre", "torque", "velocity", "angular_velocity", "normal_force",
               "friction", "slip_fraction")
#: a free body's Newmark rates (contact.body_dynamics.BodyMotion), in its order
BODY_RATES = ("velocity", "acceleration", "angular_velocity", "angular_acceleration",
              "contact_acceleration")
FORMAT = 4  # 2: GIMPs carry the accumulated plastic strain; 3: friction forces, forces per body;
#            4: GIMP velocities and accelerations (dynamic stages)


def fingerprint(config: dict) -> str:
    """Hash of every block that defines the problem (everything but the output settings)."""
    physics = {k: v for k, v in config.items() if not k.startswith("_") and k != "Output Data"}
    return hashlib.sha256(json.dumps(physics, sort_keys=True, default=str).encode()).hexdigest()


def write_checkpoint(out_dir: Path, model, increment: int, t: float, dt: float, history: list,
                     writer, solver=None) -> Path:
    """Write ``out_dir/checkpoint_<increment>`` (collective); with the linear ``solver``'s
    state (:meth:`mpmx.fem.LinearSolver.state_dict`)."""
    comm = model.background.comm
    final = Path(out_dir) / f"checkpoint_{increment}"
    tmp = Path(out_dir) / f".checkpoint_{increment}.tmp"
    if comm.rank == 0:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
    comm.Barrier()
    np.save(tmp / f"gimps_rank{comm.rank}.npy", pack(model.state))
    if model.eig_hint is not None:  # where the next step's eigen-solves start: bit for bit
        np.save(tmp / f"eig_rank{comm.rank}.npy", model.eig_hint)
    last = model.last_increment
    if last is not None:  # where the next increment's Newton starts (the predictor): bit for bit
        np.savez(tmp / f"predictor_rank{comm.rank}.npz", du=last.du, dt=last.dt, stage=last.stage)
    comm.Barrier()
    if comm.rank == 0:
        for j, h in enumerate(model.friction):
            if h is not None:
                np.savez(tmp / f"friction_{j}.npz", keys=h.keys, f_T=h.f_T,
                         slip=h.slip if h.slip is not None else np.zeros(h.keys.size, dtype=bool))
        if model.contact_keys is not None:  # the first contact set of the next increment
            np.save(tmp / "contact_keys.npy", model.contact_keys)
        run = model.octree
        if run is not None and run.mesh is not None:  # the leaves (a stage that keeps them)
            np.savez(tmp / "octree.npz", levels=run.mesh.tree.levels, anchors=run.mesh.tree.anchors,
                     next_gid=run.next_gid, history=np.asarray(run.history, dtype=np.int64).reshape(-1, 3))
        meta = {
            "format": FORMAT, "increment": increment, "time": t, "dt": dt, "ranks": comm.size,
            "fingerprint": fingerprint(model.config),
            "history": [{"increment": h.increment, "time": h.time, "dt": h.dt, "errors": h.errors,
                         "cuts": h.cuts, "contact_force": list(map(float, h.contact_force)),
                         "body_forces": np.asarray(h.body_forces).tolist(),
                         "translation": np.asarray(h.translation).tolist(), "gimps": int(h.gimps),
                         **{k: np.asarray(getattr(h, k)).tolist() for k in BODY_RECORD
                            if getattr(h, k, None) is not None}}
                        for h in history],
            "bodies": [None if b.committed is None else
                       {"translation": b.committed[0].tolist(), "quaternion": b.committed[1].tolist(),
                        "last_motion": b.last_motion,
                        "rates": None if b.motion is None else
                        [np.asarray(getattr(b.motion, k)).tolist() for k in BODY_RATES]}
                       for b in model.bodies],
            "writer": writer.state_dict(),
            "solver": None if solver is None else solver.state_dict(),
        }
        (tmp / "meta.json").write_text(json.dumps(meta))
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
    comm.Barrier()
    return final


def read_checkpoint(path: Path, model) -> dict:
    """Load a checkpoint into ``model`` (its GIMPs on this rank); returns the metadata."""
    from mpmx.contact.penalty import FrictionHistory
    from mpmx.records import IncrementRecord

    comm = model.background.comm
    path = Path(path)
    try:
        meta = json.loads((path / "meta.json").read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"--restart: {path} is not a readable mpmx checkpoint ({exc})") from None
    if meta.get("format") != FORMAT:
        raise InputError(f"--restart: {path} has checkpoint format {meta.get('format')}, "
                         f"expected {FORMAT}")
    if meta["ranks"] != comm.size:
        raise InputError(f"--restart: {path} was written by {meta['ranks']} rank(s); restart it "
                         f"with mpirun -n {meta['ranks']} (this run has {comm.size})")
    if meta["fingerprint"] != fingerprint(model.config):
        raise InputError(f"--restart: {path} was written for a different problem (the input "
                         "changed outside \"Output Data\")")
    state = unpack(np.load(path / f"gimps_rank{comm.rank}.npy"))
    order = np.argsort(state.gid, kind="stable")
    model.state = take(state, order)
    hint = path / f"eig_rank{comm.rank}.npy"
    model.eig_hint = np.load(hint)[order] if hint.exists() else None
    last = path / f"predictor_rank{comm.rank}.npz"
    if last.exists():
        from mpmx.predictor import LastIncrement

        data = np.load(last)
        model.last_increment = LastIncrement(data["du"], float(data["dt"]), int(data["stage"]))
    if (path / "contact_keys.npy").exists():
        model.contact_keys = np.load(path / "contact_keys.npy")
    meta["history"] = [IncrementRecord(h["increment"], h["time"], h["dt"], h["errors"], h["cuts"],
                                       np.array(h["contact_force"]), np.array(h["body_forces"]),
                                       np.array(h["translation"]),
                                       gimps=int(h.get("gimps", 0)),
                                       **{k: np.array(h[k]) for k in BODY_RECORD if k in h})
                       for h in meta["history"]]
    for body, b in zip(model.bodies, meta.get("bodies") or []):  # free bodies' committed poses
        if b is not None:
            body.committed = (np.array(b["translation"]), np.array(b["quaternion"]))
            body.last_motion = float(b["last_motion"])
            body.move_to(*body.committed)
            if b.get("rates") is not None:  # velocities and accelerations (dynamic stages)
                from mpmx.contact.body_dynamics import BodyMotion

                body.motion = BodyMotion(*map(np.array, b["rates"]))
    if model.octree is not None and (path / "octree.npz").exists():
        from mpmx.octree_model import restore_leaves

        data = np.load(path / "octree.npz")
        restore_leaves(model, data["levels"], data["anchors"], int(data["next_gid"]), data["history"])
    for j, h in enumerate(model.friction):  # the corners' friction forces (replicated)
        if h is not None:
            data = np.load(path / f"friction_{j}.npz")
            model.friction[j] = FrictionHistory(data["keys"], data["f_T"], data["slip"])
    return meta
