"""Runs on the octree mesh (Mesh.adaptivity, mpmx/octree_model.py): the uniform octree gives the
uniform path's tutorial row, the tutorial refined at the contact face gives the Hencky stress,
the refinement follows a sphere and stays 2:1 balanced, GIMPs entering smaller leaves are split
conserving volume and mass, the Octree_<n>.vtu leaves and the log, the input checks, and mpirun."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest
import trimesh
from mpi4py import MPI

import mpmx
from conftest import TUTORIAL, pressed_block, write_input
from mpmx.errors import InputError


def tutorial(**mesh) -> dict:
    d = json.loads(TUTORIAL.read_text())
    d["Mesh"].update(mesh)
    return d


def run(d: dict, folder: Path, quiet: bool = True):
    cfg = mpmx.load_config(d, base_dir=TUTORIAL.parent)
    return mpmx.run(cfg, output_dir=folder, quiet=quiet)


def hencky(L: float, E: float = 1e6, L0: float = 0.8) -> float:
    return E * np.log(L / L0) * L0 / L


def test_uniform_octree_gives_the_uniform_tutorial_row(tmp_path):
    """`uniform`: the octree path with every leaf at dx refined solves the same problem as the
    structured path: the summary row agrees to round-off (the tutorial row itself is fixed, to
    the last digits the CPU decides: 0.6000191760613223 and -383521.2264361261 on the Intel
    machines of earlier sessions, ...3222 and ...2605 on an AMD EPYC, ...3224 and ...268 there
    with MPMX_COMPILED=0)."""
    ref = run(tutorial(), tmp_path / "none").summary
    octree = run(tutorial(adaptivity="uniform"), tmp_path / "uniform").summary
    assert ref["final_height"] == pytest.approx(0.6000191760613223, rel=1e-14, abs=0)
    assert ref["avg_stress_zz"] == pytest.approx(-383521.2264361261, rel=1e-14, abs=0)
    for key in ("final_height", "avg_stress_zz", "min_rb_pos"):
        assert octree[key] == pytest.approx(ref[key], rel=1e-12, abs=0)


@pytest.fixture(scope="module")
def refined_cube(tmp_path_factory):
    """The tutorial with 0.2 m leaves where the rigid cube's face is, 0.4 m base cells below."""
    folder = tmp_path_factory.mktemp("refined_cube")
    d = tutorial(**{"adaptivity": "rigid body surface", "dx refined": 0.2, "base element size": 0.4})
    return run(d, folder, quiet=False), folder


def test_tutorial_refined_at_the_contact_face_gives_hencky(refined_cube, capfd):
    result, folder = refined_cube
    s = result.summary
    assert s["final_height"] == pytest.approx(0.6, abs=1e-4)
    assert s["avg_stress_zz"] == pytest.approx(hencky(s["final_height"]), rel=1e-6)
    # the stress is uniform: every GIMP, coarse and split, carries the Hencky stress
    assert np.abs(result.state.sigma[:, 2, 2] / hencky(s["final_height"]) - 1).max() < 1e-6
    assert np.unique(result.state.v0).size == 2  # coarse (0.4 m cells) and fine GIMPs


def test_octree_output_and_log(refined_cube):
    result, folder = refined_cube
    files = sorted(folder.glob("Octree_*.vtu"), key=lambda p: int(p.stem.split("_")[1]))
    assert len(files) == 21 and (folder / "Octree.pvd").exists()
    mesh = meshio.read(files[-1])
    cells = mesh.cells_dict["hexahedron"]
    data = {k: v[0] for k, v in mesh.cell_data.items()}
    assert set(data) >= {"Sim active", "fill fraction", "level"}
    assert len(cells) == 4 + 32  # 4 base cells below, 32 refined leaves at the top
    assert sorted(np.unique(data["level"])) == [0, 1]
    size = data["cell size"]
    # the fill fractions add up to the GIMPs' current volume
    assert np.sum(data["fill fraction"] * size**3) == pytest.approx(result.state.v.sum(), rel=1e-12)
    assert np.all(data["Sim active"] == 1)
    # the refined leaves are where the body is: the top layer
    centres = mesh.points[cells].mean(axis=1)
    assert np.all(centres[data["level"] == 1][:, 2] > 0.4)


def test_log_prints_leaves_and_dofs(tmp_path, capfd):
    d = tutorial(**{"adaptivity": "rigid body surface", "dx refined": 0.2, "base element size": 0.4})
    d["Solver"]["number of increments"] = 2
    d["Rigid body"]["prescribed displacement z"] = -0.02
    run(d, tmp_path, quiet=False)
    out = capfd.readouterr().out
    lines = [line for line in out.splitlines() if line.startswith("octree:")]
    assert len(lines) == 2
    assert lines[0] == "octree: 36 leaves (by level 4/32), 68 nodes, 204 dofs, 288 GIMPs"


def sphere_input(folder: Path, h: float, base: float, depth: float, increments: int = 2) -> dict:
    """A rigid sphere (radius 0.2 m, an icosphere of 5 subdivisions) pressed ``depth`` into a
    quarter block 0.2 x 0.2 x 0.2 m (rollers on the symmetry planes and the base)."""
    sphere = trimesh.creation.icosphere(5, radius=0.2)
    sphere.apply_translation([0.0, 0.0, 0.4])
    sphere.export(folder / "sphere.stl")
    return {
        "Mesh": {"domain size x": 0.2, "domain size y": 0.2, "domain size z": 0.2, "dx refined": h,
                 "adaptivity": "rigid body surface", "base element size": base},
        "Initial GIMP distribution": {f"Initial GIMP distribution {a}": 0.2 for a in "xyz"},
        "Boundary conditions": {"neg x-plane": "roller", "neg y-plane": "roller", "neg z-plane": "roller"},
        "Material": {"number of layers": 1, "layers": [{"type": "Elastic", "assigned material properties":
                                                        {"E": 1e6, "nu": 0.3, "density": 1000.0}}]},
        "Rigid body": {"geometry": str(folder / "sphere.stl"), "placement": "as given",
                       "prescribed displacement z": -depth, "normal penalty factor": 50},
        "Solver": {"solve type": "static", "number of increments": increments},
        "Output Data": {"vtu data": "no", "vtk data": "no"},
    }


def test_refinement_follows_the_sphere_and_stays_balanced(tmp_path):
    from mpmx.octree_model import build_octree_model, step_tree

    d = sphere_input(tmp_path, 0.0125, 0.05, 0.01)
    model = build_octree_model(mpmx.load_config(d, base_dir=tmp_path), MPI.COMM_SELF)
    body = model.bodies[0]
    sizes = []
    for depth in (0.002, 0.005, 0.01):
        body.move_to(np.array([0.0, 0.0, -depth]))
        tree = step_tree(model.octree, [body])
        assert tree.is_balanced()
        # every leaf holding a point of the sphere's surface inside the block is at dx refined
        v = body.vertices
        inside = np.all((v > 1e-9) & (v < 0.2 - 1e-9), axis=1)
        leaves = tree.locate(v[inside])
        assert inside.sum() > 0 and np.all(tree.levels[leaves] == tree.max_level)
        assert tree.levels.min() == 0  # coarse base cells far from the sphere
        sizes.append(int(np.sum(tree.levels == tree.max_level)))
    assert sizes[0] < sizes[1] < sizes[2]  # the refined patch grows with the contact


def test_gimps_entering_smaller_leaves_split_conserving_volume_and_mass(tmp_path):
    """Pressed in, the sphere's refined patch reaches GIMPs born in coarse leaves: they split
    (never merged), and the total initial volume (and so the mass) stays what it was."""
    d = sphere_input(tmp_path, 0.0125, 0.05, 0.008, increments=2)
    from mpmx.octree_model import build_octree_model

    start = build_octree_model(mpmx.load_config(d, base_dir=tmp_path), MPI.COMM_SELF).state
    result = run(d, tmp_path / "out")
    st = result.state
    assert st.size > start.size + 50  # splits happened
    assert np.unique(st.gid).size == st.size
    assert st.v0.sum() == pytest.approx(start.v0.sum(), rel=1e-14)
    assert np.sum(1000.0 * st.v0) == pytest.approx(1000.0 * 0.2**3, rel=1e-14)
    assert result.increments[-1].contact_force[2] < 0  # the sphere pushes the block down


def test_octree_input_errors(tmp_path):
    def message(d):
        with pytest.raises(InputError) as err:
            mpmx.load_config(d, base_dir=TUTORIAL.parent)
        return str(err.value)

    d = tutorial(**{"adaptivity": "rigid body surface", "base element size": 1.2})
    assert "Mesh.base element size: 1.2 is not 'dx refined' = 0.4 times 1, 2, 4" in message(d)
    d = tutorial(**{"adaptivity": "uniform", "dx refined": 0.1, "base element size": 0.4})
    d["Mesh"]["domain size x"] = 1.0
    assert "Mesh.domain size x: 1 is not a whole number of 'base element size' = 0.4" in message(d)
    d = tutorial(adaptivity="rigid body surface")
    del d["Rigid body"]
    assert "Mesh.adaptivity: 'rigid body surface' refines around a rigid body" in message(d)
    d = tutorial(adaptivity="uniform")
    d["Solver"]["F-bar"] = "yes"
    assert "Solver.F-bar: not available on the octree mesh" in message(d)
    d = tutorial(adaptivity="octree")
    assert "Mesh.adaptivity" in message(d)
    d = tutorial(**{"adaptivity": "rigid body surface", "refinement buffer": -0.1})
    assert "Mesh.refinement buffer" in message(d)


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="no mpirun")
def test_mpirun_with_an_octree_runs(tmp_path):
    """``mpmx run`` under mpirun with an octree (once refused): it runs, and rank 0 alone logs
    the leaves and dofs (tests/test_octree_parallel.py compares the answers)."""
    def edit(d):
        d["Mesh"].update({"adaptivity": "rigid body surface", "dx refined": 0.2, "base element size": 0.4})
        d["Solver"]["number of increments"] = 2
        d["Rigid body"]["prescribed displacement z"] = -0.02
        d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    inp = write_input(tmp_path, edit)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    proc = subprocess.run([shutil.which("mpirun"), "-n", "2", "--oversubscribe", sys.executable, "-m",
                           "mpmx", "run", str(inp)], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = [line for line in proc.stdout.splitlines() if line.startswith("octree:")]
    assert lines == ["octree: 36 leaves (by level 4/32), 68 nodes, 204 dofs, 288 GIMPs"] * 2
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("example, rtol", [("sliding_block", 1e-9), ("column", 1e-9), ("footing_rotation", 5e-4)])
def test_uniform_octree_matches_the_grid_with_friction_stages_and_gravity(tmp_path, example, rtol):
    """The octree code on a uniform mesh against the structured path: two rigid bodies with
    Coulomb friction over two stages (sliding_block), a column under its own weight (column):
    forces and stresses agree to 1e-9 (measured 6e-11 and 3e-11); a footing pressed, then
    turned about its edge (footing_rotation): forces and the mean stress to 5e-4 (measured
    2e-5, and 1.3e-4 once the octree summed its contact stiffness per leaf, a change of
    5e-16 in the matrix: the structured path's own numpy and compiled twins differ by 2.5e-5
    there, an edge contact whose equilibrium the round-off moves within the Newton tolerance;
    the stresses at the edge then differ by up to 1 %)."""
    path = Path(__file__).resolve().parents[1] / "examples" / example / "input_data.json"
    out = {}
    for adaptivity in ("none", "uniform"):
        d = json.loads(path.read_text())
        d["Mesh"]["adaptivity"] = adaptivity
        d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
        r = mpmx.run(mpmx.load_config(d, base_dir=path.parent), output_dir=tmp_path / adaptivity, quiet=True)
        out[adaptivity] = (np.array([rec.contact_force for rec in r.increments]), r.state)
    (f0, s0), (f1, s1) = out["none"], out["uniform"]
    if np.abs(f0).max() > 0:
        assert np.abs(f1 - f0).max() < rtol * np.abs(f0).max()
    assert np.array_equal(s0.gid, s1.gid)
    if rtol <= 1e-9:
        assert np.abs(s1.sigma - s0.sigma).max() < rtol * np.abs(s0.sigma).max()
    mean = [(s.v[:, None, None] * s.sigma).sum(axis=0) / s.v.sum() for s in (s0, s1)]
    assert np.abs(mean[1] - mean[0]).max() < rtol * np.abs(mean[0]).max()


@pytest.mark.parametrize("solver", ["cg-gamg"])
def test_iterative_and_kept_solvers_follow_the_refined_mesh(tmp_path, solver):
    """The dofs change with the refinement (561, 561, 726): the solver is made anew for a new size
    (a reset GAMG kept its old levels: "Cannot change local size of Amat"), and gives MUMPS's
    forces."""
    out = {}
    for kind in ("mumps", solver):
        res = mpmx.run(pressed_block(tmp_path / kind, kind), output_dir=tmp_path / kind / "out", quiet=True)
        out[kind] = np.array([rec.contact_force for rec in res.increments])
    assert np.abs(out[solver] - out["mumps"]).max() <= 1e-8 * np.abs(out["mumps"]).max()


def test_adaptivity_per_stage(tmp_path, capfd):
    """Stages[k].adaptivity: the tutorial cube pressed in three stages of 4 increments. Stage 1
    `none`: the leaves stay the base cells of 0.4 m; stage 2 `rigid body surface`: the leaves
    under the cube's face are refined to 0.2 m; stage 3 `none`: the refined leaves stay as stage 2
    left them. The stress is Hencky's at the final height to 1e-6 all the same."""
    d = tutorial(**{"adaptivity": "rigid body surface", "dx refined": 0.2, "base element size": 0.4})
    d["Rigid body"].pop("prescribed displacement z", None)
    d["Solver"].pop("number of increments", None)
    d["Stages"] = [{"name": "coarse", "adaptivity": "none", "number of increments": 4,
                    "rigid bodies": [{"displacement z": -0.08}]},
                   {"name": "refined", "number of increments": 4, "rigid bodies": [{"displacement z": -0.06}]},
                   {"name": "kept", "adaptivity": "none", "number of increments": 4,
                    "rigid bodies": [{"displacement z": -0.06}]}]
    result = run(d, tmp_path, quiet=False)
    log = capfd.readouterr().out
    leaves = [int(line.split("octree: ")[1].split()[0]) for line in log.splitlines() if "octree: " in line]
    assert len(leaves) == 12
    assert leaves[:4] == [8] * 4  # 2 x 2 x 2 base cells (the GIMP box fills them)
    assert leaves[4] > 8 and len(set(leaves[4:])) == 1  # refined at the face, then kept
    s = result.summary
    assert s["min_rb_pos"] == pytest.approx(0.6, abs=1e-12)
    assert s["avg_stress_zz"] == pytest.approx(hencky(s["final_height"]), rel=1e-6)


def test_stage_adaptivity_needs_an_octree(tmp_path):
    d = tutorial()
    d["Solver"].pop("number of increments", None)
    d["Stages"] = [{"number of increments": 2, "adaptivity": "rigid body surface"}]
    with pytest.raises(InputError) as err:
        mpmx.load_config(d, base_dir=TUTORIAL.parent)
    assert ("Stages[0].adaptivity: 'rigid body surface' refines an octree, and the mesh is the "
            "uniform grid (Mesh.adaptivity 'none')") in str(err.value)


def test_free_body_on_the_octree(tmp_path):
    """A plate free in z resting under its weight on the elastic layer (tests/test_free_body.py
    resting_block): on the uniform octree the structured path's answer to 1e-9; refined at the
    plate (0.1 m leaves on 0.2 m base cells) it still settles where its weight is carried, by
    Hencky's 1D compression, to 1e-6."""
    from test_free_body import G, H, hencky_stretch, resting_block

    mass = 6400.0
    out = {}
    for kind, mesh in (("none", {}), ("uniform", {"adaptivity": "uniform"}),
                       ("refined", {"adaptivity": "rigid body surface", "dx refined": 0.1,
                                    "base element size": 0.2})):
        (tmp_path / kind).mkdir()
        inp = resting_block(tmp_path / kind, mass)
        d = json.loads(inp.read_text())
        d["Mesh"].update(mesh)
        d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
        out[kind] = mpmx.run(mpmx.load_config(d, base_dir=inp.parent), output_dir=tmp_path / kind / "out",
                             quiet=True)
    f = {k: np.array([rec.body_forces[0] for rec in r.increments]) for k, r in out.items()}
    assert np.abs(f["uniform"] - f["none"]).max() < 1e-9 * np.abs(f["none"]).max()
    assert out["uniform"].final_height == pytest.approx(out["none"].final_height, rel=1e-12)
    W = mass * G
    assert -f["refined"][-1][2] == pytest.approx(W, rel=1e-6)
    assert out["refined"].final_height == pytest.approx(H * hencky_stretch(W / 0.8**2), rel=1e-6)


def test_restart_on_the_octree_is_bit_for_bit(tmp_path):
    """The three-stage run of test_adaptivity_per_stage (coarse, refined, kept) with a
    checkpoint every 2 increments, restarted from the one at the end of the refined stage: the kept
    stage's leaves come from the checkpoint, the split GIMPs' ids from its next id, and the
    final state, forces and Newton history are those of the uninterrupted run, bit for bit."""
    d = tutorial(**{"adaptivity": "rigid body surface", "dx refined": 0.2, "base element size": 0.4})
    d["Rigid body"].pop("prescribed displacement z", None)
    d["Solver"].pop("number of increments", None)
    d["Stages"] = [{"adaptivity": "none", "number of increments": 2, "rigid bodies": [{"displacement z": -0.08}]},
                   {"number of increments": 2, "rigid bodies": [{"displacement z": -0.06}]},
                   {"adaptivity": "none", "number of increments": 2, "rigid bodies": [{"displacement z": -0.06}]}]
    d["Output Data"] = {"vtu data": "no", "vtk data": "no", "checkpoint every": 2}
    full = run(d, tmp_path / "full")
    assert (tmp_path / "full" / "checkpoint_4" / "octree.npz").exists()
    cfg = mpmx.load_config(d, base_dir=TUTORIAL.parent)
    again = mpmx.run(cfg, output_dir=tmp_path / "full", quiet=True, restart=tmp_path / "full" / "checkpoint_4")
    assert again.summary == full.summary
    assert [h.errors for h in again.increments] == [h.errors for h in full.increments]
    assert np.array_equal(again.state.gid, full.state.gid)
    for name in ("x", "sigma", "v"):
        assert np.array_equal(getattr(again.state, name), getattr(full.state, name)), name


def test_dynamic_stages_on_the_octree(tmp_path):
    """Newmark steps on the octree. The free-vibration bar (examples/free_vibration, 5 ms of
    it) on the uniform octree: the structured path's energies to 1e-11 and velocities to 1e-9.
    The plate dropped 2 mm onto the block (tests/conftest.py drop_plate_input) refined at the
    plate (0.1 m leaves on 0.2 m base cells, a buffer of 0.1 m), with the energy-conserving
    contact: it hits and bounces, and off the block the total energy stays the initial one to
    1 % of m g h (measured -0.0007 J of 2 J)."""
    from conftest import drop_plate_input

    path = Path(__file__).resolve().parents[1] / "examples" / "free_vibration" / "input_data.json"
    out = {}
    for adaptivity in ("none", "uniform"):
        d = json.loads(path.read_text())
        d["Mesh"]["adaptivity"] = adaptivity
        d["Stages"][-1]["final time"] = 0.006
        d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
        out[adaptivity] = mpmx.run(mpmx.load_config(d, base_dir=path.parent), output_dir=tmp_path / adaptivity,
                                   quiet=True)
    e0, e1 = (np.asarray(out[a].dynamics["total_energy"]) for a in ("none", "uniform"))
    assert e0.size == 7 and np.abs(e1 - e0).max() < 1e-11 * np.abs(e0).max()
    v0, v1 = out["none"].state.velocity, out["uniform"].state.velocity
    assert np.abs(v0).max() > 1e-3 and np.abs(v1 - v0).max() < 1e-9 * np.abs(v0).max()

    g, dt, n, m = 10.0, 0.002, 40, 100.0
    inp = drop_plate_input(tmp_path / "drop", (g, dt, n, m), **{"contact integration": "energy conserving"})
    d = json.loads(inp.read_text())
    # the buffer refines the block's top before the plate reaches it: its GIMPs split before
    # they touch (split in contact, the corners' penalty energy jumps: +0.5 J without it)
    d["Mesh"].update({"adaptivity": "rigid body surface", "dx refined": 0.1, "base element size": 0.2,
                      "refinement buffer": 0.1})
    r = mpmx.run(mpmx.load_config(d, base_dir=inp.parent), output_dir=tmp_path / "drop" / "out", quiet=True)
    dy = r.dynamics
    z = np.array([h.translation[0][2] for h in r.increments])
    v = np.array([h.velocity[0][2] for h in r.increments])
    F = np.array([-h.body_forces[0][2] for h in r.increments])
    E = (0.5 * m * v**2 + m * g * z + np.asarray(dy["kinetic_energy"]) + np.asarray(dy["strain_energy"])
         + 1000.0 * 0.8 * 0.8 * 0.4 * g * np.asarray(dy["mean_uz"]))
    off = F == 0.0
    assert F.max() > 2 * m * g and np.any(off[np.argmax(F):])  # it hit, and left the block
    drop = m * g * 0.002
    assert np.abs(E[off] - np.asarray(dy["strain_energy"])[0]).max() < 0.01 * drop


def test_traction_on_the_octree(tmp_path, capfd):
    """A 1e5 Pa pressure on the top of a confined column (tests/test_gravity.py): on the
    uniform octree the structured path's stresses to 1e-10; refined to 0.05 m at the top (a
    plate held 0.1 m above the column, refinement buffer 0.1 m: hanging nodes on the loaded
    face and below it) sigma_zz = -1e5 Pa in every GIMP to 1e-8."""
    from test_gravity import column

    def edit(d, mesh):
        column(0.1)(d)
        d["Mesh"].update(mesh)
        d["Material"]["layers"][0]["assigned material properties"] = {"E": 1e7, "nu": 0.3}
        d["Solver"].update({"load type": "traction", "gravity z": 0.0, "traction plane": "pos z-plane",
                            "traction z": -1e5, "number of increments": 2})
    plate = trimesh.creation.box(extents=(0.1, 0.1, 0.02))
    plate.apply_translation((0.1, 0.1, 1.1))
    (tmp_path / "graded").mkdir(parents=True)
    plate.export(tmp_path / "graded" / "plate.stl")
    graded = {"adaptivity": "rigid body surface", "dx refined": 0.05, "base element size": 0.1,
              "refinement buffer": 0.1, "domain size z": 1.2}

    def with_plate(d):
        edit(d, graded)
        d["Rigid body"] = {"geometry": "plate.stl", "placement": "as given"}
    out = {}
    for kind, mesh in (("none", {}), ("uniform", {"adaptivity": "uniform"})):
        out[kind] = mpmx.run(write_input(tmp_path / kind, lambda d: edit(d, mesh)), quiet=True)
    capfd.readouterr()
    out["graded"] = mpmx.run(write_input(tmp_path / "graded", with_plate), quiet=False)
    log = capfd.readouterr().out
    s0, s1 = out["none"].state.sigma, out["uniform"].state.sigma
    assert np.abs(s1 - s0).max() < 1e-10 * np.abs(s0).max()
    levels = log.split("octree: ")[1].split("(by level ")[1].split(")")[0].split("/")
    assert int(levels[0]) > 0 and int(levels[1]) > 0  # graded: base cells and refined leaves
    assert np.allclose(out["graded"].state.sigma[:, 2, 2], -1e5, rtol=1e-8)


def test_boundary_planes_are_checked_on_the_base_cells(tmp_path, capsys, monkeypatch):
    """The check of the boundary planes (a plane no GIMP reaches) works on the octree's base
    cells, not its finest lattice (8^levels times as many cells: at 8 levels below base cells
    of 0.4 m, this domain is a lattice of 2.0e8 cells, and the check on it filled 24 GB and was
    killed before the first increment): the warning is the uniform grid's. Here 5 levels, so
    that a check on the lattice (3.9e5 cells) is caught by the cell count, not the memory."""
    from mpmx import records

    sizes = []
    fill = records.global_fill
    monkeypatch.setattr(records, "global_fill", lambda comm, grid, state: (sizes.append(grid.num_cells),
                                                                           fill(comm, grid, state))[1])
    d = tutorial(**{"adaptivity": "rigid body surface", "dx refined": 0.4 / 2**5, "base element size": 0.4,
                    "domain size z": 1.2})
    d["Boundary conditions"]["pos z-plane"] = "roller"
    d["Rigid body"].pop("prescribed displacement z", None)
    d["Solver"].pop("number of increments", None)
    d["Stages"] = [{"adaptivity": "none", "number of increments": 1, "rigid bodies": [{"displacement z": -0.01}]}]
    run(d, tmp_path, quiet=False)
    assert ("warning: Boundary conditions.pos z-plane: 'roller', but no GIMP reaches the plane "
            "z = 1.2 (the GIMPs' cells span z = 0 to 0.8 m): it holds nothing") in capsys.readouterr().out
    assert sizes[0] == 2 * 2 * 3  # base cells of 0.4 m in the 0.8 x 0.8 x 1.2 m domain
