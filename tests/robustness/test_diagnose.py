"""Messages that name the cause when a mechanism locks, and warnings when a static analysis
changes branch at a change point of a linkage (mecano_py/solvers/diagnose.py; measured
values in docs/robustness.md, "Mechanisms").

Four-bars are inputs/four_bar.yaml with the changes of test_extremes_mechanisms.py.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from test_extremes_mechanisms import FOUR_BAR, _branches, _edit, _parallelogram, _wrap

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.output import open_result
from mecano_py.solvers import diagnose

INPUTS = FOUR_BAR.parent
# the rocker's reach of four_bar.yaml: crank and coupler folded onto one line
PHI_MAX = math.asin((25 - (math.sqrt(20) - 1) ** 2) / 24)     # 0.569659 rad


def _rocker_driven(analysis: str | None = None) -> str:
    """four_bar.yaml driven by its rocker (hinge D) to 1 rad, beyond its reach."""
    t = _edit(FOUR_BAR.read_text(), "  - {joint: A, angle: 6.283185307179586, function: turn}",
              "  - {joint: D, angle: 1.0, function: turn}")
    t = _edit(t, "steps: 36", "steps: 20")
    if analysis is not None:
        t = _edit(t, "analysis:\n  type: static\n  steps: 20", analysis)
    return t


def _run(text: str, out: Path | None = None) -> api.RunResult:
    deck = api.loads_deck(text)
    return api.solve(api.build_model(deck), deck, output=out)


def _level(message: str, pattern: str) -> float:
    m = re.search(pattern, message)
    assert m, f"`{pattern}` not in: {message}"
    return float(m.group(1))


# --- a mechanism that locks: the stop message names the cause --------------------------------

def test_drive_past_the_reach_is_named_api_and_cli(tmp_path, mecano):
    """The rocker drive asks for 1 rad, the linkage reaches 0.569659: the message names the
    drive and the joints its equation becomes dependent on, and extrapolates the dead point
    from the smallest singular value of the constraint Jacobian at the last two converged
    increments (rho^2 falls linearly to a dead point)."""
    text = _rocker_driven()
    res = _run(text)
    assert res.status == "diverged"
    msg = res.message
    # the old message stays as it was, the diagnosis follows it
    assert msg.startswith("static analysis stopped at load level 0.569629: the increment to")
    assert "drive `D` (angle) asks for a position the linkage cannot reach" in msg
    clause = msg.split("cannot reach", 1)[1]
    for joint in "ABCD":
        assert f"`{joint}`" in clause
    assert "rank 17 of 18" in msg       # 17 joint equations + the drive, one dependence
    # the last converged level is 3e-5 before the dead point; the extrapolation lands on it
    # to the 6 digits printed (measured 0.569659 = PHI_MAX): 1e-5 asks for a real estimate
    t_zero = _level(msg, r"at load level ([0-9.]+) \(extrapolated")
    assert t_zero == pytest.approx(PHI_MAX, abs=1e-5)

    deck = tmp_path / "reach.yaml"
    deck.write_text(text, encoding="utf-8")
    result = mecano("run", deck, "-q")
    assert result.exit_code == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert "diverged: static analysis stopped at load level 0.569629" in result.stderr
    assert "drive `D` (angle) asks for a position the linkage cannot reach" in result.stderr
    with open_result(tmp_path / "four_bar.h5") as f:
        assert f.status == "diverged"
        assert "drive `D` (angle) asks for a position" in f.message


def test_drive_past_the_reach_is_named_in_dynamics():
    """The same linkage driven in dynamics (h = 0.05): the halvings stop at the same level;
    without a trend the state reached (rho = 7e-4 < NEAR_ALONE) names the drive. The same
    with error-controlled steps, which stop when the step falls below min_step."""
    res = _run(_rocker_driven("analysis:\n  type: dynamic\n  end: 1\n  step: 0.05"))
    assert res.status == "diverged"
    assert res.message.startswith("dynamic analysis stopped at t = 0.569629")
    assert "drive `D` (angle) asks for a position the linkage cannot reach" in res.message
    assert "near t = 0.569629 (rank 17 of 18" in res.message
    # error-controlled steps stop at min_step (0.568758, measured rho = 3.9e-3 there)
    res = _run(_rocker_driven("analysis:\n  type: dynamic\n  end: 1\n  step: 0.05\n"
                              "  accuracy: {rtol: 1.0e-2, min_step: 1.0e-4}"))
    assert res.status == "diverged"
    assert "below min_step" in res.message
    assert "drive `D` (angle) asks for a position the linkage cannot reach" in res.message


def test_joints_that_lock_at_a_change_point_are_named():
    """The parallelogram four-bar with too few iterations (3, no halving) to pass its change
    point at load level 0.25 (crank pi/2, every link on one line): the joints alone become
    dependent there (a self-stress along the line needs no drive torque), so the message
    says the mechanism locks and names the four joints, not the drive."""
    res = _run(_parallelogram("analysis:\n  type: static\n  steps: 36\n  max_iterations: 3\n"
                              "  max_cuts: 0\n"))
    assert res.status == "diverged"
    msg = res.message
    assert "the mechanism locks (a singular configuration of its joints)" in msg
    clause = msg.split("the mechanism locks", 1)[1]
    for joint in "ABCD":
        assert f"`{joint}`" in clause
    assert "drive" not in clause
    # rho falls linearly to a crossing of branches: extrapolated from crank angles 70 and 80
    # degrees, measured 0.250755 (rho is not quite linear over 10 degrees)
    t_zero = _level(msg, r"at load level ([0-9.]+) \(extrapolated")
    assert t_zero == pytest.approx(0.25, abs=2e-3)


def test_a_failure_away_from_a_singular_configuration_is_not_blamed_on_the_joints():
    """four_bar.yaml with one Newton iteration allowed fails at its first increment, where
    the joints are far from dependent (rho = 0.16): the message is the old one."""
    res = _run(_edit(FOUR_BAR.read_text(), "  steps: 36", "  steps: 36\n  max_iterations: 1\n"
                     "  max_cuts: 0"))
    assert res.status == "diverged"
    assert "did not converge" in res.message
    assert "locks" not in res.message and "cannot reach" not in res.message


def test_the_diagnosis_never_raises():
    """A non-finite iterate or a model without joints: no clause, no exception."""
    deck = api.loads_deck(_rocker_driven())
    system = System(api.build_model(deck))
    state = system.initial_state()
    bad = state.copy()
    bad.x[:] = np.nan
    assert diagnose.explain_failure(system, state, bad, 0.0, 0.05) == ""   # rho = 0.06
    assert diagnose.explain_failure(system, bad, bad, 0.0, 0.05) == ""
    assert diagnose.explain_failure(system, None, None, 0.0, 0.05) == ""
    plain = System(api.build_model(api.load_deck(INPUTS / "bend45.yaml")))
    assert diagnose.explain_failure(plain, plain.initial_state(), None, 0.0, 0.1) == ""


def test_rank_and_self_stress_of_a_singular_jacobian():
    """At the parallelogram's change point (crank pi/2, all links on the x axis) the
    constraint Jacobian loses one rank: its smallest singular value is round-off, and the
    left null vector (a self-stress) lies on the x-translation rows of the four joints."""
    text = _parallelogram("analysis:\n  type: static\n  steps: 36\n")
    deck = api.loads_deck(text)
    system = System(api.build_model(deck))
    state = system.initial_state()
    # the exact configuration at crank pi/2: crank and rocker turned by pi/2 about z, the
    # coupler translated (B at (-1, 0))
    model = system.model
    state.x[model.node_names.index("b")] = [-1.0, 0.0, 0.0]
    quarter = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    for node in ("a", "d"):
        state.q[model.node_names.index(node)] = quarter
    ev = system.evaluate(state, 0.25, with_tangent=False)
    b, rows = diagnose.scaled_jacobian(system, ev)
    spec = diagnose.Spectrum(b)
    assert spec.rho <= 1e-7                  # round-off: the Gram matrix resolves ~1e-8
    assert spec.sigma[-2] / spec.sigma[0] >= 1e-2      # one rank only
    names = diagnose.dependent_entities(model, rows, spec.u)
    assert sorted(names) == ["joint `A`", "joint `B`", "joint `C`", "joint `D`"]
    # against an SVD of the whole dense matrix
    s = np.linalg.svd(b.toarray(), compute_uv=False)
    np.testing.assert_allclose(spec.sigma[:-1], s[:-1], rtol=1e-10)


# --- branch changes in statics -----------------------------------------------------------------

def _branch_changes(res: api.RunResult, out: Path) -> dict[float, bool]:
    """For the change points 0.25 and 0.75 (crank pi/2, 3 pi/2): did the stored solution
    leave the branch it was on (parallelogram or crossed), from the exact kinematics?"""
    with open_result(out) as f:
        t, a, d = (np.asarray(f.times), np.asarray(f["joints/A/angle"]),
                   np.asarray(f["joints/D/angle"]))
    par, cross = _branches(a)
    on_par = np.abs(_wrap(d - par)) < 1e-6
    on_cross = np.abs(_wrap(d - cross)) < 1e-6
    assert np.all(on_par | on_cross)
    changed = {}
    for tc in (0.25, 0.75):
        before = np.flatnonzero(t < tc - 1e-9)[-1]
        after = np.flatnonzero(t > tc + 1e-9)[0]
        changed[tc] = bool(on_par[before] != on_par[after])
    return changed


def test_a_branch_change_is_warned_about_and_a_kept_branch_is_not(tmp_path, mecano):
    """The parallelogram through both change points in 20, 36 and 37 increments: where the
    stored motion leaves its branch (checked against the exact kinematics of both
    branches) there is one warning naming the level and the four joints, and none where it
    keeps its branch. Measured: 20 and 36 increments change branch at 0.75 only, 37 keeps
    the parallelogram throughout (the answer depends on the predictor; the warning must
    follow it)."""
    seen = {True: 0, False: 0}
    for steps in (20, 36, 37):
        out = tmp_path / f"par{steps}.h5"
        res = _run(_parallelogram(f"analysis:\n  type: static\n  steps: {steps}\n"), out)
        assert res.status == "completed", res.message
        changed = _branch_changes(res, out)
        for tc, switched in changed.items():
            hits = [w for w in res.warnings if re.search(
                r"changed branch near load level ([0-9.]+)", w)
                and abs(_level(w, r"near load level ([0-9.]+)") - tc) <= 1.5 / steps]
            assert len(hits) == int(switched), (steps, tc, res.warnings)
            for w in hits:
                assert all(f"`{j}`" in w for j in "ABCD") and "drive" not in w
            seen[switched] += 1
        assert len(res.warnings) == sum(changed.values())
    assert seen[True] and seen[False], "both outcomes must be exercised"

    # the warning reaches the CLI's stderr and the result file's message
    deck = tmp_path / "par.yaml"
    deck.write_text(_parallelogram("analysis:\n  type: static\n  steps: 20\n"), "utf-8")
    result = mecano("run", deck, "-q")
    assert result.exit_code == 0, result.stderr
    assert "warning: the static analysis changed branch near load level 0.75" in result.stderr
    with open_result(tmp_path / "four_bar.h5") as f:
        assert f.status == "completed"
        assert "warning: the static analysis changed branch" in f.message


def _slider_crank_static() -> str:
    """inputs/slider_crank.yaml (flexible rod, four joints, crank drive) as a static
    analysis over one crank turn in 36 increments."""
    t = (INPUTS / "slider_crank.yaml").read_text()
    t = _edit(t, "  type: dynamic\n  end: 0.08\n  step: 0.0002\n"
                 "  integrator: {scheme: generalized-alpha, rho_inf: 0.9}\n",
              "  type: static\n  end: 0.04\n  steps: 36\n")
    i, j = t.index("\ninitial:"), t.index("\nfunctions:")
    return t[:i] + t[j:]


def _truss_short() -> str:
    """inputs/deployable_truss.yaml up to load level 1.3 (the lowering and the start of the
    fold: 31 of its 80 increments, to keep the test short)."""
    t = (INPUTS / "deployable_truss.yaml").read_text()
    head, rest = t.split("  times: [", 1)
    times, tail = rest.split("]", 1)
    kept = [x for x in times.split(",") if float(x) <= 1.3 + 1e-9]
    return head + "  times: [" + ",".join(kept) + "]" + tail


@pytest.mark.parametrize("name", ["four_bar", "slider_crank", "deployable_truss"])
def test_no_branch_warning_on_the_example_decks(name, monkeypatch):
    """No false positives: the example mechanisms run statically give no warning, while the
    monitor watched every increment. Measured smallest rho over the run: four_bar 0.164,
    slider_crank 0.365 (the rod is flexible: each joint alone), deployable_truss 0.139."""
    texts = {"four_bar": FOUR_BAR.read_text(), "slider_crank": _slider_crank_static(),
             "deployable_truss": _truss_short()}
    seen: list[float] = []
    original = diagnose.BranchMonitor._observe

    def spy(self, ev, record):
        original(self, ev, record)
        seen.append(self.window[-1][2].rho)

    monkeypatch.setattr(diagnose.BranchMonitor, "_observe", spy)
    res = _run(texts[name])
    assert res.status == "completed", res.message
    assert res.warnings == []
    assert len(seen) == len(res.records)             # every increment and the initial state
    assert min(seen) > 0.1                           # far from any dependence
