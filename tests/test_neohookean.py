"""Neo-Hookean kernel: closed-form stresses, the consistent tangent against finite differences,
and its small-strain limit (Hencky's linear elasticity)."""
import numpy as np
import pytest

from mpmx.materials import Hencky, NeoHookean, hencky_update, neohookean_update
from conftest import tangent_fd_error


def test_uniaxial_strain_closed_form():
    # F = diag(1, 1, s): b = diag(1, 1, s^2), J = s
    for nu in (0.0, 0.3):
        m = NeoHookean(E=1e6, nu=nu)
        lam, mu = m.lame
        s = 0.75
        dF = np.diag([1.0, 1.0, s])[None]
        be, tau, sigma, _ = neohookean_update(m, dF, np.eye(3)[None], np.array([s]))
        assert np.allclose(be[0], np.diag([1.0, 1.0, s**2]), rtol=0, atol=1e-15)
        assert sigma[0, 2, 2] == pytest.approx((mu * (s**2 - 1) + lam * np.log(s)) / s, rel=1e-14)
        assert sigma[0, 0, 0] == pytest.approx(lam * np.log(s) / s, rel=1e-14, abs=1e-9)
        assert abs(sigma[0, 0, 1]) < 1e-9
    # nu = 0: sigma_zz = E (s^2 - 1) / (2 s), no lateral stress
    m = NeoHookean(E=1e6, nu=0.0)
    _, _, sigma, _ = neohookean_update(m, np.diag([1.0, 1.0, 0.75])[None], np.eye(3)[None],
                                       np.array([0.75]))
    assert sigma[0, 2, 2] == pytest.approx(1e6 * (0.75**2 - 1) / 1.5, rel=1e-14)
    assert sigma[0, 0, 0] == 0.0


def test_volumetric_stress():
    m = NeoHookean(E=2e7, nu=0.3)
    lam, mu = m.lame
    s = 0.9
    _, tau, _, _ = neohookean_update(m, (s * np.eye(3))[None], np.eye(3)[None], np.array([s**3]))
    assert np.allclose(tau[0], (mu * (s**2 - 1) + 3 * lam * np.log(s)) * np.eye(3), rtol=1e-13)


def test_incremental_equals_total():
    """b_e carried over a step reproduces the total-F stress: tau depends on F = dF F_n only."""
    rng = np.random.default_rng(3)
    m = NeoHookean(E=1e6, nu=0.25)
    Fn = np.eye(3) + 0.2 * rng.normal(size=(5, 3, 3))
    dF = np.eye(3) + 0.1 * rng.normal(size=(5, 3, 3))
    I = np.broadcast_to(np.eye(3), (5, 3, 3)).copy()
    be_n, _, _, _ = neohookean_update(m, Fn, I, np.linalg.det(Fn), tangent=False)
    F = dF @ Fn
    J = np.linalg.det(F)
    _, t1, s1, _ = neohookean_update(m, dF, be_n, J, tangent=False)
    _, t2, s2, _ = neohookean_update(m, F, I, J, tangent=False)
    assert np.allclose(t1, t2, rtol=1e-12, atol=1e-6)
    assert np.allclose(s1, t1 / J[:, None, None], rtol=1e-14)


def test_tangent_matches_finite_differences():
    rng = np.random.default_rng(11)
    m = NeoHookean(E=1e6, nu=0.3)
    n = 6
    dF = np.eye(3) + 0.2 * rng.normal(size=(n, 3, 3))
    be_n = np.array([(lambda G: G @ G.T)(np.eye(3) + 0.1 * rng.normal(size=(3, 3))) for _ in range(n)])
    J = np.linalg.det(dF) * np.linalg.det(be_n) ** 0.5
    err, A = tangent_fd_error(neohookean_update, m, dF, be_n, J, 1e-6)
    worst = err / np.max(np.abs(A))
    assert worst < 1e-6, worst


def test_small_strain_limit_equals_hencky():
    """|tau_NH - tau_Hencky| = O(strain^2): the ratio to strain^2 stays bounded, to strain -> 0."""
    rng = np.random.default_rng(5)
    G = rng.normal(size=(4, 3, 3))
    I = np.broadcast_to(np.eye(3), (4, 3, 3)).copy()
    E, nu = 1e6, 0.3
    rel = []
    for s in (1e-2, 1e-3, 1e-4):
        dF = I + s * G
        J = np.linalg.det(dF)
        _, t_nh, _, A_nh = neohookean_update(NeoHookean(E, nu), dF, I, J)
        _, t_h, _, A_h = hencky_update(Hencky(E, nu), dF, I, J)
        diff = np.max(np.abs(t_nh - t_h)) / (E * s)
        rel.append(diff)
        assert diff < 5.0 * s  # O(s^2) in absolute terms
        assert np.max(np.abs(A_nh - A_h)) / E < 10.0 * s  # tangents agree at O(s)
    # the difference falls by s^2 per decade of s (ratio ~100 relative to E s per decade ~10)
    assert rel[0] / rel[1] == pytest.approx(10.0, rel=0.05)
    assert rel[1] / rel[2] == pytest.approx(10.0, rel=0.05)
