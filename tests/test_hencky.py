"""Hencky kernel: closed-form stresses and the consistent tangent against finite differences."""
import numpy as np
import pytest

from mpmx.materials.hencky import Hencky, hencky_update
from conftest import tangent_fd_error


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def test_uniaxial_hencky_stress():
    m = Hencky(E=1e6, nu=0.0)
    stretch = 0.75
    dF = np.diag([1.0, 1.0, stretch])[None]
    be, tau, sigma, _ = hencky_update(m, dF, np.eye(3)[None], np.array([stretch]))
    assert sigma[0, 2, 2] == pytest.approx(1e6 * np.log(stretch) / stretch, rel=1e-14)
    assert abs(sigma[0, 0, 0]) < 1e-8


def test_volumetric_stress_with_poisson():
    m = Hencky(E=2e7, nu=0.3)
    lam, mu = m.lame
    s = 0.9
    dF = (s * np.eye(3))[None]
    _, tau, _, _ = hencky_update(m, dF, np.eye(3)[None], np.array([s**3]))
    K = lam + 2 * mu / 3
    assert np.allclose(tau[0], 3 * K * np.log(s) * np.eye(3), rtol=1e-13)


@pytest.mark.parametrize("case", ["distinct", "two equal", "three equal"])
def test_tangent_matches_finite_differences(case):
    rng = np.random.default_rng(7)
    m = Hencky(E=1e6, nu=0.3)
    n = 6
    if case == "distinct":
        dF = np.eye(3) + 0.2 * rng.normal(size=(n, 3, 3))
        be_n = np.array([(lambda G: G @ G.T)(np.eye(3) + 0.1 * rng.normal(size=(3, 3))) for _ in range(n)])
    else:
        R = np.array([random_rotation(rng) for _ in range(n)])
        d = np.array([0.8, 0.8, 1.1]) if case == "two equal" else np.array([0.9, 0.9, 0.9])
        dF = R @ np.diag(d) @ R.transpose(0, 2, 1)  # symmetric: b_e has the repeated eigenvalues
        be_n = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    J = np.linalg.det(dF) * np.linalg.det(be_n) ** 0.5
    err, A = tangent_fd_error(hencky_update, m, dF, be_n, J, 1e-7)
    assert err / np.max(np.abs(A)) < 1e-6, (case, err / np.max(np.abs(A)))
