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
  columns are the contact force on it).
"""
from __future__ import annotations

import numpy as np

from mpmx.contact import pose

COLUMNS = ([f"rotation_{a}" for a in "xyz"] + [f"centre_{a}" for a in "xyz"]
           + [f"velocity_{a}" for a in "xyz"] + [f"angular_velocity_{a}" for a in "xyz"]
           + [f"torque_{a}" for a in "xyz"])


def extended(body, path, j: int) -> bool:
    """Whether body ``j`` uses the issue-16 keys: a rotation on the load path or a dof that is
    not ``prescribed``."""
    turns = path.stage_rotation is not None and bool(np.any(path.stage_rotation[:, j] != 0.0))
    return turns or not body.prescribed.all()


def body_states(bodies: list, contact, comm, previous, dt: float, dynamic: bool = False) -> dict:
    """Per body at the end of a converged increment (collective): ``rotation`` (nb, 4)
    quaternions, ``centre`` (nb, 3), ``torque`` (nb, 3) [N m] (summed over ranks), ``velocity``
    and ``angular_velocity`` (nb, 3) from ``previous`` (the last increment's record, or None at
    the start) over ``dt``; in a ``dynamic`` step a free body's Newmark velocity [m/s] and
    spatial angular velocity [rad/s] instead (:mod:`mpmx.contact.body_dynamics`)."""
    nb = len(bodies)
    torque = np.zeros((nb, 3))
    if contact is not None:
        for j, body in enumerate(bodies):
            s = contact.body == j
            torque[j] = -np.cross(contact.x[s] - body.centre, contact.average_force[s]).sum(axis=0)
    torque = comm.allreduce(torque)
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
            "torque": torque, "velocity": velocity, "angular_velocity": omega}


def row(record, j: int) -> list:
    """The extra columns of body ``j`` for an increment ``record``."""
    rot = pose.rotation_vector(np.asarray(record.rotation[j]))
    return [*map(float, rot), *map(float, record.centre[j]), *map(float, record.velocity[j]),
            *map(float, record.angular_velocity[j]), *map(float, record.torque[j])]
