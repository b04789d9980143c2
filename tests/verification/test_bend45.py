"""45-degree bend (Bathe & Bolourchi), Cardona & Geradin 1988, section 8.2, Table I.

inputs/bend45.yaml: an arc of radius 100 in the x-y plane, 8 straight elements, clamped at
the root, a dead tip force along +z of 600 applied in 6 equal increments (300 at t = 0.5,
600 at t = 1). The load 450 comes from a second run with increments of 75
(``times: [0.125, ..., 0.75]``), which also reaches 300 at t = 0.5 by another path.

Checked: the tip against Table I within 0.5 % of the tip displacement, for both beam
formulations; path independence of the objective formulation; the mean number of Newton
iterations per increment against the paper's 7.8; quadratic convergence at the end of the
last increment.

Measured (tolerance 1e-8, `chord_fit` on, the default): objective, 6 increments: 23
iterations (3.8 per increment; 39 without the chord fit); tip at 600 (15.619, 47.009,
53.501), 0.125 % of the displacement from Table I. Paper formulation: 23 iterations (39
without the fit); tip at 600 (15.551, 47.043, 53.499), 0.006 % from Table I. Issue 5's
target: at most 30 Newton iterations in the 6 increments.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from solved import SolvedDeck

DECK = Path(__file__).resolve().parents[2] / "inputs" / "bend45.yaml"
TIP0 = np.array([29.289321881345245, 70.71067811865476, 0.0])
TABLE_I = {  # load -> tip (x, y, z), Cardona & Geradin 1988, Table I
    300.0: np.array([22.14, 58.64, 40.35]),
    450.0: np.array([18.38, 52.11, 48.59]),
    600.0: np.array([15.55, 47.04, 53.50]),
}
PAPER_MEAN_ITERATIONS = 7.8
FINE_TIMES = "[0.125, 0.25, 0.375, 0.5, 0.625, 0.75]"   # increments of 75 up to 450
FORMULATIONS = ("objective", "paper")


def deck_text(formulation: str, times: str | None = None) -> str:
    text = DECK.read_text()
    line = "    orientation: [0, 0, 1]\n"
    assert text.count(line) == 1
    text = text.replace(line, f"{line}    formulation: {formulation}\n")
    if times is not None:
        assert text.count("  steps: 6\n") == 1
        text = text.replace("  steps: 6\n", f"  times: {times}\n")
    return text


class Run(SolvedDeck):
    """The bend solved to a file; the tip read back at given loads."""

    @property
    def increments(self) -> int:
        return len(self.result.records) - 1       # records[0] is the initial state

    def tip_at(self, load: float) -> np.ndarray:
        t = load / 600.0
        i = int(np.argmin(np.abs(self.times - t)))
        assert abs(self.times[i] - t) < 1e-12, f"no stored step at load {load}"
        return self.tip[i]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[tuple[str, str], Run]:
    folder = tmp_path_factory.mktemp("bend45")
    out = {}
    for form in FORMULATIONS:
        out[form, "coarse"] = Run(deck_text(form), folder / f"{form}-coarse.h5")
        out[form, "fine"] = Run(deck_text(form, FINE_TIMES), folder / f"{form}-fine.h5")
    return out


def relative_error(tip: np.ndarray, load: float) -> float:
    """|tip - Table I| / |Table I - unloaded tip|."""
    ref = TABLE_I[load]
    return float(np.linalg.norm(tip - ref) / np.linalg.norm(ref - TIP0))


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("load, which", [(300.0, "coarse"), (450.0, "fine"), (600.0, "coarse")])
def test_tip_matches_table_i(runs, formulation, load, which):
    tip = runs[formulation, which].tip_at(load)
    err = relative_error(tip, load)
    print(f"{formulation:9s} load {load:5.0f}: tip ({tip[0]:.3f}, {tip[1]:.3f}, {tip[2]:.3f}) "
          f"Table I {TABLE_I[load].tolist()} diff {np.round(tip - TABLE_I[load], 3)} "
          f"= {100 * err:.3f} % of the displacement")
    assert err < 5e-3


def test_paper_formulation_reproduces_table_i_closely(runs):
    """The paper's own interpolation lands within the table's rounding (0.01) at 600."""
    for load, which in [(300.0, "coarse"), (450.0, "fine"), (600.0, "coarse")]:
        paper = runs["paper", which].tip_at(load)
        objective = runs["objective", which].tip_at(load)
        print(f"load {load:.0f}: paper - Table I {np.round(paper - TABLE_I[load], 4)}, "
              f"objective - paper {np.round(objective - paper, 4)}")
        assert np.max(np.abs(paper - TABLE_I[load])) < 0.02
        # the two interpolations differ by the discretisation error only
        assert np.linalg.norm(objective - paper) < 5e-3 * np.linalg.norm(paper - TIP0)


def test_objective_formulation_is_path_independent(runs):
    """Load 300 reached by 3 increments of 100 or by 4 of 75: the same state (hyperelastic)."""
    a = runs["objective", "coarse"].tip_at(300.0)
    b = runs["objective", "fine"].tip_at(300.0)
    diff = np.linalg.norm(a - b) / np.linalg.norm(a - TIP0)
    pa = runs["paper", "coarse"].tip_at(300.0)
    pb = runs["paper", "fine"].tip_at(300.0)
    pdiff = np.linalg.norm(pa - pb) / np.linalg.norm(pa - TIP0)
    print(f"tip at 300 by two load paths: objective differs by {diff:.1e}, "
          f"paper by {pdiff:.1e} of the displacement")
    assert diff < 1e-6                  # Newton tolerance 1e-8: converged to ~1e-8
    assert pdiff < 1e-3                 # the paper's update is path dependent, but only slightly


def test_mean_iterations_objective(runs):
    run = runs["objective", "coarse"]
    mean = run.result.iterations / run.increments
    print(f"objective: {run.result.iterations} Newton iterations over {run.increments} "
          f"increments = {mean:.2f} per increment (paper: {PAPER_MEAN_ITERATIONS})")
    assert run.increments == 6
    assert mean <= PAPER_MEAN_ITERATIONS


def test_issue_target_iterations_and_what_the_chord_fit_gives(runs, tmp_path):
    """At most 30 Newton iterations in 6 increments (issue 5), both formulations; without
    the chord fit of the beam nodes (mecano_py/solvers/predictor.py) the same deck needs
    more (measured 39 and 39) and reaches the same tip (tolerance 1e-8)."""
    for form in FORMULATIONS:
        fitted = runs[form, "coarse"]
        assert fitted.increments == 6
        assert fitted.result.iterations <= 30                # measured 23 and 23
        text = deck_text(form).replace("  steps: 6\n", "  steps: 6\n  chord_fit: false\n")
        plain = Run(text, tmp_path / f"{form}-nofit.h5")
        print(f"{form}: {fitted.result.iterations} iterations with the chord fit, "
              f"{plain.result.iterations} without")
        assert plain.result.iterations > fitted.result.iterations + 10
        diff = np.linalg.norm(plain.tip_at(600.0) - fitted.tip_at(600.0))
        assert diff < 1e-6 * np.linalg.norm(fitted.tip_at(600.0) - TIP0)


def test_mean_iterations_paper(runs):
    run = runs["paper", "coarse"]
    requested = 6                                # a halved increment counts once
    mean = run.result.iterations / requested
    cuts = [(r.time, r.cuts) for r in run.result.records if r.cuts]
    print(f"paper: {run.result.iterations} iterations (failed attempts included) over "
          f"{requested} increments = {mean:.2f}; cut increments {cuts}")
    assert mean <= PAPER_MEAN_ITERATIONS


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_quadratic_convergence_last_increment(runs, formulation):
    """r_{k+1} <= C r_k^2 once r_k < 1e-2; robustly, log r_{k+1} / log r_k >= 1.6."""
    record = runs[formulation, "coarse"].result.records[-1]
    r = np.asarray(record.residuals)
    assert record.converged and record.time == pytest.approx(1.0)
    pairs = [(r[k], r[k + 1]) for k in range(len(r) - 1) if 0 < r[k] < 1e-2]
    assert pairs, f"no iteration below 1e-2: {r}"
    c = [b / a**2 for a, b in pairs]
    orders = [np.log(b) / np.log(a) for a, b in pairs]
    print(f"{formulation}: residual ratios {np.array2string(r, precision=2)}; "
          f"C = r_k+1 / r_k^2 = {np.round(c, 3)}, orders {np.round(orders, 2)}")
    tail = [(a, b) for a, b in pairs if a < 1e-3][-2:] or pairs[-1:]
    for a, b in tail:
        assert np.log(b) / np.log(a) >= 1.6
    assert max(c) < 10.0
