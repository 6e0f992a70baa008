"""The first contact set of an increment (issue 15, ``"first contact set"``): the first Newton
evaluation holds out of contact the corners that were not in contact at the end of the last
increment, which saves the iterations that plain Newton spends releasing the corners a rigid
body overlaps once it has moved."""
import json
from pathlib import Path

import numpy as np
import pytest

import mpmx

ROOT = Path(__file__).resolve().parents[1]
#: the body forces F_z [N] per increment of the coarse sphere below with exact Newton steps
#: from zero (every corner the sphere overlaps in contact at the first iteration: main's
#: Newton; 27 Newton iterations, 27 linear solves. With the corners remade as the GIMP boxes
#: at every step, before they were material points, the forces were 17-32 % larger from the
#: second increment on: -1468.5 ... -11762.9 N, in 29 iterations and 49 solves with a retry)
REFERENCE_FZ = [-584.4893462703085, -1259.0363708731002, -2400.704166831257,
                -4671.321044246117, -6858.468865225076, -8879.98531358382]


def coarse_sphere(folder, **solver) -> dict:
    """bench/newton_cost.py's sphere20k (the issue's icosphere of 20,480 triangles pressed 0.06 m
    into a Hencky block in 6 increments) on 10^3 cells of 0.1 m (3,993 dofs)."""
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=5, radius=0.1)
    ref = trimesh.load(ROOT / "meshes" / "sphere.stl")  # placed as meshes/sphere.stl is
    mesh.apply_translation(ref.bounds.mean(axis=0) - mesh.bounds.mean(axis=0))
    mesh.export(folder / "sphere20k.stl")
    return {
        "Mesh": {"domain size x": 1.0, "domain size y": 1.0, "domain size z": 1.0, "dx refined": 0.1},
        "Initial GIMP distribution": {"Initial GIMP distribution x": 1.0, "Initial GIMP distribution y": 1.0,
                                      "Initial GIMP distribution z": 0.8},
        "Boundary conditions": {p: "roller" for p in ("neg x-plane", "pos x-plane", "neg y-plane",
                                                      "pos y-plane", "neg z-plane")},
        "Material": {"number of layers": 1, "layers": [{"type": "Hencky",
                     "assigned material properties": {"E": 1.0e6, "nu": 0.3}}]},
        "Rigid body": {"geometry": str(folder / "sphere20k.stl"), "prescribed displacement z": -0.06,
                       "normal penalty factor": 50},
        "Solver": dict({"solve type": "static", "number of increments": 6, "linear solver": "mumps"}, **solver),
        "Output Data": {"vtu data": "no", "vtk data": "no"},
    }


def test_last_contact_set_saves_iterations_on_the_sphere(tmp_path):
    """The coarse sphere from the last converged contact set: at most 22 Newton iterations
    (21 measured, 3.5 per increment) and as many linear solves, against 27 and 27 from every
    overlapped corner; the forces within 1e-3 of the reference (the faceted sphere has several
    penalty equilibria: from the third increment on this path reaches one 6e-4 from it, measured)."""
    data = coarse_sphere(tmp_path, **{"first contact set": "last converged"})
    path = tmp_path / "sphere.json"
    path.write_text(json.dumps(data))
    res = mpmx.run(path, quiet=True)
    assert sum(h.iterations for h in res.increments) <= 22
    assert res.solver["solves"] <= 22
    fz = [h.contact_force[2] for h in res.increments]
    assert fz[:2] == pytest.approx(REFERENCE_FZ[:2], rel=1e-9)
    assert fz == pytest.approx(REFERENCE_FZ, rel=1e-3)
    first = [h.newton_trace[0] for h in res.increments[1:]]
    final = [h.newton_trace[-1] for h in res.increments[:-1]]
    assert [a["active"] for a in first] == [b["active"] for b in final]  # the set carried over


def test_held_out_corners_are_not_converged_on():
    """While the corners are held (the first Newton iterate of a step), a corner that penetrates
    but was not in contact at the end of the last step gets no force, and the contact state
    counts it (Newton does not stop there); after it, every penetrating corner is in contact."""
    import trimesh

    from mpmx.contact.penalty import ContactCorners, narrow_phase
    from mpmx.contact.rigid import RigidBody

    body = RigidBody(trimesh.creation.box(extents=(1.0, 1.0, 1.0)))
    X = np.array([[0.0, 0.0, 0.45], [0.1, 0.0, 0.45], [0.0, 0.0, 0.6]])  # 2 inside, 1 outside
    n = len(X)
    corners = ContactCorners(owner=np.arange(n), key=np.arange(n), body=np.zeros(n, dtype=int), X=X,
                             cell=np.zeros(n, dtype=int), nodes=np.zeros((n, 8), dtype=int),
                             N=np.full((n, 8), 0.125), eps_N=np.ones(n), eps_T=np.ones(n),
                             mu=np.zeros(n), f_T_old=np.zeros((n, 3)), slipped=np.zeros(n, dtype=bool),
                             db=np.zeros((n, 3)), start_set=np.array([True, False, False]), holding=True)
    first = narrow_phase(corners, np.zeros((n, 8, 3)), [body], predictor=True)
    assert first.active.tolist() == [True, False, False] and first.held_out == 1
    assert np.allclose(first.force[1], 0.0) and first.force[0, 2] == pytest.approx(0.05)
    corners.holding = False
    later = narrow_phase(corners, np.full((n, 8, 3), 1e-6), [body])
    assert later.active.tolist() == [True, True, False] and later.held_out == 0


def test_restart_with_the_first_contact_set_is_bit_for_bit(tmp_path):
    """The last increment's contact set is in the checkpoint: a restarted run holds the same
    corners at its next first iterate (the tutorial, examples/contact_cube)."""
    import shutil

    base = ROOT / "examples" / "contact_cube"
    data = json.loads((base / "input_data.json").read_text())
    data["Output Data"] = {"vtu data": "no", "vtk data": "no", "checkpoint every": 10}
    data["Solver"]["first contact set"] = "last converged"
    full = mpmx.run(data, base_dir=base, output_dir=tmp_path / "a", quiet=True)
    ckpt = tmp_path / "a" / "checkpoint_10"
    assert (ckpt / "contact_keys.npy").exists()
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    again = mpmx.run(data, base_dir=base, output_dir=tmp_path / "b", quiet=True, restart=tmp_path / "b" / "checkpoint_10")
    assert again.summary == full.summary
    assert [h.errors for h in again.increments] == [h.errors for h in full.increments]


def test_the_contact_trace_is_logged_only_when_verbose(tmp_path, capfd):
    """The tutorial's log stays AMPSSIE's; ``verbose`` adds the contact trace after each Newton
    iteration (the trace is in ``IncrementRecord.newton_trace`` either way)."""
    src = ROOT / "examples" / "contact_cube"
    d = json.loads((src / "input_data.json").read_text())
    d["Solver"]["number of increments"] = 1
    d["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    lines = {}
    for verbose in (False, True):
        r = mpmx.run(d, base_dir=src, output_dir=tmp_path / str(verbose), verbose=verbose)
        lines[verbose] = [ln for ln in capfd.readouterr().out.splitlines() if ln.startswith("    contact:")]
        trace = r.increments[0].newton_trace
        assert trace and trace[-1]["active"] == 64
    assert lines[False] == []
    assert lines[True] == [f"    contact: {t['active']} corners in contact (+{t['entered']} -{t['left']}), "
                           f"{t['switched']} switched triangle or feature" for t in trace]


def test_a_corner_cycling_between_two_faces_is_held_against_one():
    """Under a convex edge of a faceted body the closest face of a penetrating corner jumps
    across the edge's bisector: a corner that comes back to the face of two iterates before
    twice is held against that face's plane (g = (x - v) . n_t, the face's normal) for the
    rest of the step; a corner that moves on over new faces is not."""
    import trimesh

    from mpmx.contact.penalty import ContactCorners, ContactState, corner_contact
    from mpmx.contact.rigid import RigidBody

    body = RigidBody(trimesh.creation.box(extents=(1.0, 1.0, 1.0)))
    n = 2
    corners = ContactCorners(owner=np.arange(n), key=np.arange(n), body=np.zeros(n, dtype=int),
                             X=np.zeros((n, 3)), cell=np.zeros(n, dtype=int), nodes=np.zeros((n, 8), dtype=int),
                             N=np.full((n, 8), 0.125), eps_N=np.ones(n), eps_T=np.ones(n), mu=np.zeros(n),
                             f_T_old=np.zeros((n, 3)), slipped=np.zeros(n, dtype=bool), db=np.zeros((n, 3)))

    def iterate(tri):
        state = ContactState(x=np.zeros((n, 3)), gap=-np.ones(n), normal=np.zeros((n, 3)), force=np.zeros((n, 3)),
                             active=np.ones(n, dtype=bool), triangle=np.array(tri), body=corners.body,
                             f_T=np.zeros((n, 3)), slip=np.zeros(n, dtype=bool), stiffness=np.zeros((n, 3, 3)),
                             feature=np.zeros(n, dtype=int))
        return corners.note_iterate(state)

    # corner 0 cycles between the faces +x (10) and +z (4); corner 1 goes on 1, 2, 3, 1 (one return)
    assert [iterate(t) for t in ([10, 1], [4, 2], [10, 3], [4, 1])] == [0, 0, 0, 1]
    assert corners.held_triangle.tolist() == [4, -1]
    x = np.array([[0.45, 0.05, 0.44], [0.0, 0.0, 0.45]])  # inside, nearer the +x face than the +z one
    state = corner_contact(corners, x, [body])
    assert np.allclose(body.face_normals[4], [0.0, 0.0, 1.0])
    assert state.gap[0] == pytest.approx(-0.06, abs=1e-14)  # the held +z plane (the exact gap is -0.05)
    assert np.allclose(state.normal[0], [0.0, 0.0, 1.0]) and state.triangle[0] == 4
    assert state.gap[1] == pytest.approx(-0.05, abs=1e-14)  # not held: the exact closest face
