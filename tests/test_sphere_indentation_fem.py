"""The FEM reference of the octree benchmark's sphere indentation (mpmx.fem.indentation)."""
import numpy as np
import pytest

from mpmx.fem.indentation import (Grading, SphereBlock, extrapolate_penalty, graded_axis,
                                  richardson, solve_sphere_indentation)

A = 0.025
PROBLEM = SphereBlock(W=0.2, D=0.2, R=0.2, E=1e6, nu=0.3, d=A**2 / 0.2)
COARSE = Grading(A / 2, 1.6 * A, 1.6)


def test_graded_axis():
    g = Grading(A / 4, 1.6 * A, 1.3)
    x = graded_axis(0.2, g)
    h = np.diff(x)
    assert x[0] == 0.0 and abs(x[-1] - 0.2) < 1e-15
    n_fine = int(round(1.6 * A / g.fine_size))
    np.testing.assert_allclose(h[:n_fine], g.fine_size, rtol=1e-12)
    np.testing.assert_allclose(h[n_fine + 1:] / h[n_fine:-1], g.growth, rtol=1e-12)
    # refined(2): twice the cells in the fine zone, about twice overall
    x2 = graded_axis(0.2, g.refined(2))
    assert abs(len(x2) - 1 - 2 * (len(x) - 1)) <= 2
    np.testing.assert_allclose(np.diff(x2)[: 2 * n_fine], g.fine_size / 2, rtol=1e-12)


def test_richardson_and_penalty_extrapolation():
    f = [10.0 + 3.0 * h**1.5 for h in (1.0, 0.5, 0.25)]
    limit, p = richardson(f)
    assert abs(limit - 10.0) < 1e-12 and abs(p - 1.5) < 1e-12
    assert abs(extrapolate_penalty(5.0 - 2.0 / 10, 10.0, 5.0 - 2.0 / 100, 100.0) - 5.0) < 1e-12


@pytest.fixture(scope="module")
def coarse_runs():
    kappa = 1e3 * PROBLEM.E / COARSE.fine_size
    return {n: solve_sphere_indentation(PROBLEM, COARSE, kappa, increments=n) for n in (2, 4)}, kappa


def test_end_state_does_not_depend_on_the_increments(coarse_runs):
    """Frictionless penalty contact of a hyperelastic block is conservative: the end force of 2
    and 4 increments agrees to the Newton tolerance (the predictor and the cuts leave no trace),
    and the half-way force of the 4 increments is the 2 increments' first."""
    runs, _ = coarse_runs
    f2, f4 = runs[2].force, runs[4].force
    assert abs(f4[-1] / f2[-1] - 1) < 1e-8
    assert abs(f4[1] / f2[0] - 1) < 1e-8
    # the force grows as about d^1.5 (Hertz): between 2.6 and 3.1 from d/2 to d
    assert 2.6 < f2[1] / f2[0] < 3.1


def test_warm_start_from_a_coarser_mesh_gives_the_same_answer(coarse_runs):
    runs, kappa = coarse_runs
    fine = COARSE.refined(1.5)
    direct = solve_sphere_indentation(PROBLEM, fine, kappa, increments=4)
    warm = solve_sphere_indentation(PROBLEM, fine, kappa, increments=1, start=runs[4])
    assert abs(warm.force[-1] / direct.force[-1] - 1) < 1e-8
    assert sum(warm.iterations) < sum(direct.iterations)


def test_penalty_error_is_first_order(coarse_runs):
    """F(kappa) - F(inf) ~ C / kappa: ten times the penalty, a tenth of the difference."""
    runs, kappa = coarse_runs
    f1 = runs[4].force[-1]
    f10 = solve_sphere_indentation(PROBLEM, COARSE, 10 * kappa, increments=4, start=runs[4]).force[-1]
    f100 = solve_sphere_indentation(PROBLEM, COARSE, 100 * kappa, increments=4, start=runs[4]).force[-1]
    ratio = (f10 - f1) / (f100 - f10)
    assert 7.0 < ratio < 13.0, ratio


def test_richardson_on_uneven_sizes():
    h = (1.0, 0.5, 1.0 / 3.0)
    limit, p = richardson([7.0 - 2.0 * x**2 for x in h], h)
    assert abs(limit - 7.0) < 1e-10 and abs(p - 2.0) < 1e-8
    assert np.isnan(richardson([1.0, 2.0, 1.5])[0])  # not monotone
