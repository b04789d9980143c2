"""Error-controlled steps: propagation weighting and the jerk-sized first step
(mecano_py/solvers/adaptive.py; docs/theory.md, "Propagation" and "Start").

References: the optimal step distribution h ~ G^(-1/3) of min sum G(t_n) h_n^3 subject to
sum h_n = T (a Lagrange multiplier: 3 G h^2 = lambda), with its closed-form cost ratio
against uniform steps; the heavy tops of tests/verification/test_adaptive.py against the
DOP853 solution of Euler's equations (rtol = atol = 1e-12) and against fixed steps.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py.errors import DeckError, OptionError
from mecano_py.solvers.adaptive import (
    AdaptiveSettings,
    accelerations_at,
    propagation_time,
    propagation_weight,
    solve_dynamic_adaptive,
)
from mecano_py.solvers.dynamic import solve_dynamic

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
from test_adaptive import (  # noqa: E402
    GA,
    T_TOP,
    _accuracy_deck,
    _error,
    _start,
    _top_case,
)


def test_propagation_time_values():
    assert propagation_time("none", 0.3) == math.inf
    assert propagation_time("linear", 0.3) == 0.3
    assert propagation_time(0.02, 0.3) == 0.02
    for bad in ("always", 0.0, -1.0):
        with pytest.raises(OptionError, match="propagation"):
            propagation_time(bad, 0.3)


@pytest.mark.parametrize("tau", [0.01, 0.05, 1.0])
def test_propagation_weight_keeps_the_step_count_and_is_optimal(tau):
    """r(t) = G^(1/3) / mean G^(1/3): its mean over the run is 1 (same number of steps;
    trapezoidal rule on 20001 points, error < 1e-6), and the steps h ~ 1 / r minimise
    sum G(t_n) h_n^3 (the global error for local errors ~ h^3 grown by G) over the family
    h ~ G^-p at equal count; their cost / the uniform steps' is the closed form
    (int G^(1/3))^3 / (T^2 int G) (to 1e-3 with 4000 steps: discretisation O(1/N))."""
    t0, end = 0.0, 0.05
    t = np.linspace(t0, end, 20001)
    r = np.array([propagation_weight(s, t0, end, tau) for s in t])
    assert np.trapezoid(r, t) / (end - t0) == pytest.approx(1.0, abs=1e-6)
    assert np.all(np.diff(r) < 0)                 # early errors grow for longer
    g = lambda s: 1.0 + (end - s) / tau           # noqa: E731

    def cost(p, n=4000):
        # n steps with h ~ G^-p: boundaries at equal parts of int G^p (inverse cumulative)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (g(t[1:]) ** p + g(t[:-1]) ** p)
                                               * np.diff(t))])
        bounds = np.interp(np.linspace(0.0, cum[-1], n + 1), cum, t)
        h = np.diff(bounds)
        return float(np.sum(g(bounds[:-1] + 0.5 * h) * h ** 3)), h

    costs = {p: cost(p)[0] for p in (0.0, 0.2, 1 / 3, 0.45, 0.6)}
    assert min(costs, key=costs.get) == 1 / 3
    ig = np.trapezoid(g(t), t)
    ig3 = np.trapezoid(g(t) ** (1 / 3), t)
    assert costs[1 / 3] / costs[0.0] == pytest.approx(ig3 ** 3 / ((end - t0) ** 2 * ig),
                                                      rel=1e-3)
    # and the controller's steps (E r^k constant, E ~ h^k) are those: h ~ 1 / r
    h = cost(1 / 3)[1]
    mids = t0 + np.cumsum(h) - 0.5 * h
    rr = np.array([propagation_weight(s, t0, end, tau) for s in mids])
    assert np.ptp(h * rr) / np.mean(h * rr) < 1e-2


@pytest.mark.parametrize("joint", [False, True], ids=["pivot", "spherical-joint"])
def test_accelerations_at_the_start_are_the_consistent_ones(joint):
    """accelerations_at (one saddle-point solve) at the initial state gives
    initial_dynamic_state's accelerations (with the spherical joint's constraint rows)."""
    deck, model, _, _ = _top_case(joint)
    system, st = _start(model)
    a = accelerations_at(system, st)
    assert np.allclose(a, st.acceleration, rtol=1e-12, atol=1e-12 * np.abs(a).max())


def _run(model, deck, rtol, **options):
    system, st = _start(model)
    ds = api.dynamic_settings(deck)
    s = AdaptiveSettings(end=T_TOP, integrator=ds.integrator, rtol=rtol, newton=ds.newton,
                         **options)
    records = []
    final = solve_dynamic_adaptive(system, st, s, lambda _s, _e, r: records.append(r))
    return final, records, s.rejected


@pytest.mark.parametrize("rtol", [1e-3, 1e-4])
@pytest.mark.parametrize("joint", [False, True], ids=["pivot", "spherical-joint"])
def test_jerk_start_sizes_the_first_step(rtol, joint):
    """start: jerk. The first step solves (T/h)^kappa C h^3 |j| = 0.5 with j from the
    accelerations at a Taylor-advanced state; the first position estimate of the run (step
    3, from the implicit steps' positions, independent of j) then measures E = 0.5 within
    10 % (measured 0.493-0.4998), and the second step is not grown on the acceleration
    estimate (which with the joint says 0.009)."""
    deck, model, _, _ = _top_case(joint)
    _, records, rejected = _run(model, deck, rtol, start="jerk")
    assert not rejected
    assert records[2].error == pytest.approx(0.5, rel=0.1)
    assert records[1].step_size <= records[0].step_size * (1 + 1e-12)


@pytest.mark.parametrize("rtol", [1e-3, 1e-4])
@pytest.mark.parametrize("joint", [False, True], ids=["pivot", "spherical-joint"])
def test_linear_propagation_beats_the_fixed_step(rtol, joint):
    """propagation: linear + start: jerk on the heavy tops (issue 5's acceptance): error
    within a factor 10 of rtol (measured: pivot 3.9, 4.4; joint 0.27, 0.30) and fewer
    attempts than the fixed step of equal error: a fixed run with as many steps as the
    adaptive run's attempts is less accurate (measured 32 / 95 attempts against 33 / 98
    fixed steps). Steps grow over the run as G^(-1/3), G = 1 + (T - t) / T: a late step /
    the first settled ones (steps 4-8) is the ratio of r(t) within 10 % (the PI control
    lags it: measured 1.12 against 1.21 at rtol 1e-3)."""
    deck, model, q_ref, x_ref = _top_case(joint)
    final, records, rejected = _run(model, deck, rtol, start="jerk", propagation="linear")
    err = _error(final, x_ref, q_ref, model.length_scale)
    assert rtol / 10 <= err <= 10 * rtol, err
    attempts = len(records) + len(rejected)
    system, st = _start(model)
    fixed = dataclasses.replace(api.dynamic_settings(deck), step=T_TOP / attempts, end=T_TOP)
    err_fixed = _error(solve_dynamic(system, st, fixed), x_ref, q_ref, model.length_scale)
    assert err < err_fixed, (err, err_fixed)
    steps = np.array([r.step_size for r in records])
    mids = np.array([r.time for r in records]) - 0.5 * steps
    w = [propagation_weight(s, 0.0, T_TOP, T_TOP) for s in mids]
    assert steps[-3] / np.mean(steps[3:8]) == pytest.approx(np.mean(w[3:8]) / w[-3], rel=0.1)


def test_deck_keys_reach_the_solver_and_bad_values_are_errors():
    s = api.dynamic_settings(api.loads_deck(_accuracy_deck(
        f"  integrator: {GA}\n  accuracy: {{rtol: 1e-4}}\n")))
    assert (s.propagation, s.start) == ("none", "guess")      # the defaults: unchanged
    for value, expected in (("linear", "linear"), ("0.02", 0.02), ("none", "none")):
        s = api.dynamic_settings(api.loads_deck(_accuracy_deck(
            f"  integrator: {GA}\n  accuracy: {{rtol: 1e-4, propagation: {value}, "
            "start: jerk}\n")))
        assert (s.propagation, s.start) == (expected, "jerk")
    for bad, key in (("propagation: always", "propagation"), ("propagation: -1", "propagation"),
                     ("propagation: 0", "propagation"), ("start: jerky", "start")):
        with pytest.raises(DeckError, match=key):
            api.loads_deck(_accuracy_deck(
                f"  integrator: {GA}\n  accuracy: {{rtol: 1e-4, {bad}}}\n"))
    with pytest.raises(OptionError, match="start"):
        deck, model, _, _ = _top_case(False)
        _run(model, deck, 1e-3, start="auto")


def test_steps_are_at_most_the_propagation_time():
    """A growth time tau is the motion's time scale: no step exceeds it (the pivot top at
    rtol 1e-3 takes steps of ~1.6e-3 s; with tau = 1e-3 s every step is <= 1e-3 s, and the
    run still ends at T). tau below min_step is an OptionError naming both."""
    deck, model, _, _ = _top_case(False)
    final, records, _ = _run(model, deck, 1e-3, propagation=1e-3)
    assert final.time == pytest.approx(T_TOP, abs=1e-14)
    assert max(r.step_size for r in records) <= 1e-3 * (1 + 1e-12)
    with pytest.raises(OptionError, match="min_step"):
        _run(model, deck, 1e-3, propagation=1e-6, min_step=1e-5)


@pytest.mark.slow
def test_spin_up_with_propagation_and_jerk_start():
    """The spin-up to t = 3 (a held structure: tau = horizon = 1 / omega_1 = 0.264 s) with
    propagation: linear and start: jerk, against the Richardson reference of
    tests/verification/test_adaptive.py: end error within a factor 10 of rtol (measured 0.28,
    3.0, 1.7 rtol), no step longer than tau, and at 1e-3 and 1e-5 fewer attempts than the
    fixed step of equal end error: a fixed run with as many steps is less accurate
    (measured 12 and 36 attempts against 13 and 47 fixed steps; at 1e-4, 13 against 12, it
    is not: benchmarks/README.md)."""
    from test_adaptive import _sampled, _spin_errors, _spin_run, _spin_up

    deck, model, ref = _spin_up()
    length = model.length_scale
    for rtol in (1e-3, 1e-4, 1e-5):
        samples, records, s = _spin_run(model, deck, rtol, propagation="linear",
                                        start="jerk")
        assert max(r.step_size for r in records) <= 0.2637 * 1.01
        end, _ = _spin_errors(samples, ref, length)
        assert rtol / 10 <= end <= 10 * rtol, (rtol, end)
        if rtol != 1e-4:
            n = len(records) + len(s.rejected)
            fixed_end, _ = _spin_errors(_sampled(model, deck, 3.0 / n, 3.0), ref, length)
            assert fixed_end > end, (rtol, n, fixed_end, end)


def test_rtol_for_a_global_error():
    """rtol' = rtol (target / G)^(k / 2), k = 3 - kappa: under the model G = c rtol^(2 / k)
    (steps ~ rtol^(1 / k), global error ~ h^2) the run at rtol' reaches the target."""
    from mecano_py.solvers.adaptive import rtol_for_global_error

    for kappa in (0.0, 0.9, 1.0):
        k = 3.0 - kappa
        c = 4.2

        def global_error(r, c=c, k=k):
            return c * r ** (2.0 / k)

        for rtol in (1e-3, 1e-6):
            again = rtol_for_global_error(rtol, global_error(rtol), accumulation=kappa)
            assert global_error(again) == pytest.approx(rtol, rel=1e-12)
            other = rtol_for_global_error(rtol, global_error(rtol), 3e-5, accumulation=kappa)
            assert global_error(other) == pytest.approx(3e-5, rel=1e-12)
    assert rtol_for_global_error(1e-3, 1e-3) == 1e-3
    with pytest.raises(ValueError):
        rtol_for_global_error(1e-3, 0.0)
