"""The compiled elasto-plastic kernel (mpmx.plastic_kernel) against its numpy twin: the return
maps, and r, K and the trial state of whole evaluations (von Mises, Drucker-Prager and Hencky,
with and without F-bar); its tangent against finite differences."""
import numpy as np
import pytest

from mpmx import plastic_kernel
from mpmx.assembly import StepSystem
from mpmx.fem import to_scipy
from mpmx.log import RunLog
from mpmx.materials import DruckerPrager, Hencky, VonMises
from mpmx.materials import drucker_prager, von_mises
from mpmx.simulation import setup_step

from conftest import free_increment, residual_fd_error
from test_tangent import straddling_model


def _kernel_return(model, eps):
    row = plastic_kernel.material_table([model])[0]
    tau, eps_e, D = np.empty_like(eps), np.empty_like(eps), np.empty((len(eps), 3, 3))
    dgamma = np.array([plastic_kernel.principal_return(row, e, t, ee, d)
                       for e, t, ee, d in zip(eps, tau, eps_e, D)])
    return tau, eps_e, D, dgamma


@pytest.mark.parametrize("model, numpy_map", [
    (VonMises(E=1e6, nu=0.3, yield_stress=2e3), von_mises.return_map),
    (DruckerPrager(E=1e6, nu=0.3, phi=30.0, psi=10.0, c=1e3), drucker_prager.return_map),
    (DruckerPrager(E=1e6, nu=0.3, phi=35.0, psi=35.0, c=0.0), drucker_prager.return_map),
    (DruckerPrager(E=1e6, nu=0.3, phi=0.0, psi=0.0, c=1e3), drucker_prager.return_map),  # a cylinder
    (DruckerPrager(E=1e6, nu=0.3, phi=0.0, psi=0.0, c=0.0), drucker_prager.return_map),  # no strength
])
def test_return_map_matches_numpy(model, numpy_map):
    """Elastic, plastic and (Drucker-Prager) apex points: the same stresses, elastic strains,
    consistent tangent and plastic multiplier as the numpy return map."""
    rng = np.random.default_rng(3)
    eps = np.concatenate([1e-4 * rng.normal(size=(200, 3)),  # small: some elastic
                          3e-3 * rng.normal(size=(200, 3)),  # large: plastic
                          np.abs(3e-3 * rng.normal(size=(100, 3))) + 2e-3])  # dilated: the apex
    ref = numpy_map(model, eps)
    got = _kernel_return(model, eps)
    for name, a, b in zip(("tau", "eps_e", "D", "dgamma"), got, ref):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max()), name
    plastic = ref[3] > 0
    strength = not (isinstance(model, DruckerPrager) and model.phi == 0 and model.c == 0)
    assert 0.1 < plastic.mean() < 0.95 or not strength  # both branches are checked
    if isinstance(model, DruckerPrager) and model.phi > 0:
        assert np.any(np.all(ref[2] == 0.0, axis=(1, 2)))  # apex points among them
    if isinstance(model, DruckerPrager) and model.phi == 0:  # no apex: the pressure is kept
        p_trial = (eps @ (model.lame[0] * np.ones((3, 3)) + 2 * model.lame[1] * np.eye(3))).mean(axis=1)
        assert np.allclose(got[0].mean(axis=1), p_trial, rtol=1e-12, atol=1e-9)


def _mixed(kind: str, sigma: np.ndarray, J: np.ndarray):
    """A model of ``kind`` whose yield surface passes through the median GIMP of the Cauchy
    stresses ``sigma`` (n, 3, 3): about half of the GIMPs yield."""
    tau = sigma * J[:, None, None]
    p = np.trace(tau, axis1=1, axis2=2) / 3.0
    s = tau - p[:, None, None] * np.eye(3)
    q = np.sqrt(1.5 * np.sum(s * s, axis=(1, 2)))
    if kind == "VonMises":
        return VonMises(E=1e6, nu=0.3, yield_stress=float(np.median(q)))
    if kind == "DruckerPrager":
        alpha = DruckerPrager(E=1e6, nu=0.3, phi=30.0, psi=10.0).cone[0]
        k = float(np.median(q + alpha * p))
        sp = np.sin(np.radians(30.0))
        return DruckerPrager(E=1e6, nu=0.3, phi=30.0, psi=10.0, c=k * (3.0 - sp) / (6.0 * np.cos(np.radians(30.0))))
    return Hencky(E=1e6, nu=0.3)


@pytest.mark.parametrize("kind", ["Hencky", "VonMises", "DruckerPrager"])
@pytest.mark.parametrize("fbar", ["no", "yes"])
def test_kernel_equals_numpy_path(tmp_path, monkeypatch, kind, fbar):
    """Straddling GIMPs, cut cells, a pre-deformed state and contact: r, K, F, J, b_e, sigma and
    the plastic multipliers of the compiled kernel are those of the numpy path."""
    model = straddling_model(tmp_path)
    model.config["Solver"]["F-bar"] = fbar
    du = 1e-3 * np.random.default_rng(2).normal(size=setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system.num_dofs)
    elastic = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system.evaluate(du, tangent=False)[4]
    model.materials = [_mixed(kind, elastic.sigma, elastic.J)]
    # plain Hencky has its own (symmetric) kernel: this one is checked on it all the same
    monkeypatch.setattr(StepSystem, "compiled", property(lambda self: False))
    system = setup_step(model, 1.0, 1.0, RunLog(quiet=True)).system
    assert system.compiled_plastic and (system.fbar is not None) == (fbar == "yes")
    r1, fi1, _, K1, t1, _ = system.evaluate(du)
    monkeypatch.setenv("MPMX_COMPILED", "0")
    assert not system.compiled_plastic
    r2, fi2, _, K2, t2, _ = system.evaluate(du)
    assert np.linalg.norm(r1 - r2) <= 1e-12 * np.linalg.norm(r2)
    K1, K2 = to_scipy(K1), to_scipy(K2)
    assert abs(K1 - K2).max() <= 1e-12 * abs(K2).max()
    for name in ("F", "J", "be", "sigma", "deps_p"):
        a, b = getattr(t1, name), getattr(t2, name)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * max(np.abs(b).max(), 1e-300)), name
    if kind != "Hencky":
        assert 0.2 < np.mean(t2.deps_p > 0) < 0.8  # plastic and elastic GIMPs


@pytest.mark.parametrize("kind", ["VonMises", "DruckerPrager"])
def test_plastic_fbar_tangent_matches_finite_difference(tmp_path, kind):
    """The compiled kernel's consistent tangent (plastic GIMPs, F-bar, non-associated flow for
    Drucker-Prager) is the derivative of its residual."""
    model = straddling_model(tmp_path)
    model.config["Solver"]["F-bar"] = "yes"
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    free, du, direction = free_increment(setup.system, setup.fixed, np.random.default_rng(11), 1e-3)
    elastic = setup.system.evaluate(du, tangent=False)[4]
    model.materials = [_mixed(kind, elastic.sigma, elastic.J)]
    setup = setup_step(model, 1.0, 1.0, RunLog(quiet=True))
    system = setup.system
    assert system.compiled_plastic
    r, _, _, K, trial, _ = system.evaluate(du)
    assert 0.2 < np.mean(trial.deps_p > 0) < 0.8
    rel = residual_fd_error(system, free, du, direction, 1e-7, K)[0]
    print(f"{kind} F-bar tangent vs finite difference: {rel:.2e}")
    assert rel < 1e-5, rel
