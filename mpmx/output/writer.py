"""Per-increment files of a run: ParaView series and the summary table.

``Octree_<n>.vtu``  background mesh: cell fields ``Sim active``, ``fill fraction``; nodal
                    ``displacement`` (the converged increment of step n; the mesh is then reset)
``mpDataV_<n>.vtu`` each GIMP drawn as its current box: ``displacement`` (from the initial
                    position), ``cauchy stress``, ``volume``, ``deformation gradient``, ``id``
``rbData_<n>.vtk``  the rigid body surface at its current place
``*.pvd``           one collection per series, so ParaView shows pseudo-time
``cube_summary.csv`` with ``"text data": "contact cube"``: one row appended per run

``n`` is the increment number; 0 is the initial state. Every file is written atomically.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mpmx.output.tables import append_csv_row
from mpmx.output.vtk import PVDCollection, write_background_mesh, write_gimps, write_rigid_body


class OutputWriter:
    def __init__(self, out_dir: Path, output_cfg: dict, model):
        self.out_dir = Path(out_dir)
        self.cfg = output_cfg
        self.model = model
        self.vtu = output_cfg.get("vtu data", "yes") == "yes"
        self.vtk = output_cfg.get("vtk data", "yes") == "yes" and model.body is not None
        self.every = int(output_cfg.get("output every", 1))
        self.files: dict[str, list[Path]] = {"Octree": [], "mpDataV": [], "rbData": []}
        self._series: dict[str, PVDCollection] = {}
        self._mesh = model.background.structured_mesh() if self.vtu else None

    def _series_for(self, name: str) -> PVDCollection:
        if name not in self._series:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self._series[name] = PVDCollection(self.out_dir / f"{name}.pvd")
        return self._series[name]

    def _record(self, name: str, n: int, time: float, suffix: str) -> Path:
        path = self.out_dir / f"{name}_{n}{suffix}"
        self.files[name].append(path)
        return path

    def write_increment(self, n: int, time: float, du, log, last: bool = False) -> None:
        """Write the files of increment ``n`` (every ``output every`` increments and the last).

        Collective: every rank calls it; the GIMPs are gathered and rank 0 writes. ``du`` is the
        converged global increment on rank 0 (dof order; None for the initial state)."""
        if not (self.vtu or self.vtk) or (n % self.every != 0 and not last):
            return
        from mpmx.simulation import gather_state, global_fill

        model = self.model
        st = gather_state(model) if self.vtu else None
        fill = global_fill(model) if self.vtu else None
        if model.background.comm.rank != 0:
            return
        log.storage_start()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if self.vtu:
            points, cells = self._mesh
            bg = model.background
            nodal = np.zeros((bg.grid.num_nodes, 3)) if du is None else du.reshape(-1, 3)[bg.node_block]
            path = self._record("Octree", n, time, ".vtu")
            write_background_mesh(path, points, cells,
                                  cell_data={"Sim active": (fill > 0.0).astype(np.int32),
                                             "fill fraction": fill},
                                  point_data={"displacement": nodal})
            self._series_for("Octree").add(time, path)
            path = self._record("mpDataV", n, time, ".vtu")
            write_gimps(path, st.x, st.l, cell_data={
                "displacement": st.x - st.X0, "cauchy stress": st.sigma, "volume": st.v,
                "deformation gradient": st.F, "id": st.gid.astype(np.int64),
                "material": st.material.astype(np.int32)})
            self._series_for("mpDataV").add(time, path)
        if self.vtk:
            path = self._record("rbData", n, time, ".vtk")
            write_rigid_body(path, model.body.vertices, model.body.faces)
            self._series_for("rbData").add(time, path)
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

    def finish(self, result) -> None:
        """End of run: the summary row for ``"text data": "contact cube"`` (rank 0)."""
        if self.cfg.get("text data", "none") == "contact cube" and self.model.background.comm.rank == 0:
            from mpmx.simulation import SUMMARY_HEADER

            self.out_dir.mkdir(parents=True, exist_ok=True)
            path = self.out_dir / "cube_summary.csv"
            pf = result.pen_factor
            pf = int(pf) if float(pf).is_integer() else pf  # "1000" as in the tutorial
            append_csv_row(path, SUMMARY_HEADER, [pf, result.final_height,
                                                  result.avg_stress_zz, result.min_rb_pos])
            self.files["summary"] = [path]
