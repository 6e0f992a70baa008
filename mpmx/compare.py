"""MPM against its FEM twin: run both on one input, tabulate and plot what both produce.

:func:`compare` runs the MPM problem (:func:`mpmx.simulation.simulate` on the loaded input, as
:func:`mpmx.run` does) and the FEM twin (:func:`mpmx.fem.reference.solve_reference` on the same
config), then writes a report folder (default ``compare/`` beside the input)::

    comparison.csv           one row per increment both solved (same pseudo-time)
    comparison.txt           the printed tables
    force_displacement.png   reaction on the rigid body vs its displacement, or the applied
                             weight vs the probe displacement (gravity problems)
    sigma_zz_vs_height.png   Cauchy sigma_zz at the GIMPs and at the FEM Gauss points against
                             their initial height, last increment
    mpm/                     the MPM run's files (VTU series every increment: the per-increment
                             GIMP states are read back from them)

Compared per increment (MPM value, FEM value, absolute and relative difference):

* ``reaction_z``: force of the rigid body on the body (MPM: the penalty contact force, FEM: the
  reaction of the prescribed top displacement); only with a rigid body.
* ``probe_uz``: z displacement of the probe, the initial-volume weighted mean over the GIMPs whose
  initial centres lie within ``probe_depth`` (default one cell, ``Mesh."dx refined"``) of the
  probe face: the top face, or the face opposite a clamped ("fixed") plane (a cantilever's tip).
  The FEM value is the same mean of the FEM displacement sampled at the same initial positions.
* ``sigma_zz_mean``: current-volume weighted mean of Cauchy sigma_zz (MPM: over the GIMPs, FEM:
  over the Gauss points); ``sigma_zz_min`` / ``sigma_zz_max`` the extremes over those points
  (the two sets of points differ, so the extremes differ by the sampling as well).
* ``u_l2``: ``sqrt(sum_p V0_p |u_mpm(p) - u_fem(X0_p)|^2)``, the L2 norm of the displacement
  difference over the initial configuration by the GIMP quadrature, with the same norm of the
  FEM displacement (``u_l2_fem``) and their ratio (``u_l2_rel``).
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mpmx.errors import InputError

__all__ = ["compare", "CompareResult", "Probe", "QUANTITIES"]

#: compared quantities: key -> (label, unit)
QUANTITIES = {
    "reaction_z": ("reaction z", "N"),
    "probe_uz": ("probe u_z", "m"),
    "sigma_zz_mean": ("sigma_zz mean", "Pa"),
    "sigma_zz_min": ("sigma_zz min", "Pa"),
    "sigma_zz_max": ("sigma_zz max", "Pa"),
}

_TIME_TOL = 1e-9


# ---------------------------------------------------------------------------------------- results
@dataclass
class Probe:
    """Where ``probe_uz`` is measured."""

    name: str  # "top centre" or "tip"
    axis: int  # normal of the probe face
    side: int  # 0 the minimum face of the body, 1 the maximum face
    point: np.ndarray  # (3,) centre of the probe face, initial
    depth: float  # [m] GIMPs with initial centres within this distance of the face
    gimps: np.ndarray  # (k,) GIMP ids (MPM global ids) in the probe

    def describe(self) -> str:
        p = ", ".join(f"{c:.6g}" for c in self.point)
        return (f"{self.name} ({p}): mean over the {len(self.gimps)} GIMPs within {self.depth:.4g} m "
                f"of the {'neg' if self.side == 0 else 'pos'} {'xyz'[self.axis]} face")


@dataclass
class CompareResult:
    """What :func:`compare` produced.

    ``rows``: one dict per increment both solved (FEM increment ``increment``, MPM increment
    ``mpm_increment``, pseudo-time ``time``), with ``<q>_mpm``, ``<q>_fem``, ``<q>_abs``
    (= mpm - fem) and ``<q>_rel`` (= (mpm - fem) / |fem|) for every ``q`` of ``quantities``, and
    ``u_l2``, ``u_l2_fem``, ``u_l2_rel``. ``final`` is the last row. ``mpm`` is the
    :class:`~mpmx.simulation.RunResult`, ``fem`` the :class:`~mpmx.fem.reference.ReferenceResult`.
    """

    input_path: Path
    report_dir: Path
    mpm: object
    fem: object
    probe: Probe
    quantities: list
    rows: list
    files: dict
    table: str
    notes: list = field(default_factory=list)
    mpm_states: list = field(default_factory=list, repr=False)  # per matched row: GIMP arrays

    @property
    def final(self) -> dict:
        return self.rows[-1]

    def series(self, key: str) -> np.ndarray:
        """The column ``key`` of ``rows`` (e.g. ``"reaction_z_rel"``) as an array."""
        return np.array([row[key] for row in self.rows], dtype=float)


# ---------------------------------------------------------------------------------------- MPM states
def _read_gimp_file(path: Path) -> dict:
    """GIMP arrays from an ``mpDataV_<n>.vtu`` (sorted by id): centre x, displacement u,
    Cauchy stress sigma (N, 3, 3), volume v."""
    import meshio

    m = meshio.read(path)
    cd = {k: v[0] for k, v in m.cell_data.items()}
    gid = np.asarray(cd["id"]).astype(np.int64).ravel()
    order = np.argsort(gid, kind="stable")
    n = len(gid)
    x = np.asarray(m.points, dtype=float).reshape(n, 8, 3).mean(axis=1)
    return {
        "gid": gid[order], "x": x[order],
        "u": np.asarray(cd["displacement"], dtype=float).reshape(n, 3)[order],
        "sigma": np.asarray(cd["cauchy stress"], dtype=float).reshape(n, 3, 3)[order],
        "v": np.asarray(cd["volume"], dtype=float).ravel()[order],
    }


def _mpm_states(run) -> dict:
    """{increment number: GIMP arrays} from the run's ``mpDataV`` series (0 = initial)."""
    states = {}
    for path in run.files.get("mpDataV", []):
        match = re.search(r"_(\d+)\.vtu$", str(path))
        if match:
            states[int(match.group(1))] = _read_gimp_file(Path(path))
    return states


# ---------------------------------------------------------------------------------------- probe
def _probe(config: dict, X0: np.ndarray, gid: np.ndarray, depth: float | None) -> Probe:
    dist = config["Initial GIMP distribution"]
    origin = np.array([dist[f"Initial GIMP distribution origin {a}"] for a in "xyz"], dtype=float)
    extent = np.array([dist[f"Initial GIMP distribution {a}"] for a in "xyz"], dtype=float)
    bcs = config.get("Boundary conditions") or {}
    axis, side, name = 2, 1, "top centre"
    for a, letter in enumerate("xyz"):
        for s, word in enumerate(("neg", "pos")):
            if bcs.get(f"{word} {letter}-plane") == "fixed":
                axis, side, name = a, 1 - s, "tip"  # the face opposite the clamp
                break
        else:
            continue
        break
    point = origin + 0.5 * extent
    face = origin[axis] + side * extent[axis]
    point[axis] = face
    depth = float(config["Mesh"]["dx refined"]) if depth is None else float(depth)
    if not depth > 0.0:
        raise ValueError(f"probe_depth must be positive, got {depth!r}")
    within = np.abs(X0[:, axis] - face) <= depth * (1 + 1e-9)
    if not within.any():  # thinner than one GIMP layer: take the nearest layer
        d = np.abs(X0[:, axis] - face)
        within = d <= d.min() * (1 + 1e-9)
    return Probe(name=name, axis=axis, side=side, point=point, depth=depth, gimps=gid[within])


# ---------------------------------------------------------------------------------------- table
def _diff(mpm: float, fem: float) -> tuple[float, float]:
    a = mpm - fem
    return a, (a / abs(fem) if fem != 0.0 else (0.0 if a == 0.0 else math.nan))


def _fmt(x, width=12, prec=5) -> str:
    if isinstance(x, (int, np.integer)):
        return f"{x:>{width}d}"
    if x is None or not np.isfinite(x):
        return f"{'-':>{width}}"
    return f"{x:>{width}.{prec}e}"


def _pct(x, width=9) -> str:
    if x is None or not np.isfinite(x):
        return f"{'-':>{width}}"
    return f"{100 * x:>{width - 1}.3f}%"


def format_table(result_rows: list, quantities: list, probe: Probe, header: str) -> str:
    """The printed report: per-increment table of the main quantities, then every quantity at
    the last increment."""
    lines = [header, f"probe: {probe.describe()}", ""]
    main = [q for q in ("reaction_z", "probe_uz") if q in quantities]
    head = f"{'inc':>4} {'time':>8}"
    for q in main:
        lab = QUANTITIES[q][0]
        head += f" | {lab + ' MPM':>14} {lab + ' FEM':>14} {'rel':>9}"
    head += f" | {'|du|_L2 rel':>11}"
    lines.append(head)
    lines.append("-" * len(head))
    for r in result_rows:
        line = f"{r['increment']:>4d} {r['time']:>8.4f}"
        for q in main:
            line += f" | {_fmt(r[q + '_mpm'], 14)} {_fmt(r[q + '_fem'], 14)} {_pct(r[q + '_rel'])}"
        line += f" | {_pct(r['u_l2_rel'], 11)}"
        lines.append(line)
    last = result_rows[-1]
    lines += ["", f"last increment (t = {last['time']:.4g}):",
              f"{'quantity':<16} {'unit':<6} {'MPM':>13} {'FEM':>13} {'MPM - FEM':>13} {'rel':>9}"]
    for q in quantities:
        lab, unit = QUANTITIES[q]
        lines.append(f"{lab:<16} {unit:<6} {_fmt(last[q + '_mpm'], 13)} {_fmt(last[q + '_fem'], 13)} "
                     f"{_fmt(last[q + '_abs'], 13)} {_pct(last[q + '_rel'])}")
    lines.append(f"{'|u_MPM - u_FEM|':<16} {'m^2.5':<6} {_fmt(last['u_l2'], 13)} "
                 f"{_fmt(last['u_l2_fem'], 13)} {'(|u_FEM|_L2)':>13} {_pct(last['u_l2_rel'])}")
    return "\n".join(lines) + "\n"


def _write_csv(path: Path, rows: list) -> None:
    keys = list(rows[0])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for r in rows:
            w.writerow([v if isinstance(v, (int, np.integer)) else f"{v:.12g}" for v in
                        (r[k] for k in keys)])


# ---------------------------------------------------------------------------------------- plots
def _save(fig, ax, path: Path) -> Path:
    """Grid, legend and layout, then the PNG; returns its path."""
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def _figure():
    """A figure and its axes of the report's size, without pyplot (which would change the
    caller's matplotlib backend, e.g. a notebook's)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4.5))
    return fig, fig.subplots()


def _plots(report_dir: Path, res: "CompareResult", config: dict, load: dict) -> dict:
    files = {}
    rows = res.rows
    fig, ax = _figure()
    if "reaction_z" in res.quantities:
        d = np.r_[0.0, np.abs(res.series("prescribed_uz"))]
        ax.plot(d, np.r_[0.0, np.abs(res.series("reaction_z_mpm"))], "o-", label="MPM (penalty contact)")
        ax.plot(d, np.r_[0.0, np.abs(res.series("reaction_z_fem"))], "s--", mfc="none",
                label="FEM (prescribed top displacement)")
        ax.set_xlabel("rigid body displacement |u_z| [m]")
        ax.set_ylabel("reaction force on the body |F_z| [N]")
    else:
        w = np.r_[0.0, res.series("time") * load["weight"]]
        ax.plot(np.r_[0.0, np.abs(res.series("probe_uz_mpm"))], w, "o-", label="MPM")
        ax.plot(np.r_[0.0, np.abs(res.series("probe_uz_fem"))], w, "s--", mfc="none", label="FEM")
        ax.set_xlabel(f"probe ({res.probe.name}) displacement |u_z| [m]")
        ax.set_ylabel("applied weight [N]")
    ax.set_title(f"force-displacement: {Path(res.input_path).parent.name}")
    files["force_displacement"] = _save(fig, ax, report_dir / "force_displacement.png")

    fig, ax = _figure()
    st = res.mpm_states[-1]
    fem = res.fem
    ax.plot(fem.sigma_zz_gauss[-1], fem.gauss_points[:, 2], "s", ms=3, mfc="none", alpha=0.5,
            label="FEM Gauss points")
    ax.plot(st["sigma"][:, 2, 2], st["X0"][:, 2], "o", ms=2, alpha=0.6, label="MPM GIMPs")
    if load.get("column"):
        bottom, top, g_z, rho = load["column"]
        z = np.linspace(bottom, top, 50)
        ax.plot(rho * g_z * (top - z), z, "k-", lw=1, label="rho g (L - z)")
    ax.set_xlabel("Cauchy sigma_zz [Pa]")
    ax.set_ylabel("initial height Z [m]")
    ax.set_title(f"sigma_zz at t = {rows[-1]['time']:.3g}")
    files["sigma_zz_vs_height"] = _save(fig, ax, report_dir / "sigma_zz_vs_height.png")
    return files


# ---------------------------------------------------------------------------------------- compare
def _load_info(config: dict) -> dict:
    """Total weight [N] and, for a laterally restrained column under gravity along z, the data of
    the closed form sigma_zz = rho g_z (top - z)."""
    dist = config["Initial GIMP distribution"]
    extent = np.array([dist[f"Initial GIMP distribution {a}"] for a in "xyz"], dtype=float)
    origin = np.array([dist[f"Initial GIMP distribution origin {a}"] for a in "xyz"], dtype=float)
    layer = config["Material"]["layers"][0]
    rho = float(layer["assigned material properties"].get("density", 0.0))
    g = np.array([config["Solver"].get(f"gravity {a}", 0.0) for a in "xyz"], dtype=float)
    info = {"weight": rho * float(np.linalg.norm(g)) * float(np.prod(extent)), "column": None}
    bcs = config.get("Boundary conditions") or {}
    lateral = all(bcs.get(f"{s} {a}-plane") in ("roller", "fixed") for s in ("neg", "pos") for a in "xy")
    if rho > 0 and g[0] == g[1] == 0.0 and g[2] != 0.0 and lateral and config.get("Rigid body") is None:
        info["column"] = (float(origin[2]), float(origin[2] + extent[2]), float(g[2]), rho)
    return info


def compare(input_path, output_dir=None, quiet: bool = False, n_cells=None, *, base_dir=None,
            probe_depth: float | None = None, comm=None) -> CompareResult:
    """Run the MPM problem of ``input_path`` and its FEM twin; write and return the comparison.

    ``output_dir``: the report folder (default ``compare/`` beside the input); the MPM run's
    files go to its ``mpm/`` subfolder (VTU every increment, whatever the input's
    ``"Output Data"`` says: the per-increment GIMP states are read back from them).
    ``n_cells``: the FEM mesh, cells per axis (three ints) or along the body's longest edge
    (one int); default the body's extent over ``Mesh."dx refined"``, the MPM cell size.
    ``probe_depth``: thickness [m] of the GIMP layer at the probe face (default one cell).
    ``quiet``: print nothing (the MPM log included).

    Raises :class:`~mpmx.errors.InputError` on bad input (nothing run) and
    :class:`~mpmx.errors.SolverError` when either solver fails.
    """
    from mpmx.config import load_config

    config = load_config(input_path, base_dir=base_dir)  # bad input: before the solvers start
    from mpi4py import MPI

    from mpmx.fem.reference import solve_reference
    from mpmx.simulation import simulate

    comm = comm or MPI.COMM_WORLD
    input_path = Path(config["_input_path"] or Path(config["_input_dir"]) / "<dict>")
    report_dir = Path(output_dir) if output_dir is not None else input_path.parent / "compare"
    report_dir = report_dir.expanduser().absolute()
    try:
        if comm.rank == 0:
            (report_dir / "mpm").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"report folder {report_dir}: cannot be made ({exc.strerror or exc})") from None
    comm.barrier()
    mpm_dir = report_dir / "mpm"
    out = dict(config["Output Data"])
    out.update({"vtu data": "yes", "output every": 1, "output directory": str(mpm_dir)})
    mpm_config = dict(config)
    mpm_config["Output Data"] = out

    from mpmx.errors import collective_errors

    with collective_errors(comm):
        run = simulate(mpm_config, output_dir=mpm_dir, quiet=quiet, comm=comm)
        fem = solve_reference(config, n_cells=n_cells, comm=comm)

    notes = list(fem.notes)
    states = _mpm_states(run)
    if 0 not in states:
        raise RuntimeError(f"the MPM run wrote no mpDataV_0.vtu in {mpm_dir}")
    init = states[0]
    X0, V0, gid = init["x"], init["v"], init["gid"]
    for st in states.values():
        st["X0"] = X0
    probe = _probe(config, X0, gid, probe_depth)
    in_probe = np.isin(gid, probe.gimps)
    w_probe = V0[in_probe] / V0[in_probe].sum()

    has_rb = config.get("Rigid body") is not None
    quantities = (["reaction_z"] if has_rb else []) + ["probe_uz", "sigma_zz_mean", "sigma_zz_min",
                                                       "sigma_zz_max"]
    mpm_by_time = {}
    for rec in run.increments:
        mpm_by_time.setdefault(round(rec.time / _TIME_TOL), rec)

    rows, matched = [], []
    for k in range(fem.num_increments):
        t = float(fem.time[k])
        rec = mpm_by_time.get(round(t / _TIME_TOL))
        if rec is None:
            for r in run.increments:
                if abs(r.time - t) <= _TIME_TOL:
                    rec = r
        if rec is None or rec.increment not in states:
            notes.append(f"FEM increment {k + 1} (t = {t:.6g}): no MPM increment at that time")
            continue
        st = states[rec.increment]
        u_fem_all = fem.sample(X0, k)
        szz = st["sigma"][:, 2, 2]
        mpm_vals = {
            "reaction_z": float(rec.contact_force[2]),
            "probe_uz": float(np.sum(w_probe * st["u"][in_probe, 2])),
            "sigma_zz_mean": float(np.sum(st["v"] * szz) / np.sum(st["v"])),
            "sigma_zz_min": float(szz.min()),
            "sigma_zz_max": float(szz.max()),
        }
        fem_vals = {
            "reaction_z": float(fem.reaction[k, 2]),
            "probe_uz": float(np.sum(w_probe * u_fem_all[in_probe, 2])),
            "sigma_zz_mean": float(fem.sigma_zz_mean[k]),
            "sigma_zz_min": float(fem.sigma_zz_min[k]),
            "sigma_zz_max": float(fem.sigma_zz_max[k]),
        }
        row = {"increment": k + 1, "mpm_increment": int(rec.increment), "time": t,
               "prescribed_uz": float(fem.prescribed_uz[k])}
        for q in quantities:
            a, r = _diff(mpm_vals[q], fem_vals[q])
            row.update({f"{q}_mpm": mpm_vals[q], f"{q}_fem": fem_vals[q], f"{q}_abs": a, f"{q}_rel": r})
        diff = st["u"] - u_fem_all
        l2 = math.sqrt(float(np.sum(V0[:, None] * diff**2)))
        l2_fem = math.sqrt(float(np.sum(V0[:, None] * u_fem_all**2)))
        row.update({"u_l2": l2, "u_l2_fem": l2_fem, "u_l2_rel": l2 / l2_fem if l2_fem > 0 else math.nan})
        rows.append(row)
        matched.append(st)
    if not rows:
        raise RuntimeError("no increment of the MPM run matches the FEM twin's pseudo-times")

    fem_mesh = "x".join(str(c) for c in fem.n_cells)
    header = (f"mpmx compare {input_path}\n"
              f"MPM: {len(X0)} GIMPs, h = {config['Mesh']['dx refined']:g} m, "
              f"{len(run.increments)} increments | FEM twin: {fem_mesh} hexahedra (Q1), "
              f"{fem.material} via {fem.path}")
    table = format_table(rows, quantities, probe, header)
    if notes:
        table += "notes:\n" + "".join(f"  {n}\n" for n in notes)
    result = CompareResult(input_path=input_path, report_dir=report_dir, mpm=run, fem=fem,
                           probe=probe, quantities=quantities, rows=rows,
                           files={"mpm_output": mpm_dir}, table=table, notes=notes,
                           mpm_states=matched)
    if comm.rank == 0:
        csv_path = report_dir / "comparison.csv"
        _write_csv(csv_path, rows)
        txt_path = report_dir / "comparison.txt"
        txt_path.write_text(table)
        result.files.update({"csv": csv_path, "table": txt_path})
        result.files.update(_plots(report_dir, result, config, _load_info(config)))
        if not quiet:
            print(table, end="")
            print(f"report: {report_dir}")
    return result
