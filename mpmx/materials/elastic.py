"""Isotropic elastic constants shared by the hyperelastic models."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class IsotropicElastic:
    """Young's modulus ``E`` [Pa] and Poisson's ratio ``nu``, with the Lame constants of linear
    elasticity (the small-strain limit of every model built on them)."""

    E: float
    nu: float

    @property
    def lame(self) -> tuple[float, float]:
        """(lambda, mu) [Pa]."""
        lam = self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))
        mu = self.E / (2.0 * (1.0 + self.nu))
        return lam, mu
