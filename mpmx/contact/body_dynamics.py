"""Newmark inertia terms of a rigid body, for dynamic stages (issue 16: the hook for part A).

The body's unknowns over a step are those of :mod:`mpmx.contact.free_body`: the translation
increment db [m] and the spatial rotation-vector increment dtheta [rad], R_{n+1} = exp(dtheta) R_n.
Translation (spatial, Newmark with beta, gamma):

    a = (db - dt v_n - dt^2 (1/2 - beta) a_n) / (beta dt^2),   v = v_n + dt ((1 - gamma) a_n + gamma a)

Rotation (Simo and Vu-Quoc 1988, the material form): the body-frame increment is
Theta = R_n^T dtheta (exactly: exp(dtheta) R_n = R_n exp(R_n^T dtheta)), and the body-frame
angular velocity W and acceleration A follow the same Newmark formulas in Theta, W_n, A_n.
Euler's equations give the inertial torque in space, tau = R_{n+1} (J A + W x J W), J the
diagonal inertia of the body frame about the centre of rotation (the centre of mass when the
body is given with its default centre). The inertial residual of the body is

    r_inertia = [m a ; tau]   (added to r_b, r_theta of :mod:`mpmx.contact.free_body`: inertia
                               then balances contact, weight and their moments)

and its derivative with respect to (db, dtheta), with dphi = J_l(dtheta) d(dtheta):

    d(m a)/d db = m / (beta dt^2) I
    d tau / d dtheta = -[tau]x J_l + R_{n+1} (J / (beta dt^2) + ([W]x J - [J W]x) gamma / (beta dt)) R_n^T

How part A plugs it in: set ``BodyStep.newmark`` (:class:`mpmx.contact.free_body.BodyStep`)
to a :class:`Newmark` (the body's state at t_n, dt [s], beta, gamma) before the Newton solve of
a dynamic step; :class:`~mpmx.contact.free_body.CoupledSystem` then adds
:func:`inertia_terms` to the body's residual and tangent (on one rank). After the step,
:func:`advance` gives the state at t_{n+1} from the converged increments. In static steps
``newmark`` stays None (no inertia). A body with mass 0 and inertia 0 has no inertia. The
first dynamic step needs consistent starting accelerations (m a_0 = the force on the body at
t_0, e.g. g for a body released in free fall; from a static stage in equilibrium, 0):
Newmark's accuracy rests on them (``tests/test_body_dynamics.py``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mpmx.contact import pose


@dataclass
class BodyMotion:
    """A rigid body's rates at the start of a step."""

    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) spatial [m/s]
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) spatial [m/s^2]
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) body frame [rad/s]
    angular_acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) body frame [rad/s^2]
    #: (6,) the share of the contact in ``acceleration`` and ``angular_acceleration``: the
    #: last step's (average) contact force over the mass and J^-1 R^T times its torque
    contact_acceleration: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def without_contact(self) -> "BodyMotion":
        """The rates a Newmark step starts from: the contact acts within each step as an
        impulse (:func:`advance`), so its share is taken out of the accelerations."""
        c = np.asarray(self.contact_acceleration, dtype=float)
        return BodyMotion(self.velocity, self.acceleration - c[:3], self.angular_velocity,
                          self.angular_acceleration - c[3:])


def contact_rates(mass: float, inertia, R: np.ndarray, force, torque) -> np.ndarray:
    """(6,) the accelerations f / m and J^-1 R^T torque (body frame) of a contact ``force``
    (3,) [N] and ``torque`` (3,) [N m] on a body of ``mass`` [kg], body-frame ``inertia``
    (3,) [kg m^2] and rotation ``R`` (3, 3) (zero where the mass or inertia is zero)."""
    J = np.asarray(inertia, dtype=float)
    lin = np.asarray(force, dtype=float) / mass if mass > 0.0 else np.zeros(3)
    rot = np.divide(R.T @ np.asarray(torque, dtype=float), J, out=np.zeros(3), where=J > 0.0)
    return np.concatenate([lin, rot])


@dataclass
class Newmark:
    """What a dynamic step needs for one body: its rates at t_n and the Newmark parameters."""

    motion: BodyMotion
    dt: float  # [s]
    beta: float = 0.25
    gamma: float = 0.5

    @property
    def impulse(self) -> bool:
        """The contact acts as an impulse over the step (:func:`advance`;
        :func:`mpmx.dynamics.newmark.contact_as_impulse`)."""
        from mpmx.dynamics.newmark import contact_as_impulse

        return contact_as_impulse(self.beta, self.gamma)


def _rates(x: np.ndarray, v_n: np.ndarray, a_n: np.ndarray, nm: Newmark) -> tuple[np.ndarray, np.ndarray]:
    """Newmark acceleration and velocity at t_{n+1} for the increment ``x`` (3,)."""
    dt, beta, gamma = nm.dt, nm.beta, nm.gamma
    a = (x - dt * v_n - dt**2 * (0.5 - beta) * a_n) / (beta * dt**2)
    return a, v_n + dt * ((1.0 - gamma) * a_n + gamma * a)


def inertia_terms(mass: float, inertia: np.ndarray, R_n: np.ndarray, db: np.ndarray,
                  dtheta: np.ndarray, nm: Newmark) -> tuple[np.ndarray, np.ndarray]:
    """The inertial residual (6,) [N, N m] and its derivative (6, 6) with respect to the body
    unknowns (db, dtheta) of a body of ``mass`` [kg] and body-frame ``inertia`` (3,) [kg m^2],
    rotation ``R_n`` (3, 3) at the step's start (module doc)."""
    mo = nm.motion
    a, _ = _rates(db, mo.velocity, mo.acceleration, nm)
    Theta = R_n.T @ dtheta
    A, W = _rates(Theta, mo.angular_velocity, mo.angular_acceleration, nm)
    Jb = np.diag(inertia)
    R = pose.exp_matrix(dtheta) @ R_n
    tau = R @ (Jb @ A + np.cross(W, Jb @ W))
    K = np.zeros((6, 6))
    K[:3, :3] = mass / (nm.beta * nm.dt**2) * np.eye(3)
    dA = 1.0 / (nm.beta * nm.dt**2)
    dW = nm.gamma / (nm.beta * nm.dt)
    K[3:, 3:] = (-pose.skew(tau) @ pose.left_jacobian(dtheta)
                 + R @ (Jb * dA + (pose.skew(W) @ Jb - pose.skew(Jb @ W)) * dW) @ R_n.T)
    return np.concatenate([mass * a, tau]), K


def advance(R_n: np.ndarray, db: np.ndarray, dtheta: np.ndarray, nm: Newmark,
            contact: np.ndarray | None = None) -> BodyMotion:
    """The rates at t_{n+1} from the converged increments ``db``, ``dtheta`` (3,) of a step
    that started from ``nm.motion`` (:meth:`BodyMotion.without_contact`).

    ``contact`` (6,): :func:`contact_rates` of the step-average contact force and torque on
    the body (:func:`mpmx.contact.penalty.dynamic_normal_force`). The contact acts over the
    step as an impulse: the residual took it with the weight 1 / gamma, so that the velocity
    v(db) gains dt c (c = f / m) from it, and the physical acceleration at t_{n+1} is
    a(db) + (1 - 1 / gamma) c (alike for A with J^-1 R^T torque); ``c`` is kept, to be taken
    out at the next step's start (:meth:`BodyMotion.without_contact`). With the
    discrete-gradient normal force an impact then conserves energy with trapezoidal Newmark
    (module :mod:`mpmx.dynamics.newmark`, Contact)."""
    mo = nm.motion
    a, v = _rates(db, mo.velocity, mo.acceleration, nm)
    A, W = _rates(R_n.T @ dtheta, mo.angular_velocity, mo.angular_acceleration, nm)
    c = np.zeros(6) if contact is None or not nm.impulse else np.asarray(contact, dtype=float)
    k = 1.0 - 1.0 / nm.gamma
    return BodyMotion(velocity=v, acceleration=a + k * c[:3], angular_velocity=W,
                      angular_acceleration=A + k * c[3:], contact_acceleration=c.copy())
