"""The rigid bodies' pose, velocity and contact resultants per increment (issue 16, part B).

A body that turns or has a free or fixed dof (the keys of issue 16) gets these columns after
the usual ones of ``rigid_body*.csv`` (increment, time, displacement, force); the files of the
other bodies keep exactly their old columns:

* ``rotation_{x,y,z}`` [rad]: the rotation vector of the body from its placed orientation;
* ``centre_{x,y,z}`` [m]: its centre of rotation;
* ``velocity_{x,y,z}`` [m per unit time], ``angular_velocity_{x,y,z}`` [rad per unit time]:
  in static stages the translation and the spatial rotation of the increment over its length
  (per unit pseudo-time); in dynamic ones a free body's Newmark velocity [m/s] and spatial
  angular velocity [rad/s] (a prescribed body's: the increment's, per unit pseudo-time);
* ``torque_{x,y,z}`` [N m]: the contact torque on the body about its centre (the ``force``
  columns are the contact force on it);
* ``normal_force`` [N]: N = sum_c f_N,c, the corners' normal penalty forces summed as
  magnitudes, each along its own normal n_c; ``friction_{x,y,z}`` [N]: T = the sum of the
  corners' tangential forces on the body, each in the tangent plane of its n_c (with
  f_N,c n_c + f_T,c the corner's force on the material, force = -sum_c (f_N,c n_c + f_T,c)
  and T = -sum_c f_T,c: the same corners, split the same way); ``slip_fraction``:
  the share of N carried by corners on the Coulomb cone (|f_T,c| = mu f_N,c). A body sliding
  with every corner on the cone has |T| = mu N up to the spread of the corners' slip
  directions, whereas the ``force`` columns projected on a plane's normal and tangent also
  hold the tangential parts of the normal forces f_N,c n_c (facets and corners tilted from the
  plane; docs/validation.md, the rolling sphere).
"""
from __future__ import annotations

import numpy as np

from mpmx.contact import pose

COLUMNS = ([f"rotation_{a}" for a in "xyz"] + [f"centre_{a}" for a in "xyz"]
           + [f"velocity_{a}" for a in "xyz"] + [f"angular_velocity_{a}" for a in "xyz"]
           + [f"torque_{a}" for a in "xyz"] + ["normal_force"] + [f"friction_{a}" for a in "xyz"]
           + ["slip_fraction"])


def extended(body, path, j: int) -> bool:
    """Whether body ``j`` uses the issue-16 keys: a rotation on the load path or a dof that is
    not ``prescribed``."""
    turns = path.stage_rotation is not None and bool(np.any(path.stage_rotation[:, j] != 0.0))
    return turns or not body.prescribed.all()


def normal_and_friction(contact, j: int) -> tuple[float, np.ndarray, float]:
    """Body ``j``'s corners of ``contact`` (:class:`mpmx.contact.penalty.ContactState`, this
    rank's): the sum of their normal forces f_N,c = |force_c - f_T,c| [N], of their tangential
    forces f_T,c (3,) [N] (both on the deformable body) and of the normal forces of the corners
    on the Coulomb cone [N]."""
    s = (contact.body == j) & contact.active
    f_N = np.linalg.norm(contact.average_force[s] - contact.f_T[s], axis=1)
    return float(f_N.sum()), contact.f_T[s].sum(axis=0), float(f_N[contact.slip[s]].sum())


def body_states(bodies: list, contact, comm, previous, dt: float, dynamic: bool = False) -> dict:
    """Per body at the end of a converged increment (collective): ``rotation`` (nb, 4)
    quaternions, ``centre`` (nb, 3), ``torque`` (nb, 3) [N m] (summed over ranks), ``velocity``
    and ``angular_velocity`` (nb, 3) from ``previous`` (the last increment's record, or None at
    the start) over ``dt``; in a ``dynamic`` step a free body's Newmark velocity [m/s] and
    spatial angular velocity [rad/s] instead (:mod:`mpmx.contact.body_dynamics`); the contact
    force's normal and tangential parts on the body, ``normal_force`` (nb,) [N], ``friction``
    (nb, 3) [N] and ``slip_fraction`` (nb,) (module doc, :func:`normal_and_friction`)."""
    nb = len(bodies)
    torque, parts = np.zeros((nb, 3)), np.zeros((nb, 5))  # parts: N, T (3), N of the slipping
    if contact is not None:
        for j, body in enumerate(bodies):
            s = contact.body == j
            torque[j] = -np.cross(contact.x[s] - body.centre, contact.average_force[s]).sum(axis=0)
            N, T, N_slip = normal_and_friction(contact, j)
            parts[j] = [N, *(-T), N_slip]
    torque, parts = comm.allreduce(torque), comm.allreduce(parts)
    slip_fraction = np.divide(parts[:, 4], parts[:, 0], out=np.zeros(nb), where=parts[:, 0] > 0.0)
    rotation = np.array([body.quaternion for body in bodies]).reshape(nb, 4)
    translation = np.array([body.translation for body in bodies]).reshape(nb, 3)
    if previous is None or getattr(previous, "rotation", None) is None:
        q0, b0 = np.tile(pose.IDENTITY, (nb, 1)), np.zeros((nb, 3))
    else:
        q0, b0 = np.asarray(previous.rotation), np.asarray(previous.translation)
    inverse = np.array([1.0, -1.0, -1.0, -1.0])
    omega = np.array([pose.rotation_vector(pose.multiply(rotation[j], q0[j] * inverse))
                      for j in range(nb)]).reshape(nb, 3) / dt
    velocity = (translation - b0) / dt
    for j, body in enumerate(bodies):
        if dynamic and body.motion is not None:
            velocity[j] = body.motion.velocity
            omega[j] = body.rotation @ body.motion.angular_velocity
    return {"rotation": rotation, "centre": np.array([b.centre for b in bodies]).reshape(nb, 3),
            "torque": torque, "velocity": velocity, "angular_velocity": omega,
            "normal_force": parts[:, 0].copy(), "friction": parts[:, 1:4].copy(),
            "slip_fraction": slip_fraction}


def row(record, j: int) -> list:
    """The extra columns of body ``j`` for an increment ``record``."""
    rot = pose.rotation_vector(np.asarray(record.rotation[j]))
    return [*map(float, rot), *map(float, record.centre[j]), *map(float, record.velocity[j]),
            *map(float, record.angular_velocity[j]), *map(float, record.torque[j]),
            *contact_parts(record, j)]


def contact_parts(record, j: int) -> list:
    """normal_force, friction_{x,y,z} and slip_fraction of body ``j`` in ``record`` (NaN in a
    record without them: a checkpoint of an older version)."""
    if getattr(record, "normal_force", None) is None:
        return [float("nan")] * 5
    return [float(record.normal_force[j]), *map(float, record.friction[j]),
            float(record.slip_fraction[j])]
