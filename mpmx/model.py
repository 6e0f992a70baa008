"""The model a run is built on: from a validated config to the background mesh, the GIMPs (with
their initial stress), the materials, the rigid bodies, the boundary dofs and the load path
(:func:`build_model`). The load-step loop (:mod:`mpmx.simulation`) works on it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI

from mpmx.contact.penalty import FrictionHistory
from mpmx.contact.rigid import RigidBody
from mpmx.geostatic import check_yield, set_geostatic_stress
from mpmx.grid import StructuredGrid
from mpmx.loading import LoadPath, load_path
from mpmx.materials import from_layer
from mpmx.points import GimpState, fill_block, take
from mpmx.timing import Timer


@dataclass
class Model:
    """Everything the load-step loop needs, built from the input."""

    config: dict
    grid: StructuredGrid
    background: object  # mpmx.fem.Background
    state: GimpState
    materials: list
    bodies: list  # RigidBody, in input order
    bc_dofs: np.ndarray  # Dirichlet dofs from the input (rollers, fixed components)
    penalty_factor: float  # normal penalty factor of the first body (cube_summary.csv)
    ghost_value: float  # [Pa]
    ghost_fill: float  # cells filled less than this are cut (ghost penalty on their faces)
    gravity: np.ndarray  # (3,) [m/s^2], times the load path's gravity factor
    density: np.ndarray  # (n_materials,) [kg/m^3]
    path: LoadPath
    traction: tuple | None = None  # (axis, side, coordinate of the body's face, (3,) Pa) or None
    friction: list = field(default_factory=list)  # FrictionHistory (or None) per body
    timer: Timer = field(default_factory=Timer)  # seconds per phase, for the log and bench/
    eig_hint: np.ndarray | None = None  # (N, 3, 3) eigenvectors of b_e at the last step (speed only)
    free_steps: list = field(default_factory=list)  # contact.free_body.BodyStep of this step
    last_increment: object = None  # mpmx.predictor.LastIncrement: where the next Newton starts
    contact_keys: np.ndarray | None = None  # corners in contact at the last step ("first contact set")
    timeline: object = None  # mpmx.dynamics.timeline.TimeLine: physical time, dynamic stages
    octree: object = None  # mpmx.octree_model.OctreeRun with "adaptivity", else None (the uniform grid)

    @property
    def body(self) -> RigidBody | None:
        """The first rigid body (the tutorial's one), or None."""
        return self.bodies[0] if self.bodies else None


def build_model(config: dict, comm: MPI.Comm) -> Model:
    from mpmx.fem import Background  # dolfinx import deferred: config errors come first

    if config["Mesh"].get("adaptivity", "none") != "none":  # the octree mesh (issue 14)
        from mpmx.octree_model import build_octree_model

        return build_octree_model(config, comm)
    mesh = config["Mesh"]
    origin = [mesh[f"domain origin {a}"] for a in "xyz"]
    size = [mesh[f"domain size {a}"] for a in "xyz"]
    grid = StructuredGrid.from_extent(origin, size, mesh["dx refined"])

    dist = config["Initial GIMP distribution"]
    g_origin = [dist[f"Initial GIMP distribution origin {a}"] for a in "xyz"]
    g_extent = [dist[f"Initial GIMP distribution {a}"] for a in "xyz"]
    state = fill_block(g_origin, g_extent, grid.h, per_cell=dist["GIMPs per element"])
    state.velocity[:] = [dist.get(f"initial velocity {a}", 0.0) for a in "xyz"]  # [m/s]
    top = float(np.max(state.x[:, 2] + state.l[:, 2]))
    materials, density, gravity = layered_materials(config, state, top)
    traction = traction_of(config, state)

    background = Background(grid, comm)
    # each GIMP belongs to the rank owning the cell that holds its centre
    mine = background.cell_owner[grid.cell_id(grid.locate(state.x)[0])] == comm.rank
    state = take(state, np.flatnonzero(mine))
    bc_dofs = boundary_dofs(config.get("Boundary conditions", {}), background)

    blocks, bodies = rigid_bodies_of(config, top)
    pf = bodies[0].normal_penalty if bodies else 0.0
    initial_stress(config, state, materials, density, gravity, top, comm)
    ghost_value = config["Solver"]["ghost factor"] * min(m.E for m in materials)
    friction = friction_histories(bodies)
    from mpmx.dynamics.timeline import time_line

    path = load_path(config, blocks)
    timeline = time_line(config, path)  # dynamic stages: their time steps become the increments
    return Model(config=config, grid=grid, background=background, state=state,
                 materials=materials, bodies=bodies, bc_dofs=bc_dofs, penalty_factor=pf,
                 ghost_value=ghost_value, ghost_fill=float(config["Solver"]["ghost fill threshold"]),
                 gravity=gravity, density=density,
                 path=path, traction=traction, friction=friction, timeline=timeline)


def layered_materials(config: dict, state: GimpState, top: float):
    """The materials of ``"Material"``, their densities [kg/m^3] (n_layers,) and the gravity
    [m/s^2] (3,); with several layers, ``state.material`` set by the depth of each GIMP's
    centre below ``top`` [m], the top of the GIMP box (horizontal layers)."""
    layers = config["Material"]["layers"]
    if len(layers) > 1:
        depth = top - state.X0[:, 2]
        bottoms = np.array([float(lay["depth to"]) for lay in layers[:-1]])
        state.material = np.searchsorted(bottoms, depth, side="right").astype(np.int64)
    materials = [from_layer(lay, f"Material.layers[{i}]") for i, lay in enumerate(layers)]
    density = np.array([float(lay["assigned material properties"].get("density", 0.0)) for lay in layers])
    gravity = np.array([config["Solver"][f"gravity {a}"] for a in "xyz"], dtype=float)
    return materials, density, gravity


def initial_stress(config: dict, state: GimpState, materials: list, density: np.ndarray,
                   gravity: np.ndarray, top: float, comm: MPI.Comm) -> None:
    """With ``"initial stress": "K0"``: the geostatic stress of the layers below ``top`` [m],
    checked against each material's yield surface (collective)."""
    if config["Solver"].get("initial stress", "none") == "K0":
        layers = config["Material"]["layers"]
        set_geostatic_stress(state, materials, layers, density, gravity, box_top=top)
        check_yield(state, materials, layers, top, comm)


def rigid_bodies_of(config: dict, top: float) -> tuple[list, list]:
    """The rigid body blocks of the input and their :class:`RigidBody` objects (placed on the
    GIMP box top ``top`` [m] as their ``placement`` says)."""
    from mpmx.config import rigid_bodies

    blocks = rigid_bodies(config)
    where = "Rigid bodies[{}]" if config.get("Rigid bodies") is not None else "Rigid body"
    return blocks, [RigidBody.from_block(b, top, where.format(j)) for j, b in enumerate(blocks)]


def traction_of(config: dict, state) -> tuple | None:
    """``Solver.traction plane``: (axis, side, coordinate of the body's face [m], traction (3,)
    [Pa]) from the initial GIMPs (all of them, on every rank), or None."""
    plane = config["Solver"].get("traction plane", "none")
    if plane == "none":
        return None
    from mpmx.fem.background import PLANES

    axis, side = PLANES[plane]
    face = state.X0[:, axis] + (1 if side else -1) * state.l0[:, axis]
    coord = float(face.max() if side else face.min())  # the whole body is still on every rank
    return axis, side, coord, np.array([config["Solver"][f"traction {a}"] for a in "xyz"])


def friction_histories(bodies: list) -> list:
    """An empty :class:`FrictionHistory` per frictional body, None for the others."""
    return [FrictionHistory(np.zeros(0, dtype=np.int64), np.zeros((0, 3))) if b.friction > 0 else None
            for b in bodies]


def boundary_dofs(bcs: dict, background) -> np.ndarray:
    """Dofs fixed by the input: ``"roller"`` fixes the normal component on a plane, ``"fixed"``
    every component (a clamp), ``"x dof": "fixed"`` fixes that component everywhere."""
    from mpmx.fem.background import PLANES

    dofs = [np.zeros(0, dtype=np.int64)]
    for plane, (axis, _) in PLANES.items():
        kind = bcs.get(plane, "free")
        if kind == "roller":
            dofs.append(background.plane_dofs(plane, axis))
        elif kind == "fixed":
            dofs.extend(background.plane_dofs(plane, c) for c in range(3))
    for c, a in enumerate("xyz"):
        if bcs.get(f"{a} dof", "free") == "fixed":
            dofs.append(background.component_dofs(c))
    return np.unique(np.concatenate(dofs))
