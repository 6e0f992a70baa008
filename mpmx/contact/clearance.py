"""Contact corners proven outside a rigid body without a closest-point query.

Most corners that the broad phase keeps never touch the body: they lie in its bounding box but
away from its surface. Their exact closest point is the largest part of a contact evaluation
(the BVH traversal), yet all that an evaluation needs of them is that they are outside: out of
contact, no force, no stiffness. :class:`Clearance` proves that without a query.

The distance of a point to a surface is 1-Lipschitz in the point and in the surface's motion.
Let a corner be outside at distance d_q from the surface when it was last queried, at x_q, with
the body at pose (b_q, R_q). The open ball B(x_q, d_q) meets no surface point and holds x_q,
which is outside, so the whole ball is outside the body. Now the corner is at x and the body at
(b, R): every body point X moved by |(b - b_q) + (R - R_q)(X - c0)| <= m with

    m = |b - b_q| + ||R - R_q||_F r_max,   r_max = max over the vertices |X_v - c0|

(the displacement of a rigid motion is convex in X, so its maximum over the body is at a
vertex). A body point at x would have come from one within m of x, inside B(x_q, d_q) when
|x - x_q| + m < d_q: impossible. So the corner is outside while

    s = d_q - |x - x_q| - m > margin   (margin: 1e-9 times the body size, for round-off),

and it is queried again only when s falls to the margin, or below (also when x is not finite,
so a diverging iterate still reaches the query's checks). The forces and stiffness are therefore
exactly those of a query of every corner; only the fields of the skipped corners differ: their
gap is the lower bound s (positive), the rest is from their last query and ``turning`` is False.
"""
from __future__ import annotations

import numpy as np

from mpmx.contact.features import SignedDistance

#: the slack left for round-off, times the body's bounding-box diagonal [-]
MARGIN = 1e-9
#: False: every corner is queried in every evaluation (the benches' baseline)
ENABLED = True


class Clearance:
    """The last query of each of ``nc`` contact corners (one step's :class:`ContactCorners`):
    its position x_q (nc, 3) [m], its distance to the surface d_q (nc,) [m] where it was
    outside (0 where inside: never skipped), the pose of its body then (an index into
    ``poses``: each query's translations (n_bodies, 3) [m] and rotations (n_bodies, 3, 3)),
    and the query's result (a SignedDistance of all corners)."""

    def __init__(self, nc: int):
        self.x = np.zeros((nc, 3))
        self.distance = np.zeros(nc)  # 0: query it
        self.pose = np.zeros(nc, dtype=np.int64)
        self.poses: list[tuple[np.ndarray, np.ndarray]] = []
        self.last: SignedDistance | None = None
        self._radius: dict[int, float] = {}  # body index -> r_max [m]
        self.queried = 0  # corners queried, over the step
        self.skipped = 0  # corners proven outside without a query

    def radius(self, j: int, body) -> float:
        """r_max of body ``j`` (module doc), computed when first needed."""
        if j not in self._radius:
            v = np.asarray(body.surface.vertices, dtype=float)
            self._radius[j] = float(np.max(np.linalg.norm(v - body.centre0, axis=1))) if len(v) else 0.0
        return self._radius[j]

    def outside(self, x: np.ndarray, body: np.ndarray, bodies: list,
                exact: np.ndarray | None = None) -> np.ndarray:
        """(nc,) the lower bound s of each corner's distance (module doc) where it proves the
        corner at ``x`` (nc, 3) outside its body ``bodies[body[c]]``, NaN where it does not
        (and where ``exact`` (nc,) bool asks for the query all the same)."""
        b_q = np.array([t for t, _ in self.poses])  # (P, n_bodies, 3)
        R_q = np.array([R for _, R in self.poses])  # (P, n_bodies, 3, 3)
        table = np.empty(b_q.shape[:2])  # (P, n_bodies) the bound m of each pose and body [m]
        for j, b in enumerate(bodies):
            turn = np.linalg.norm(b.rotation - R_q[:, j], axis=(1, 2))
            table[:, j] = np.linalg.norm(b.translation - b_q[:, j], axis=1) + MARGIN * b.features.size
            if np.any(turn > 0.0):
                table[:, j] += turn * self.radius(j, b)
        motion = table[self.pose, body]
        slack = self.distance - np.linalg.norm(x - self.x, axis=1) - motion
        ok = slack > 0.0  # False for NaN
        if exact is not None:
            ok &= ~exact
        return np.where(ok, slack, np.nan)

    def record(self, rows: np.ndarray, x: np.ndarray, bodies: list, sd: SignedDistance) -> None:
        """Keep the query ``sd`` of the corners ``rows`` at ``x`` (len(rows), 3)."""
        self.x[rows] = x
        self.distance[rows] = np.where(sd.gap > 0.0, np.linalg.norm(x - sd.closest, axis=1), 0.0)
        self.pose[rows] = len(self.poses)
        self.poses.append((np.array([b.translation for b in bodies], dtype=float),
                           np.array([b.rotation for b in bodies], dtype=float)))
        if self.last is None:
            self.last = sd
            return
        for name in self.last.__dataclass_fields__:
            getattr(self.last, name)[rows] = getattr(sd, name)


def bounded_distances(x: np.ndarray, body: np.ndarray, bodies: list, clearance: Clearance, query,
                      exact: np.ndarray | None = None) -> SignedDistance:
    """The signed distances of the corners at ``x`` (nc, 3) to their bodies, by ``query(x,
    rows)`` (a SignedDistance of the corners ``rows``) for the corners that ``clearance`` cannot
    prove outside (module doc), the others from their last query with the gap set to the
    bound."""
    nc = x.shape[0]
    bound = clearance.outside(x, body, bodies, exact) if clearance.last is not None else np.full(nc, np.nan)
    rows = np.flatnonzero(np.isnan(bound))
    clearance.queried += rows.size
    clearance.skipped += nc - rows.size
    if rows.size or clearance.last is None:
        clearance.record(rows, x[rows], bodies, query(x[rows], rows))
    last, skip = clearance.last, np.flatnonzero(~np.isnan(bound))
    gap, turning = last.gap.copy(), last.turning.copy()
    gap[skip], turning[skip] = bound[skip], False
    return SignedDistance(closest=last.closest.copy(), gap=gap, normal=last.normal.copy(),
                          triangle=last.triangle.copy(), feature=last.feature.copy(), edge=last.edge.copy(),
                          turning=turning)
