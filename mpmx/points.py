"""GIMP state as a struct of numpy arrays (no per-point objects).

Every array has the GIMP count ``N`` as its first axis. Lengths in m, volumes in m^3, stresses in Pa.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

#: (8, 3) signs of a box's corners, tensor-product order (corner c at bit d of c along axis d)
CORNER_SIGNS = 2.0 * np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=float) - 1.0


def box_corners(x: np.ndarray, l: np.ndarray) -> np.ndarray:
    """(N, 8, 3) the corners x +/- l of the boxes ``x``, ``l`` (N, 3) [m]."""
    return x[:, None, :] + l[:, None, :] * CORNER_SIGNS[None]


@dataclass
class GimpState:
    """The converged state of all GIMPs at the start of an increment."""

    x: np.ndarray  # (N, 3) centre, current
    X0: np.ndarray  # (N, 3) centre, initial (for the displacement output)
    l: np.ndarray  # (N, 3) half-widths of the axis-aligned domain, current
    l0: np.ndarray  # (N, 3) half-widths, initial
    v: np.ndarray  # (N,) volume, current
    v0: np.ndarray  # (N,) volume, initial
    F: np.ndarray  # (N, 3, 3) deformation gradient (total, from the initial state)
    be: np.ndarray  # (N, 3, 3) elastic left Cauchy-Green tensor
    sigma: np.ndarray  # (N, 3, 3) Cauchy stress
    eps_p: np.ndarray  # (N,) accumulated equivalent plastic strain (0 for elastic models)
    material: np.ndarray  # (N,) int, index into the material list
    gid: np.ndarray  # (N,) int64, global id, fixed for the whole run
    velocity: np.ndarray  # (N, 3) [m/s] (dynamic stages; zero in static ones)
    acceleration: np.ndarray  # (N, 3) [m/s^2] (dynamic stages; zero in static ones)
    #: (N, 8, 3) the contact corners [m], material points: made as the box x +/- l (default),
    #: then moved by the grid's displacement at the end of every step (docs/method.md)
    corners: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.corners is None:
            self.corners = box_corners(self.x, self.l)

    @property
    def size(self) -> int:
        return self.x.shape[0]

    def copy(self) -> "GimpState":
        return replace(self, **{f.name: getattr(self, f.name).copy() for f in fields(self)})


def fill_block(origin, extent, h: float, per_cell: int = 2, material: int = 0) -> GimpState:
    """GIMPs filling the box ``[origin, origin + extent]`` on a regular grid.

    ``per_cell`` GIMPs per cell edge of size ``h``: spacing ``h / per_cell``, half-width
    ``h / (2 per_cell)`` (h/4 for the default 2x2x2 per cell). The extent must be a whole
    number of spacings (checked by the input validation); it is rounded here.
    """
    origin = np.asarray(origin, dtype=float)
    extent = np.asarray(extent, dtype=float)
    spacing = h / per_cell
    counts = np.maximum(np.rint(extent / spacing).astype(np.int64), 1)
    axes = [origin[d] + spacing * (np.arange(counts[d]) + 0.5) for d in range(3)]
    zz, yy, xx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    x = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)
    n = x.shape[0]
    half = np.full((n, 3), 0.5 * spacing)
    volume = np.full(n, spacing**3)
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    return GimpState(
        x=x, X0=x.copy(), l=half, l0=half.copy(), v=volume, v0=volume.copy(),
        F=eye, be=eye.copy(), sigma=np.zeros((n, 3, 3)), eps_p=np.zeros(n),
        material=np.full(n, material, dtype=np.int64), gid=np.arange(n, dtype=np.int64),
        velocity=np.zeros((n, 3)), acceleration=np.zeros((n, 3)),
    )


#: (name, trailing shape) of every GimpState array, in packing order
LAYOUT = [("x", (3,)), ("X0", (3,)), ("l", (3,)), ("l0", (3,)), ("v", ()), ("v0", ()),
          ("F", (3, 3)), ("be", (3, 3)), ("sigma", (3, 3)), ("eps_p", ()), ("material", ()), ("gid", ()),
          ("velocity", (3,)), ("acceleration", (3,)), ("corners", (8, 3))]
WIDTH = sum(int(np.prod(shape)) for _, shape in LAYOUT)  # 74 float64 per GIMP
#: the width before the corners were kept (checkpoints of earlier versions: box corners)
WIDTH_WITHOUT_CORNERS = WIDTH - 24


def take(state: GimpState, idx: np.ndarray) -> GimpState:
    """The GIMPs ``idx`` of ``state`` (copies)."""
    return GimpState(**{f.name: getattr(state, f.name)[idx] for f in fields(state)})


def pack(state: GimpState) -> np.ndarray:
    """(N, 74) float64: every array of every GIMP in one row (ids are exact below 2^53)."""
    n = state.size
    return np.concatenate([getattr(state, name).reshape(n, int(np.prod(shape))).astype(float)
                           for name, shape in LAYOUT], axis=1)


def unpack(buf: np.ndarray) -> GimpState:
    """Inverse of :func:`pack` (also of a (N, 50) row of a version without the corners: they
    are then made as the boxes)."""
    width = buf.shape[1] if buf.ndim == 2 and buf.shape[1] == WIDTH_WITHOUT_CORNERS else WIDTH
    buf = buf.reshape(-1, width)
    n, out, col = buf.shape[0], {}, 0
    for name, shape in LAYOUT:
        k = int(np.prod(shape))
        if col + k > width:
            break
        arr = buf[:, col:col + k].reshape((n,) + shape)
        out[name] = np.rint(arr).astype(np.int64) if name in ("material", "gid") else arr.copy()
        col += k
    return GimpState(**out)


def halve(state: GimpState, which: np.ndarray, axis: int, first_gid: int,
          new_gids: np.ndarray | None = None) -> GimpState:
    """``state`` with the GIMPs ``which`` (N,) bool split in two along ``axis``: each child has
    half the domain (current and initial), half the volume (current and initial, so half the
    mass) and the parent's F, b_e, sigma, plastic strain and material; the children's centres
    are x -/+ l_axis / 2 e_axis, their initial centres X0 + F^-1 (x_child - x) (the GIMP
    deforms affinely). The first child keeps the parent's global id, the second gets
    ``first_gid``, ``first_gid + 1``, ... in the order of the parents (or ``new_gids`` (k,),
    one per parent, when given). Mass, volume, the first moment of volume and the stress
    integral sum v sigma are conserved exactly. The children's corners: the parent's on
    their outer side, the midpoints of the parent's edges along ``axis`` on the cut (the
    parent's corners are a trilinear map of its box)."""
    idx = np.flatnonzero(which)
    if idx.size == 0:
        return state
    kids = take(state, np.concatenate([idx, idx]))
    k = idx.size
    shift = np.zeros((k, 3))
    shift[:, axis] = 0.5 * state.l[idx, axis]
    step = np.concatenate([-shift, shift])
    kids.x = kids.x + step
    kids.X0 = kids.X0 + np.linalg.solve(kids.F, step[..., None])[..., 0]
    kids.l[:, axis] *= 0.5
    kids.l0[:, axis] *= 0.5
    kids.v = 0.5 * kids.v
    kids.v0 = 0.5 * kids.v0
    C = state.corners[idx]
    bit = 1 << axis
    low = np.array([c for c in range(8) if not c & bit])  # the corners on the - side of axis
    mid = 0.5 * (C[:, low] + C[:, low | bit])
    first, second = C.copy(), C.copy()
    first[:, low | bit], second[:, low] = mid, mid
    kids.corners = np.concatenate([first, second])
    second = first_gid + np.arange(k, dtype=np.int64) if new_gids is None else np.asarray(new_gids, np.int64)
    kids.gid = np.concatenate([state.gid[idx], second])
    keep = take(state, np.flatnonzero(~which))
    return GimpState(**{f.name: np.concatenate([getattr(keep, f.name), getattr(kids, f.name)])
                        for f in fields(state)})
