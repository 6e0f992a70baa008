"""How much memory a run needs, estimated from the input alone, and the check against the machine.

The estimate is computed from counts (Python integers and floats), never by allocating
anything, so a problem far too large for the machine is refused at once.

The model, in bytes (:func:`estimate`):

- **GIMPs**: ``N`` = the product over x, y, z of the GIMP counts
  ``round(extent / spacing)``, spacing = ``dx refined`` / ``GIMPs per element``; each GIMP
  carries about :data:`GIMP_STATE_BYTES` of state arrays (positions, half-widths, volumes,
  F, b_e, sigma, trial copies, the pieces of its domain and their basis values).
- **assembly**: element matrices are built in chunks of ``min(N, CHUNK_GIMPS)`` GIMPs, each an
  :data:`STENCIL_DOFS` x :data:`STENCIL_DOFS` block of doubles (27 nodes x 3 components).
- **matrix**: ``n_dofs`` = 3 x the node count ``(nx + 1)(ny + 1)(nz + 1)`` of the background
  mesh; ``nnz`` = ``n_dofs`` x :data:`NNZ_PER_DOF` (3 components x 125 nodes of the
  5 x 5 x 5 GIMP stencil), at most ``n_dofs``\\ :sup:`2`; each entry a double and an index
  (:data:`BYTES_PER_NONZERO`).
- **linear solver** (:func:`mpmx.solver_model.solver_bytes` for the solver the run uses,
  :func:`mpmx.solver_model.choose`): a direct solver's LU factor (the fill, usually the largest
  memory of a run: :data:`~mpmx.solver_model.FILL_ENTRIES` (n_dofs / 27,783)^(4/3) entries of
  :data:`~mpmx.solver_model.FACTOR_BYTES_PER_ENTRY` bytes); a ``-reuse`` one also keeps a copy
  of the matrix its factor was made from and the GMRES basis; the iterative path its AMG
  hierarchy and Krylov basis. A direct solver whose factor would not fit is never used: the
  iterative path takes its place, and only a run that does not fit even so is refused.
- **mass** (a run with a ``dynamic`` stage): the consistent mass on the Newton matrix's
  pattern, as a PETSc matrix and a local copy (2 x the matrix), and its LU factor (a direct
  solver's fill, :func:`mpmx.solver_model.factor_bytes`), kept from the step's
  projection to its GIMP update (:class:`mpmx.dynamics.newmark.MassSolver`).
- the sum times :data:`MARGIN`.

With ``"adaptivity": "rigid body surface"`` the counts are those of the base cells
(``base element size``): a lower bound, the refined patch around the bodies is not counted.
Not modelled: the fixed cost of the Python process with dolfinx and PETSc loaded (a few
hundred MB).
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mpmx.errors import InputError

#: bytes of state per GIMP
GIMP_STATE_BYTES = 1024
#: GIMPs per chunk of element matrices (as in mpmx.assembly)
CHUNK_GIMPS = 2048
#: dofs of a GIMP's stencil: 27 nodes x 3 components
STENCIL_DOFS = 81
#: matrix entries per dof row: 3 components x 125 nodes (5 x 5 x 5)
NNZ_PER_DOF = 3 * 125
#: one matrix entry: a double (8) and an int64 index (8)
BYTES_PER_NONZERO = 8 + 8
#: safety factor on the sum
MARGIN = 1.5
#: where the available memory is read
MEMINFO = Path("/proc/meminfo")

GB = 1e9


@dataclass(frozen=True)
class MemoryEstimate:
    """The counts and the bytes of :func:`estimate` (byte counts are floats: they may be huge)."""

    cells: int
    n_dofs: int
    n_gimps: int
    state_bytes: float
    assembly_bytes: float
    matrix_bytes: float
    solver_bytes: float = 0.0  # the linear solver's own memory (LU factor, AMG, Krylov basis)
    solver: str = ""  # the solver this estimate is for
    mass_bytes: float = 0.0  # dynamic stages: the mass matrix and its LU factor

    @property
    def total_bytes(self) -> float:
        return MARGIN * (self.state_bytes + self.assembly_bytes + self.matrix_bytes + self.solver_bytes
                         + self.mass_bytes)


def _count(length: float, step: float) -> int:
    """How many steps of ``step`` make ``length`` (at least 1); the loader checked wholeness."""
    ratio = length / step if step > 0 else math.inf
    return max(int(round(ratio)), 1) if math.isfinite(ratio) else 1


def estimate(config: dict[str, Any], available: float | None = None) -> MemoryEstimate:
    """The memory model for a validated config (see the module's docstring), for the linear
    solver the run uses (:func:`mpmx.solver_model.choose`); ``available`` [bytes]: a direct
    solver whose run would need more is replaced by the iterative path (None: it fits)."""
    from mpmx import solver_model

    mesh = config["Mesh"]
    dist = config["Initial GIMP distribution"]
    dx = float(mesh["dx refined"])
    if mesh.get("adaptivity", "none") == "rigid body surface" and mesh.get("base element size"):
        dx = float(mesh["base element size"])  # the octree's base cells: its refined patch is not counted
    spacing = dx / int(dist["GIMPs per element"])
    cells_per_axis = [_count(mesh[f"domain size {a}"], dx) for a in "xyz"]
    gimps_per_axis = [_count(dist[f"Initial GIMP distribution {a}"], spacing) for a in "xyz"]
    cells = math.prod(cells_per_axis)
    n_dofs = 3 * math.prod(n + 1 for n in cells_per_axis)
    n_gimps = math.prod(gimps_per_axis)
    nnz = min(n_dofs * NNZ_PER_DOF, n_dofs * n_dofs)
    kind = str(config.get("Solver", {}).get("linear solver", "auto"))
    state = float(n_gimps) * GIMP_STATE_BYTES
    assembly = float(min(n_gimps, CHUNK_GIMPS)) * STENCIL_DOFS * STENCIL_DOFS * 8
    matrix = float(nnz) * BYTES_PER_NONZERO
    geometric = mesh.get("adaptivity", "none") == "none"  # the octree has no grid hierarchy
    solver = solver_model.choose(kind, n_dofs, "mumps", None, geometric=geometric).kind
    mass = 2.0 * matrix + solver_model.factor_bytes(n_dofs) if _dynamic(config) else 0.0  # its own KSP: no kept copy
    base = state + assembly + matrix + mass
    if (available is not None and solver not in solver_model.ITERATIVE
            and MARGIN * (base + solver_model.solver_bytes(solver, n_dofs)) > available):
        # the solver does the same (LinearSolver, solver_model.choose)
        solver = (solver_model.cheapest_iterative(n_dofs, geometric) if kind == "auto"
                  else solver_model.iterative_for(kind, geometric))
    return MemoryEstimate(
        cells=cells, n_dofs=n_dofs, n_gimps=n_gimps, state_bytes=state, assembly_bytes=assembly,
        matrix_bytes=matrix, solver_bytes=solver_model.solver_bytes(solver, n_dofs), solver=solver,
        mass_bytes=mass,
    )


def _dynamic(config: dict[str, Any]) -> bool:
    """Whether a stage of ``config`` (or its Solver) is ``dynamic``."""
    entries = [config.get("Solver", {})] + [s for s in config.get("Stages") or [] if isinstance(s, dict)]
    return any(isinstance(e, dict) and e.get("solve type") == "dynamic" for e in entries)


def estimate_memory(config: dict[str, Any]) -> int:
    """Bytes a run of ``config`` (from :func:`mpmx.config.load_config`) needs, about."""
    total = estimate(config).total_bytes
    return int(total) if math.isfinite(total) else 2**63


def available_memory() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` in bytes, or None where it cannot be read."""
    try:
        text = MEMINFO.read_text()
    except OSError:
        return None
    for line in text.splitlines():
        name, _, value = line.partition(":")
        if name == "MemAvailable":
            fields = value.split()
            try:
                return int(fields[0]) * 1024  # the value is in kB (KiB)
            except (IndexError, ValueError):
                return None
    return None


def check_memory(config: dict[str, Any], available: int | None = None) -> None:
    """Raise :class:`~mpmx.errors.InputError` when the run needs more memory than is available.

    ``available`` (bytes) defaults to :func:`available_memory`; when that cannot be read,
    nothing is checked.
    """
    if available is None:
        available = available_memory()
    if available is None:
        return
    est = estimate(config, available)
    if est.total_bytes > available:  # neither path fits: the message gives the smaller need
        est = min(est, estimate(config), key=lambda e: e.total_bytes)
    need = est.total_bytes
    if need > available:
        raise InputError(
            f"Mesh, Initial GIMP distribution: the run ({_g(est.cells)} cells, "
            f"{_g(est.n_dofs)} dofs, {_g(est.n_gimps)} GIMPs, linear solver {est.solver}) "
            f"needs about {_g(need / GB)} GB, "
            f"this machine has {_g(available / GB)} GB available (MemAvailable in /proc/meminfo)")


def _g(x: float) -> str:
    """Three significant digits, for counts and sizes however large."""
    try:
        return f"{x:.3g}"
    except OverflowError:  # an int beyond float
        return f"1e{int(math.log10(x))}"


#: mallopt(3) parameter numbers (glibc's malloc.h)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: the thresholds a run sets: blocks up to 1 GB come from the heap, which is never trimmed
RUN_THRESHOLDS = {M_MMAP_THRESHOLD: 1 << 30, M_TRIM_THRESHOLD: (1 << 31) - 1}
#: glibc's start-up value of both thresholds, 128 KiB (mallopt(3))
GLIBC_DEFAULT_THRESHOLD = 128 * 1024
_TUNABLES = {M_MMAP_THRESHOLD: ("glibc.malloc.mmap_threshold", "MALLOC_MMAP_THRESHOLD_"),
             M_TRIM_THRESHOLD: ("glibc.malloc.trim_threshold", "MALLOC_TRIM_THRESHOLD_")}
_depth = 0  # nesting of keep_freed_memory(): only the outermost sets and restores


def _mallopt(param: int, value: int) -> bool:
    """glibc's ``mallopt(param, value)``; False where it refuses or there is no glibc."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(ctypes.c_int(param), ctypes.c_int(value)))
    except (OSError, AttributeError):
        return False


def startup_thresholds(environ=None) -> dict[int, int]:
    """The malloc thresholds [bytes] glibc took when the process started: from
    ``GLIBC_TUNABLES`` (``glibc.malloc.mmap_threshold``, ``glibc.malloc.trim_threshold``) or the
    older ``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_``, else its default of 128 KiB."""
    import os

    environ = os.environ if environ is None else environ
    tunables = dict(item.partition("=")[::2] for item in environ.get("GLIBC_TUNABLES", "").split(":"))
    values = {}
    for param, (tunable, alias) in _TUNABLES.items():
        text = tunables.get(tunable) or environ.get(alias)
        try:
            values[param] = int(text, 0) if text else GLIBC_DEFAULT_THRESHOLD
        except ValueError:
            values[param] = GLIBC_DEFAULT_THRESHOLD
    return values


@contextmanager
def keep_freed_memory():
    """Within the block, glibc keeps freed large blocks for reuse instead of returning them to
    the system; the thresholds are restored on leaving it (also on an exception), so that a
    library call (mpmx.run in a notebook) leaves the process's malloc as it found it.

    Every load step allocates arrays of tens of MB (GIMP basis, trial state, matrix values).
    glibc serves blocks above its mmap threshold (at most 32 MB by default) with fresh mappings
    and unmaps them when freed, so each step pays the page faults of first touch again
    (measured on the 2-core Debian VM: a 64 MB ``np.zeros`` written once took 44 ms, 14 ms once
    its pages are kept). With a 1 GB threshold and no trimming the freed blocks stay in the heap
    and the next step reuses them; the resident size stays at the run's peak.

    glibc has no getter for these settings: they are restored to their start-up values
    (:func:`startup_thresholds`). Two things cannot be restored: a value that the process set
    itself with mallopt before (it becomes the start-up one), and glibc's dynamic raising of
    the mmap threshold (up to 32 MB as large blocks are freed), which any mallopt of a threshold
    switches off for the rest of the process. Yields whether glibc accepted both settings (False
    on other C libraries: nothing changes). Nested blocks leave it to the outermost."""
    global _depth
    changed = []
    if _depth == 0:
        changed = [param for param, value in RUN_THRESHOLDS.items() if _mallopt(param, value)]
    _depth += 1
    try:
        yield _depth > 1 or len(changed) == len(RUN_THRESHOLDS)
    finally:
        _depth -= 1
        restore = startup_thresholds() if changed else {}
        for param in reversed(changed):
            _mallopt(param, restore[param])
