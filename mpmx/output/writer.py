"""Per-increment files of a run: ParaView series and the summary table.

``Octree_<n>.vtu``  background mesh: cell fields ``Sim active``, ``fill fraction``; nodal
                    ``displacement`` (the converged increment of step n; the mesh is then reset)
``mpDataV_<n>.vtu`` each GIMP drawn as its current box: ``displacement`` (from the initial
                    position), ``cauchy stress``, ``volume``, ``deformation gradient``, ``id``
                    (and ``velocity``, ``acceleration`` in a run with a dynamic stage)
``rbData_<n>.vtk``  the rigid body surface at its current place, with ``contact force`` per
                    triangle (several bodies: ``rbData_<name>_<n>.vtk``)
``rigid_body.csv``  per increment: time, displacement and force on the body (several bodies:
                    ``rigid_body_<name>.csv``), and its force-displacement plot ``.png``
``*.pvd``           one collection per series, so ParaView shows pseudo-time
``cube_summary.csv`` with ``"text data": "contact cube"``: one row appended per run

``n`` is the increment number; 0 is the initial state. Every file is written atomically.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mpmx.output import body_table
from mpmx.output.atomic import atomic_path
from mpmx.output.tables import append_csv_row, write_array_csv
from mpmx.output.vtk import PVDCollection, write_background_mesh, write_gimps, write_rigid_body


#: columns of mpData_<n>.csv, one row per GIMP (for pandas)
GIMP_COLUMNS = (["id", "X0", "Y0", "Z0", "x", "y", "z", "ux", "uy", "uz"]
                + [f"sigma_{c}" for c in ("xx", "yy", "zz", "xy", "yz", "xz")]
                + [f"eps_e_{c}" for c in ("xx", "yy", "zz", "xy", "yz", "xz")]
                + ["volume", "plastic_strain", "layer"])
#: the columns mpData_<n>.csv adds in a run with a dynamic stage: velocity [m/s], acceleration [m/s^2]
DYNAMIC_COLUMNS = ["vx", "vy", "vz", "ax", "ay", "az"]
RIGID_BODY_COLUMNS = ["increment", "time", "displacement_x", "displacement_y", "displacement_z",
                      "force_x", "force_y", "force_z"]
_VOIGT = ((0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2))


def gimp_rows(st) -> np.ndarray:
    """(N, 27) table of GIMP values: ids, positions, displacement, Cauchy stress, elastic
    logarithmic strain 1/2 ln b_e, volume, accumulated plastic strain, layer."""
    w, Q = np.linalg.eigh(st.be)
    eps = (Q * (0.5 * np.log(w))[:, None, :]) @ Q.transpose(0, 2, 1)
    cols = [st.gid[:, None].astype(float), st.X0, st.x, st.x - st.X0,
            np.stack([st.sigma[:, i, j] for i, j in _VOIGT], axis=1),
            np.stack([eps[:, i, j] for i, j in _VOIGT], axis=1),
            st.v[:, None], st.eps_p[:, None], st.material[:, None].astype(float)]
    return np.concatenate(cols, axis=1)


class OutputWriter:
    def __init__(self, out_dir: Path, output_cfg: dict, model):
        self.out_dir = Path(out_dir)
        self.cfg = output_cfg
        self.model = model
        self.vtu = output_cfg.get("vtu data", "yes") == "yes"
        self.vtk = output_cfg.get("vtk data", "yes") == "yes" and bool(model.bodies)
        self.every = int(output_cfg.get("output every", 1))
        self.csv = output_cfg.get("csv data", "no") == "yes"
        self.files: dict[str, list[Path]] = {"Octree": [], "mpDataV": [], "mpData": [],
                                             **{self.rb_series(j): [] for j in range(len(model.bodies))}}
        if not model.bodies:
            self.files["rbData"] = []
        self._series: dict[str, PVDCollection] = {}
        self._mesh = model.background.structured_mesh() if self.vtu else None

    def body_tag(self, j: int) -> str:
        """File name part of rigid body ``j``: empty for a single body, ``_<name>`` otherwise."""
        return "" if len(self.model.bodies) == 1 else f"_{self.model.bodies[j].name}"

    def rb_series(self, j: int) -> str:
        return f"rbData{self.body_tag(j)}"

    def _series_for(self, name: str) -> PVDCollection:
        if name not in self._series:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self._series[name] = PVDCollection(self.out_dir / f"{name}.pvd")
        return self._series[name]

    def _record(self, name: str, n: int, time: float, suffix: str) -> Path:
        path = self.out_dir / f"{name}_{n}{suffix}"
        self.files[name].append(path)
        return path

    def write_increment(self, n: int, time: float, du, log, last: bool = False,
                        contact=None) -> None:
        """Write the files of increment ``n`` (every ``output every`` increments and the last).

        Collective: every rank calls it; the GIMPs are gathered and rank 0 writes. ``du`` is the
        converged global increment on rank 0 (dof order; None for the initial state)."""
        if not (self.vtu or self.vtk or self.csv) or (n % self.every != 0 and not last):
            return
        from mpmx.records import gather_state, global_fill

        model = self.model
        comm = model.background.comm
        st = gather_state(comm, model.state) if (self.vtu or self.csv) else None
        tri_force = []
        if self.vtk:  # contact force per triangle of each rigid surface, summed over ranks
            for j, body in enumerate(model.bodies):
                nf = len(body.faces)
                local = contact.triangle_forces(nf, j) if contact is not None else np.zeros((nf, 3))
                tri_force.append(model.background.comm.allreduce(local))
        octree = getattr(model, "octree", None)
        fill = global_fill(comm, model.grid, model.state) if self.vtu and octree is None else None
        if self.vtu and octree is not None:  # the leaves' fill by the GIMPs of every rank
            from mpmx.octree_model import leaf_fill

            fill = leaf_fill(model)
        if model.background.comm.rank != 0:
            return
        log.storage_start()
        if self.csv:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            columns, rows = GIMP_COLUMNS, gimp_rows(st)
            if getattr(model.timeline, "any_dynamic", False):  # runs with a dynamic stage
                columns = GIMP_COLUMNS + DYNAMIC_COLUMNS
                rows = np.concatenate([rows, st.velocity, st.acceleration], axis=1)
            write_array_csv(self._record("mpData", n, time, ".csv"), columns, rows)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.vtu and octree is not None:  # the leaves of the octree (issue 14)
            from mpmx.output.vtk import write_octree_leaves

            path = self._record("Octree", n, time, ".vtu")
            write_octree_leaves(path, model, du, fill)
            self._series_for("Octree").add(time, path)
        if self.vtu and octree is None:
            points, cells = self._mesh
            bg = model.background
            nodal = np.zeros((bg.grid.num_nodes, 3)) if du is None else du.reshape(-1, 3)[bg.node_block]
            path = self._record("Octree", n, time, ".vtu")
            write_background_mesh(path, points, cells,
                                  cell_data={"Sim active": (fill > 0.0).astype(np.int32),
                                             "fill fraction": fill},
                                  point_data={"displacement": nodal})
            self._series_for("Octree").add(time, path)
        if self.vtu:
            path = self._record("mpDataV", n, time, ".vtu")
            fields = {
                "displacement": st.x - st.X0, "cauchy stress": st.sigma, "volume": st.v,
                "deformation gradient": st.F, "plastic strain": st.eps_p, "id": st.gid.astype(np.int64),
                "material": st.material.astype(np.int32)}
            if getattr(model.timeline, "any_dynamic", False):  # runs with a dynamic stage
                fields.update({"velocity": st.velocity, "acceleration": st.acceleration})
            write_gimps(path, st.x, st.l, cell_data=fields)
            self._series_for("mpDataV").add(time, path)
        if self.vtk:
            for j, body in enumerate(model.bodies):
                name = self.rb_series(j)
                path = self._record(name, n, time, ".vtk")
                write_rigid_body(path, body.vertices, body.faces,
                                 cell_data={"contact force": tri_force[j]})
                self._series_for(name).add(time, path)
        log.storage_done()

    def state_dict(self) -> dict:
        """What a checkpoint needs to continue the series: files and .pvd entries so far."""
        return {"files": {k: [str(p) for p in v] for k, v in self.files.items()},
                "series": {k: c.entries for k, c in self._series.items()}}

    def restore(self, state: dict) -> None:
        """Continue the series of a checkpointed run (rank 0 rewrites the .pvd files)."""
        self.files = {k: [Path(p) for p in v] for k, v in state["files"].items()}
        if self.model.background.comm.rank == 0:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            for name, entries in state["series"].items():
                self._series[name] = PVDCollection(self.out_dir / f"{name}.pvd", entries)

    def rigid_body_row(self, record) -> None:
        """Append increment, time, displacement and force on each rigid body to its
        rigid_body.csv (rank 0; the force is minus the contact force on the deformable body)."""
        if not self.model.bodies or self.model.background.comm.rank != 0:
            return
        self.out_dir.mkdir(parents=True, exist_ok=True)
        for j, body in enumerate(self.model.bodies):
            path = self.out_dir / f"rigid_body{self.body_tag(j)}.csv"
            if record.increment == 1 and path.exists():
                path.unlink()  # a new run starts a new table
            columns, extra = RIGID_BODY_COLUMNS, []
            if record.rotation is not None and body_table.extended(body, self.model.path, j):
                columns, extra = RIGID_BODY_COLUMNS + body_table.COLUMNS, body_table.row(record, j)
            append_csv_row(path, columns, [record.increment, record.time,
                                           *map(float, record.translation[j]),
                                           *map(float, -record.body_forces[j]), *extra])
            self.files.setdefault("rigid_body", [])
            if path not in self.files["rigid_body"]:
                self.files["rigid_body"].append(path)

    def plot_rigid_body(self) -> None:
        """rigid_body.png (one per body): force on the body against its displacement (rank 0)."""
        for j in range(len(self.model.bodies)):
            self._plot_body(self.out_dir / f"rigid_body{self.body_tag(j)}.csv", self.model.bodies[j].name)

    def _plot_body(self, path: Path, name: str) -> None:
        if self.model.background.comm.rank != 0 or not path.exists():
            return
        from matplotlib.figure import Figure  # not pyplot: the caller's backend is left alone

        t = np.genfromtxt(path, delimiter=",", names=True)
        t = np.atleast_1d(t)
        fig = Figure(figsize=(5, 4))
        ax = fig.subplots()
        u = np.sqrt(sum(t[f"displacement_{a}"] ** 2 for a in "xyz"))  # distance travelled
        moves = bool(np.any(u > 0))
        d = u if moves else t["time"]  # a fixed body (a base, a wall): against pseudo-time
        for a in "xyz":
            if np.any(t[f"force_{a}"] != 0):
                ax.plot(np.r_[0.0, d], np.r_[0.0, t[f"force_{a}"]], marker="o", ms=3, label=f"F_{a}")
        ax.set_xlabel("rigid body displacement |u| [m]" if moves else "pseudo-time")
        ax.set_ylabel(f"force on the rigid body {name} [N]")
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend()
        fig.tight_layout()
        png = path.with_suffix(".png")
        with atomic_path(png) as tmp:
            fig.savefig(tmp, format="png", dpi=120)
        self.files.setdefault("rigid_body_plot", [])
        if png not in self.files["rigid_body_plot"]:
            self.files["rigid_body_plot"].append(png)

    def finish(self, result) -> None:
        """End of run: the summary row for ``"text data": "contact cube"`` (rank 0)."""
        if self.cfg.get("text data", "none") == "contact cube" and self.model.background.comm.rank == 0:
            from mpmx.records import SUMMARY_HEADER

            self.out_dir.mkdir(parents=True, exist_ok=True)
            path = self.out_dir / "cube_summary.csv"
            pf = result.pen_factor
            pf = int(pf) if float(pf).is_integer() else pf  # "1000" as in the tutorial
            append_csv_row(path, SUMMARY_HEADER, [pf, result.final_height,
                                                  result.avg_stress_zz, result.min_rb_pos])
            self.files["summary"] = [path]
