"""A rigid sphere rolling or slipping down a stiff elastic slab under tilted gravity (issue 16).

examples/rolling_sphere/rolling.py builds the case: a horizontal slab (0.4 m x 0.2 m x
0.0375 m, E = 1e8 Pa, nu = 0.3, rho = 2000 kg/m^3, base clamped, h = 0.025 m, 2 x 2 x 2 GIMPs
per cell) and gravity tilted by theta = atan 0.35 about y, so that the stick/slip switch
tan theta = 3.5 mu falls at mu = 0.1. The sphere (an icosphere of 20,480 triangles, R = 0.1 m,
a vertex down, m = 10 kg, J = 2/5 m R^2) is free in all 6 dofs, released at rest in a dynamic
stage (trapezoidal Newmark, dt = 4 ms, 0.2 s), its lowest point at the penalty overlap it
settles at (1 mm; the normal penalty factor 0.01 gives a contact frequency sqrt(g / 1 mm), 0.4
rad per step, and a contact patch over several GIMP corners), after a first step of 1e-5 s
that puts the gravity on (a stage's loads ramp over its pseudo-time; K0 needs -z gravity).

Each run's distance at 0.2 s is within 3 % of the rigid-body answer: g t^2 / 2 (sin theta - mu
cos theta) below the switch, 5 g t^2 sin theta / 14 above it (the two formulas are 8 % apart at
mu = 0.08 and 0.12, so the 3 % decides which one holds). The switch shows in the spin: R omega
/ v = 5 mu cos theta / (2 (sin theta - mu cos theta)) while slipping, 1 when rolling. The
friction T against the normal force N of the same corners (rigid_body.csv's friction_* and
normal_force) after the release transient: within 1 % of mu while slipping, every corner on
the cone; at most mu and on average 2/7 tan theta = 0.1 when rolling.
About 15 s per case.
"""
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
THETA = math.atan(0.35)


def rolling():
    spec = importlib.util.spec_from_file_location(
        "rolling", ROOT / "examples" / "rolling_sphere" / "rolling.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("mu", [0.0, 0.05, 0.08, 0.12, 0.3])
def test_sphere_slips_or_rolls_the_analytic_distance(tmp_path, mu):
    rs = rolling()
    r = rs.run_case(tmp_path, mu, THETA)
    t, d = r["t"][-1], r["x"][-1]
    exact, regime = rs.analytic(mu, THETA, t)
    s, c = math.sin(THETA), math.cos(THETA)
    slip, roll = 0.5 * rs.G * t**2 * (s - mu * c), 5.0 * rs.G * t**2 * s / 14.0
    spin = -rs.R * r["w"][-1] / r["v"][-1]
    spin_exact = 1.0 if regime == "roll" else 2.5 * mu * c / (s - mu * c)
    print(f"mu {mu}: {regime}, d = {d:.6f} m, analytic {float(exact):.6f} m "
          f"({100 * (d / exact - 1):+.2f} %), R omega / v {spin:.3f} (analytic {spin_exact:.3f}), "
          f"{r['wall']:.1f} s")
    assert abs(t - 0.2) < 2e-5  # 0.2 s after the 1e-5 s gravity step
    assert abs(slip / roll - 1.0) > 0.06  # the two answers are told apart by the 3 %
    assert d == pytest.approx(float(exact), rel=0.03)
    if regime == "roll":
        assert spin > 0.95
    else:
        assert spin == pytest.approx(spin_exact, abs=0.05)
    # the friction T against the normal force N of the same corners (rigid_body.csv's
    # friction_* and normal_force), after the release transient: mu N in every step while the
    # sphere slips, every corner on the cone
    ratio = rs.friction_ratio(r)
    late = r["t"] > rs.RELEASE
    print(f"  |T| / N after {rs.RELEASE} s: {ratio.min():.4f} to {ratio.max():.4f}, mean "
          f"{ratio.mean():.4f}; share of N slipping {r['slip'][late].min():.3f} to {r['slip'][late].max():.3f}")
    if regime == "slip" and mu > 0.0:
        assert np.all(np.abs(ratio / mu - 1.0) < 0.01)
        assert np.all(r["slip"][late] == 1.0)
    elif mu == 0.0:
        assert np.all(ratio == 0.0)
    else:  # rolling: T = (m g sin theta - the normal forces' slope part) / 3.5, N = W
        assert np.all(ratio <= mu * (1.0 + 1e-9))
        assert ratio.mean() == pytest.approx(2.0 * math.tan(THETA) / 7.0, abs=0.01)
