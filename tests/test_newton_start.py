"""Where Newton starts and how it is safeguarded (issue 15): the predictor (the previous
increment extrapolated) and the line search modes."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import mpmx

ROOT = Path(__file__).resolve().parents[1]


def example(name: str, **solver) -> dict:
    data = json.loads((ROOT / "examples" / name / "input_data.json").read_text())
    data["Output Data"] = {"vtu data": "no", "vtk data": "no"}
    data["Solver"].update(solver)
    return data


def run(data: dict, folder: Path, name: str, **kw):
    return mpmx.run(data, base_dir=ROOT / "examples" / name, output_dir=folder, quiet=True, **kw)


@pytest.fixture(scope="module")
def tutorial_pair(tmp_path_factory):
    out = {}
    for pred in ("none", "extrapolate"):
        out[pred] = run(example("contact_cube", predictor=pred), tmp_path_factory.mktemp(pred), "contact_cube")
    return out


def test_predictor_gives_the_same_answer_closer_to_it(tutorial_pair):
    """The tutorial (monotone, elastic): the same row to the Newton tolerance, and after the
    first increment (nothing to extrapolate from: the same start) the first correction from
    the prediction lands a thousand times closer than the one from zero."""
    plain, pred = tutorial_pair["none"], tutorial_pair["extrapolate"]
    for a, b in zip(pred.summary.values(), plain.summary.values()):
        assert a == pytest.approx(b, rel=1e-9)
    assert pred.increments[0].errors == plain.increments[0].errors
    for a, b in zip(pred.increments[1:], plain.increments[1:]):
        assert a.errors[1] < 1e-3 * b.errors[1]
        assert a.iterations <= b.iterations


def test_predictor_is_not_carried_across_a_stage(tmp_path):
    """examples/sliding_block: stage 2 (the push) starts from zero, not from stage 1's
    increment (the settling under the weight), so its first error is that of a plain start.
    While the block slides, a predicted start gives every corner a slip increment and the slip
    tangent leaves the block's x translation free (a singular matrix until the wall touches):
    those increments are retried from zero, and the answer is the plain one."""
    plain = run(example("sliding_block", predictor="none"), tmp_path / "a", "sliding_block")
    pred = run(example("sliding_block", predictor="extrapolate"), tmp_path / "b", "sliding_block")
    first = [i for i, h in enumerate(plain.increments) if h.time > 1.0][0]
    assert pred.increments[first].errors[0] == pytest.approx(plain.increments[first].errors[0], rel=1e-6)
    assert np.allclose(pred.state.x, plain.state.x, rtol=0, atol=1e-9)
    for a, b in zip(pred.increments, plain.increments):
        assert np.allclose(a.body_forces, b.body_forces, rtol=1e-6, atol=1e-9 * np.abs(b.body_forces).max())


def test_restart_with_the_predictor_is_bit_for_bit(tmp_path):
    """The last increment's nodal increment is in the checkpoint: the restarted run starts its
    next Newton from the same prediction."""
    data = example("contact_cube", predictor="extrapolate")
    data["Output Data"]["checkpoint every"] = 10
    full = run(data, tmp_path / "a", "contact_cube")
    ckpt = tmp_path / "a" / "checkpoint_10"
    assert list(ckpt.glob("predictor_rank0.npz"))
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    again = run(data, tmp_path / "b", "contact_cube", restart=tmp_path / "b" / "checkpoint_10")
    assert again.summary == full.summary
    assert [h.errors for h in again.increments] == [h.errors for h in full.increments]


def test_predictor_rejected_when_it_is_worse_than_zero(tmp_path):
    """start_from_prediction keeps du = 0 when the prediction's residual is the larger: here a
    prediction 50 times the last increment, which overshoots the contact."""
    from mpmx.simulation import start_from_prediction

    class Log:
        lines: list = []

        def line(self, text):
            self.lines.append(text)

    class Vec:
        def __init__(self, n):
            self.array = np.zeros(n)

        def set(self, v):
            self.array[:] = v

    class Dummy:
        def destroy(self):
            pass

    def evaluate(tangent=True):  # a residual |du - 1| per dof, 0 at du = 1
        res = float(np.linalg.norm(du.array - 1.0))
        return ((None, None, None, Dummy()), Dummy(), 1.0, res), res

    du, log = Vec(3), Log()
    assert start_from_prediction(du, np.full(3, 0.9), evaluate, log) is not None
    assert np.all(du.array == 0.9)
    du = Vec(3)
    assert start_from_prediction(du, np.full(3, 50.0), evaluate, log) is None
    assert np.all(du.array == 0.0) and "predictor not taken" in log.lines[-1]


@pytest.fixture(scope="module")
def footings(tmp_path_factory):
    out = {mode: run(example("strip_footing", **{"line search": mode, "predictor": "none"}),
                     tmp_path_factory.mktemp(mode.replace(" ", "_")), "strip_footing") for mode in ("always", "auto")}
    out["example"] = run(example("strip_footing"), tmp_path_factory.mktemp("example"), "strip_footing")
    return out


def test_line_search_stops_the_footing_cycling(footings):
    """examples/strip_footing: plain Newton cycles in every increment (an error of 0.99, 0.36,
    0.026, 0.99, ... until the iteration cap) and each increment was solved twice. With the
    line search from the start, no solve is wasted: the solves are the iterations of the
    converged increments; "auto" (on after the error grew twice) wastes at most a few per
    increment. Both reach the same equilibrium."""
    always, auto = footings["always"], footings["auto"]
    its = sum(h.iterations for h in always.increments)
    assert always.solver["solves"] == its
    assert all(h.cuts == 0 for h in always.increments + auto.increments)
    assert auto.solver["solves"] < 1.6 * its
    for a, b in zip(auto.increments, always.increments):
        assert np.allclose(a.body_forces, b.body_forces, rtol=1e-7, atol=1e-7 * np.abs(b.body_forces).max())


def test_the_footing_example_needs_less_than_half_the_solves_it_took(footings):
    """examples/strip_footing as it stands (line search always, predictor extrapolate): at most
    half the 187 linear solves it took when issue 15 was filed (82 measured: the predictor
    saves 26, and a predicted start that wanders is abandoned after 3 iterations instead of
    running into the iteration cap), no cut increment, and the equilibrium of the run without
    the predictor."""
    ex, always = footings["example"], footings["always"]
    assert ex.solver["solves"] <= 187 // 2
    assert all(h.cuts == 0 for h in ex.increments)
    for a, b in zip(ex.increments, always.increments):
        assert np.allclose(a.body_forces, b.body_forces, rtol=1e-7, atol=1e-7 * np.abs(b.body_forces).max())
