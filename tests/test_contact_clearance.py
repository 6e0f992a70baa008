"""The clearance of the contact corners (mpmx/contact/clearance.py, issue 14's per-GIMP cost):
a corner proven outside the body by its last query is not queried again.

* Along a sequence of evaluations in which the corners and the body move (translated, then
  turned), the corners in contact, and their gaps, normals, closest points, triangles and
  features are the exact query's, bit for bit; each skipped corner is outside and its bound
  is below its true distance; and most corners are skipped (else the clearance buys nothing).
* A corner whose position is not finite is queried (the diverging iterate reaches the
  query's check, which cuts the increment).
* A contact run gives the same forces with and without it, bit for bit.
"""
import numpy as np
import pytest
import trimesh

from mpmx.contact import clearance, pose
from mpmx.contact.clearance import Clearance, bounded_distances
from mpmx.contact.penalty import _query
from mpmx.contact.rigid import RigidBody
from mpmx.errors import StepFailure


def sphere_body():
    return RigidBody(trimesh.creation.icosphere(subdivisions=4, radius=0.2))  # 5120 triangles


def box_body():
    return RigidBody(trimesh.creation.box(extents=(0.4, 0.2, 0.1)).subdivide().subdivide())  # 192


def points_around(body, rng, n):
    """Points in the body's bounding box grown by a quarter: inside, near and away from it."""
    lo, hi = body.bounds
    pad = 0.25 * (hi - lo)
    return rng.uniform(lo - pad, hi + pad, size=(n, 3))


@pytest.mark.parametrize("case", ["sphere, moved", "box, turned"])
def test_skipped_corners_are_outside_and_the_rest_exact(case):
    rng = np.random.default_rng(3)
    body = sphere_body() if case == "sphere, moved" else box_body()
    bodies = [body]
    x = points_around(body, rng, 4000)
    owner = np.zeros(len(x), dtype=np.int64)
    cache = Clearance(len(x))
    skipped = 0
    for it in range(8):  # Newton-like: ever smaller moves of the corners and the body
        step = 2e-3 / 2**it
        x = x + step * rng.normal(size=x.shape)
        if case == "sphere, moved":
            body.move_to(body.translation + step * np.array([0.2, -0.1, -1.0]))
        else:  # turned about its centre by 5 step rad: its ends move by 5 step 0.22 m
            body.move_to(body.translation, pose.multiply(pose.quaternion(np.array([0.0, 0.3, 1.0]) * 5 * step),
                                                         body.quaternion))
        before = cache.skipped
        got = bounded_distances(x, owner, bodies, cache, lambda xs, rows: _query(xs, owner[rows], bodies))
        exact = body.signed_distance(x)
        skip = got.gap != exact.gap  # the skipped corners carry the bound, not the distance
        assert skip.sum() == cache.skipped - before
        assert np.array_equal(got.gap < 0.0, exact.gap < 0.0)
        assert np.all(got.gap[skip] > 0.0)
        assert np.all(got.gap[skip] < exact.gap[skip])  # a lower bound of the true distance
        for name in ("normal", "closest", "triangle", "feature", "turning"):
            assert np.array_equal(getattr(got, name)[~skip], getattr(exact, name)[~skip]), name
        skipped += cache.skipped - before
    assert cache.queried + cache.skipped == 8 * len(x)
    assert skipped > 0.6 * 7 * len(x)  # after the first evaluation, most corners are skipped


def test_a_corner_that_is_not_finite_is_queried():
    body = sphere_body()
    x = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.6]])
    owner = np.zeros(2, dtype=np.int64)
    cache = Clearance(2)
    query = lambda xs, rows: _query(xs, owner[rows], [body])  # noqa: E731
    bounded_distances(x, owner, [body], cache, query)
    x[1, 2] = np.nan
    with pytest.raises(StepFailure):
        bounded_distances(x, owner, [body], cache, query)


def test_a_contact_run_gives_the_same_forces_without_it(tmp_path, monkeypatch):
    import mpmx
    from test_contact_start import coarse_sphere  # a coarse icosphere pressed into a block

    config = coarse_sphere(tmp_path)
    config["Solver"]["number of increments"] = 3
    results = []
    for on in (True, False):
        monkeypatch.setattr(clearance, "ENABLED", on)
        results.append(mpmx.run(config, output_dir=tmp_path / f"out{on}", quiet=True))
    a, b = ([r.contact_force for r in res.increments] for res in results)
    assert np.array_equal(np.array(a), np.array(b))
    assert [r.errors for r in results[0].increments] == [r.errors for r in results[1].increments]
