"""A rigid sphere rolling or slipping down an elastic slab under tilted gravity (issue 16).

The slab is horizontal and gravity is tilted by theta about y (``gravity x`` = -g sin theta,
``gravity z`` = -g cos theta), so "down the slope" is -x. The sphere (an icosphere of
``sphere`` subdivisions, a vertex down, radius 0.1 m: 5 gives 20,480 triangles; ``sphere=None``:
meshes/sphere.stl, 804 triangles) is a free 6-DOF body of mass m and rotational inertia
2/5 m R^2, released at rest with its lowest point ``sink0`` into the slab (about the penalty
overlap it settles at, so that it does not bounce on the contact springs). Dynamic from t = 0:
a first stage of one ``ramp`` step puts the gravity on (a stage's loads ramp over its
pseudo-time, and the K0 initial stress refuses a tilted gravity), the second runs
``final_time`` in steps of ``dt``. docs/validation.md has the table and what it depends on.

Run ``python examples/rolling_sphere/rolling.py`` for the table (about 15 s per mu; ``--parts``:
what makes the mu that the distance gives differ from mu, :func:`mu_parts`).

Analytic (rigid sphere on a rigid plane, Coulomb mu):
  slipping (tan theta > 3.5 mu): d = g t^2 / 2 (sin theta - mu cos theta)
  rolling  (tan theta <= 3.5 mu): d = 5 g t^2 sin theta / 14
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

G = 9.81
R = 0.1
RELEASE = 0.02  # [s] the release transient: the tangential springs load (friction_ratio)
ROOT = Path(__file__).resolve().parents[2]


def analytic(mu: float, theta: float, t):
    t = np.asarray(t, dtype=float)
    if math.tan(theta) > 3.5 * mu:
        return 0.5 * G * t**2 * (math.sin(theta) - mu * math.cos(theta)), "slip"
    return 5.0 * G * t**2 * math.sin(theta) / 14.0, "roll"


def write_case(folder: Path, mu: float, theta: float, *, dt=0.004, final_time=0.2, dx=0.025,
               gimps=2, mass=10.0, penalty=0.01, tangential=None, E=1e8, density=2000.0,
               beta=0.25, gamma=0.5, sphere=5, length=0.4, width=0.2, thick=0.0375,
               x0=0.3, ramp=1e-5, sink0=1e-3) -> Path:
    import trimesh

    folder.mkdir(parents=True, exist_ok=True)
    if sphere is None:
        mesh = trimesh.load(ROOT / "meshes" / "sphere.stl")
    else:  # subdivisions of an icosphere
        mesh = trimesh.creation.icosphere(subdivisions=sphere, radius=R)
        # a vertex straight down: the facets round the first contact are symmetric, so that a
        # sphere at rest on them is pushed along the normal only (a facet's tilt would push it)
        v = mesh.vertices[0] / np.linalg.norm(mesh.vertices[0])
        mesh.apply_transform(trimesh.geometry.align_vectors(v, [0.0, 0.0, -1.0]))
    # its lowest point sink0 below the slab's top (the penalty overlap it settles at: started at
    # the overlap, it does not bounce on the contact springs)
    centre = np.array([x0, width / 2, thick + R - sink0])
    mesh.apply_translation(centre - mesh.bounds.mean(axis=0))
    mesh.export(folder / "sphere.stl")
    body = {"geometry": "sphere.stl", "placement": "as given",
            "centre of rotation x": centre[0], "centre of rotation y": centre[1],
            "centre of rotation z": centre[2], "mass": mass,
            "rotational inertia": 0.4 * mass * R**2, "friction coefficient": mu,
            "normal penalty factor": penalty,
            **{f"{a} dof": "free" for a in "xyz"},
            **{f"{a} rotation dof": "free" for a in "xyz"}}
    if tangential is not None:
        body["tangential penalty factor"] = tangential
    data = {
        "Mesh": {"domain size x": length, "domain size y": width, "domain size z": 0.15,
                 "dx refined": dx},
        "Initial GIMP distribution": {"Initial GIMP distribution x": length,
                                      "Initial GIMP distribution y": width,
                                      "Initial GIMP distribution z": thick,
                                      "GIMPs per element": gimps},
        "Boundary conditions": {"neg z-plane": "fixed", "neg x-plane": "roller",
                                "pos x-plane": "roller", "neg y-plane": "roller",
                                "pos y-plane": "roller"},
        "Material": {"number of layers": 1, "layers": [
            {"type": "Elastic", "empirical data": "stiff slab",
             "assigned material properties": {"E": E, "nu": 0.3, "density": density}}]},
        "Rigid body": body,
        "Solver": {"solve type": "dynamic",
                   "beta": beta, "gamma": gamma,
                   "gravity x": -G * math.sin(theta), "gravity z": -G * math.cos(theta),
                   },
        # gravity (tilted: K0 needs it along -z) ramps over a stage's pseudo-time: a first
        # dynamic step of ramp seconds puts it on, the second stage holds it
        "Stages": [{"name": "gravity on", "dt": ramp, "final time": ramp, "gravity factor": 1.0},
                   {"name": "roll", "dt": dt, "final time": ramp + final_time}],
        "Output Data": {"vtu data": "no", "vtk data": "no"},
    }
    path = folder / "input_data.json"
    path.write_text(json.dumps(data, indent=2))
    return path


def run_case(folder: Path, mu: float, theta: float, **kw):
    import mpmx

    t0 = time.perf_counter()
    result = mpmx.run(write_case(folder, mu, theta, **kw), quiet=True)
    wall = time.perf_counter() - t0
    inc = result.increments[1:]  # the first: the gravity ramp's step
    t = np.asarray(result.dynamics["time"], dtype=float)[1:]  # [s] (a cut step is two rows)
    assert len(t) == len(inc)
    x = np.array([-h.translation[0][0] for h in inc])  # distance down the slope
    z = np.array([h.translation[0][2] for h in inc])
    v = np.array([-h.velocity[0][0] for h in inc])
    w = np.array([h.angular_velocity[0][1] for h in inc])  # rolling toward -x: omega_y < 0
    F = np.array([-h.body_forces[0] for h in inc])  # contact force on the sphere
    # its parts: N summed over the corners as magnitudes, T the corners' tangential forces (so
    # F = sum f_N n + T); the F components on the slab's axes also hold the normal forces'
    # tangential parts (tilted facets), T and N do not (docs/validation.md)
    N = np.array([h.normal_force[0] for h in inc])
    T = np.array([h.friction[0] for h in inc])
    slip = np.array([h.slip_fraction[0] for h in inc])
    iters = np.array([h.iterations for h in inc])
    cuts = sum(h.cuts for h in inc)
    return dict(t=t, x=x, z=z, v=v, w=w, F=F, N=N, T=T, slip=slip, iters=iters, cuts=cuts,
                wall=wall, result=result)


def friction_ratio(r: dict, t_start: float = RELEASE):
    """(n,) |T| / N of the steps of run ``r`` (:func:`run_case`) after ``t_start`` [s], the
    release transient (the corners' tangential springs load from zero: they stick for the
    first two or three 4 ms steps): mu while every corner slips, 2/7 tan theta rolling."""
    late = r["t"] > t_start
    return np.linalg.norm(r["T"][late], axis=1) / r["N"][late]


def apparent_mu(theta: float, t: float, d: float) -> float:
    """The mu for which the slipping formula gives the distance ``d`` [m] at ``t`` [s] (it
    holds the release transient's lost impulse twice: docs/validation.md)."""
    return (math.sin(theta) - 2.0 * d / (G * t**2)) / math.cos(theta)


def newmark_distance(a: np.ndarray, dt: np.ndarray, beta=0.25, gamma=0.5) -> float:
    """The distance [m] Newmark's sums give, from rest, for the accelerations ``a`` (n + 1,)
    [m/s^2] at the ends of the steps ``dt`` (n,) [s] (a[0] at the start)."""
    x = v = 0.0
    for k, h in enumerate(dt):
        x += h * v + h * h * ((0.5 - beta) * a[k] + beta * a[k + 1])
        v += h * ((1.0 - gamma) * a[k] + gamma * a[k + 1])
    return x


def mu_parts(r: dict, mu: float, theta: float, mass=10.0, beta=0.25, gamma=0.5) -> dict:
    """How much each part of the contact force on the sphere changes :func:`apparent_mu` of run
    ``r`` (:func:`run_case`; its steps and the gravity step before them): the friction below
    mu N (T along the slope against mu N, N the corners' normal forces), the normal forces'
    part along the slope (the force minus T: facets tilted from the slab) and N against the
    weight. They add up to apparent_mu - mu (the body's Newmark of the same forces)."""
    inc = r["result"].increments
    t = np.r_[0.0, np.asarray(r["result"].dynamics["time"], dtype=float)]
    F = np.array([-h.body_forces[0] for h in inc])  # on the sphere; down the slope is -x
    T = np.array([h.friction[0] for h in inc])
    N = np.array([h.normal_force[0] for h in inc])
    W = mass * G * math.cos(theta)
    accelerations = {"friction below mu N": (mu * N - T[:, 0]) / mass,
                     "normal forces along the slope": -(F[:, 0] - T[:, 0]) / mass,
                     "N - W": -mu * (N - W) / mass}
    scale = 0.5 * G * t[-1] ** 2 * math.cos(theta)
    return {k: -newmark_distance(np.r_[0.0, a], np.diff(t), beta, gamma) / scale
            for k, a in accelerations.items()}


def velocity_mu(theta: float, r: dict, t_start: float = RELEASE) -> float:
    """The mu for which slipping gives the velocity that run ``r`` gains from ``t_start`` [s] to
    its end: the friction after the release transient."""
    t, v = r["t"], r["v"]
    k = int(np.searchsorted(t, t_start))
    return (math.sin(theta) - (v[-1] - v[k]) / (G * (t[-1] - t[k]))) / math.cos(theta)


if __name__ == "__main__":
    import argparse
    import tempfile

    p = argparse.ArgumentParser()
    p.add_argument("--mu", type=float, nargs="+", default=[0.0, 0.05, 0.08, 0.12, 0.15, 0.3])
    p.add_argument("--theta", type=float, default=math.atan(0.35))
    p.add_argument("--dt", type=float, default=0.004)
    p.add_argument("--T", type=float, default=0.2)
    p.add_argument("--dx", type=float, default=0.025)
    p.add_argument("--thick", type=float, default=0.0375)
    p.add_argument("--gimps", type=int, default=2)
    p.add_argument("--penalty", type=float, default=0.01)
    p.add_argument("--sink0", type=float, default=1e-3)
    p.add_argument("--mass", type=float, default=10.0)
    p.add_argument("--gamma", type=float, default=0.5)
    p.add_argument("--sphere", type=int, default=5, help="icosphere subdivisions; 0: meshes/sphere.stl")
    p.add_argument("--tangential", type=float, default=None, help="tangential penalty factor")
    p.add_argument("--parts", action="store_true", help="the parts of mu(d) - mu (mu_parts)")
    a = p.parse_args()
    beta = (a.gamma + 0.5) ** 2 / 4
    print(f"theta = {a.theta:.4f} rad (tan {math.tan(a.theta):.3f}, switch mu = "
          f"{math.tan(a.theta) / 3.5:.4f}), dt {a.dt}, T {a.T}, dx {a.dx}, gimps {a.gimps}, "
          f"p {a.penalty}, m {a.mass}, gamma {a.gamma}")
    print(f"{'mu':>6} {'regime':>6} {'d mpm':>10} {'d exact':>10} {'err %':>7} "
          f"{'R w / v':>9} {'N/W':>6} {'T/N':>7} {'(exact)':>7} {'mu(d)':>7} {'mu(v)':>7} {'iters':>6} "
          f"{'cuts':>4} {'wall s':>7}")
    for mu in a.mu:
        with tempfile.TemporaryDirectory() as tmp:
            r = run_case(Path(tmp), mu, a.theta, dt=a.dt, final_time=a.T, dx=a.dx,
                         gimps=a.gimps, penalty=a.penalty, mass=a.mass, gamma=a.gamma,
                         beta=beta, sphere=a.sphere or None, thick=a.thick, sink0=a.sink0,
                         tangential=a.tangential)
        d_ex, regime = analytic(mu, a.theta, r["t"][-1])
        ratio = -R * r["w"][-1] / r["v"][-1] if r["v"][-1] else float("nan")
        W = a.mass * G * math.cos(a.theta)
        print(f"{mu:6.3f} {regime:>6} {r['x'][-1]:10.6f} {float(d_ex):10.6f} "
              f"{100 * (r['x'][-1] / d_ex - 1):7.2f} {ratio:9.3f} "
              f"{r['F'][-20:, 2].mean() / W:6.3f} {friction_ratio(r).mean():7.4f} "
              f"{mu if regime == 'slip' else 2.0 * math.tan(a.theta) / 7.0:7.4f} "
              f"{apparent_mu(a.theta, r['t'][-1], r['x'][-1]):7.4f} {velocity_mu(a.theta, r):7.4f} "
              f"{r['iters'].sum():6d} {r['cuts']:4d} {r['wall']:7.1f}", flush=True)
        if a.parts:
            print("       " + ", ".join(f"{k} {v:+.5f}" for k, v in
                                        mu_parts(r, mu, a.theta, a.mass, beta, a.gamma).items()))
