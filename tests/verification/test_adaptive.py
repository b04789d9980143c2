"""Error-controlled time steps (mecano_py/solvers/adaptive.py) and Jacobian reuse (newton.py).

References are independent of the code under test: the heavy top (node at the pivot,
inputs/heavy_top.yaml with generalized-alpha) and the same top with its node at the centre
of mass and a spherical joint (inputs/heavy_top_joint.yaml: node rotation R, position R c)
against the DOP853 solution of Euler's equations of tests/verification/test_heavy_top.py
(rtol = atol = 1e-12); the spin-up (inputs/spin_up.yaml, to t = 3) against the Richardson
extrapolation of fixed steps 0.01 and 0.005 (order 2; its own error 2.4e-10 L against
fixed steps 5e-4 / 2.5e-4, benchmarks/adaptive_steps.py: < 1e-4 of the tolerances checked).
Global error = the norm the controller uses: max over nodes of |dx| / L and |dtheta|
(rad), at the end.

Acceptance (issue 5): global error within a factor 10 of rtol, with fewer steps than the
fixed step of the same error. Reached (default estimate "position", kappa 0.9): heavy top
3.8-5.8 rtol and joint top 0.26-0.40 rtol over rtol 1e-3 ... 1e-6, with the step count of
the uniform step of equal error (their difficulty is uniform in time: nothing to gain);
spin-up 0.39, 0.16, 0.04, 0.14 rtol, i.e. NOT within 10 at rtol 1e-5 (too accurate: the
oscillating error nearly cancels at t = 3; to t = 2.5 and 3.5: 0.15-0.53 rtol), with
fewer steps than the fixed step of equal error from rtol 1e-4 on (40 + 2 rejected against
~50 at 1e-4, 114 + 1 against ~310 at 1e-5) but more at 1e-3 (16 + 2 against ~10).
"""

from __future__ import annotations

import dataclasses
import functools
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py import rotations as so3
from mecano_py.assembly import System
from mecano_py.errors import ConvergenceError, DeckError, OptionError
from mecano_py.solvers import newton as nw
from mecano_py.solvers.adaptive import (
    AdaptiveSettings,
    accumulation_exponent,
    error_coefficient,
    position_error,
    scheme_order,
    solve_dynamic_adaptive,
)
from mecano_py.solvers.dynamic import (
    IntegratorParams,
    initial_dynamic_state,
    solve_dynamic,
    time_step,
)
from mecano_py.solvers.static import solve_static
from mecano_py.state import initial_state

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_heavy_top import J_P, MASS, OMEGA0, C, G, deck_text, euler_reference  # noqa: E402

INPUTS = Path(__file__).resolve().parents[2] / "inputs"
GA = "{scheme: generalized-alpha, rho_inf: 0.9}"
T_TOP = 0.05


def _start(model):
    system = System(model)
    st = system.initial_state()
    st, _ = initial_dynamic_state(system, st)
    return system, st


def _adaptive(model, deck, rtol, end):
    system, st = _start(model)
    ds = api.dynamic_settings(deck)
    s = AdaptiveSettings(end=end, integrator=ds.integrator, rtol=rtol, newton=ds.newton)
    records = []
    final = solve_dynamic_adaptive(system, st, s, lambda _s, _e, r: records.append(r))
    return final, records, s.rejected


def _fixed(model, deck, h, end):
    system, st = _start(model)
    s = dataclasses.replace(api.dynamic_settings(deck), step=h, end=end)
    return solve_dynamic(system, st, s)


def _error(state, x_ref, r_ref, length):
    """max over nodes of |x - x_ref| / L and |log(R_ref^T R)| (rad)."""
    dx = np.linalg.norm(state.x - x_ref, axis=1).max() / length
    rel = np.einsum("nji,njk->nik", r_ref, state.rotation_matrices())
    return max(dx, np.linalg.norm(so3.log(rel), axis=1).max())


@functools.cache
def _top():
    deck = api.loads_deck(deck_text(GA, 0.0005, T_TOP))
    rot, _ = euler_reference(J_P, MASS * C, G, OMEGA0, [0.0, T_TOP])
    return deck, api.build_model(deck), rot[-1:]


def test_error_coefficient_and_order():
    # Newmark (beta 1/4): the Zienkiewicz-Xie constant beta - 1/6 = 1/12; generalized-alpha
    # rho 1 is the same scheme; damped Newmark (gamma > 1/2) is first order
    nm = IntegratorParams(0.0, 0.0, 0.25, 0.5)
    assert error_coefficient(nm) == pytest.approx(1 / 12, rel=1e-14)
    ga1 = IntegratorParams(0.5, 0.5, 0.25, 0.5)
    assert error_coefficient(ga1) == pytest.approx(1 / 12, rel=1e-14)
    assert scheme_order(nm) == 2 and scheme_order(ga1) == 2
    assert scheme_order(IntegratorParams(0.0, 0.0, 0.275625, 0.55)) == 1


def test_variable_steps_stay_second_order():
    """A fixed random step sequence (ratios 0.5 ... 2), scaled by 1 and 1/2: the global error
    at T of the top falls by 4 (order 2 within 0.15), with a_n rescaled at each change."""
    deck, model, q_ref = _top()
    p = api.dynamic_settings(deck).integrator
    newton = api.dynamic_settings(deck).newton
    rng = np.random.default_rng(5)
    shape = np.exp(rng.uniform(np.log(0.5), np.log(2.0), 40))
    from mecano_py.solvers.adaptive import _rescaled

    errors = []
    for scale in (1.0, 0.5):
        steps = np.repeat(shape, round(1 / scale))
        steps *= T_TOP / steps.sum()
        system, st = _start(model)
        prev = None
        for h in steps:
            base = st if prev is None else _rescaled(st, h / prev)
            st, _, rep = time_step(system, base, h, p, newton)
            assert rep.converged
            prev = h
        errors.append(_error(st, st.x, q_ref, model.length_scale))
    order = np.log2(errors[0] / errors[1])
    assert abs(order - 2.0) < 0.15, (errors, order)


def test_position_estimate_is_exact_on_a_cubic():
    """On q(t) = a + b t + c t^2 + k t^3 (per dof) the third divided difference over three
    uneven steps gives e = C h^3 d3q/dt3 = 6 C k h^3 exactly (to rounding), in the weighted norm
    (one node: translation k_x, rotation k_theta, weights 1 / w)."""
    p = IntegratorParams(0.4, 0.45, 0.3025, 0.55)
    k = np.array([0.3, -1.2, 0.5, 2.0, 0.1, -0.7])
    times = np.array([0.0, 0.013, 0.031, 0.038])
    q = np.outer(1.0 + 0.5 * times - 2.0 * times ** 2, np.ones(6)) + np.outer(times ** 3, k)
    d, h = np.diff(q, axis=0), np.diff(times)
    inv_w = np.array([10.0, 10.0, 10.0, 20.0, 20.0, 20.0])
    got = position_error(d[2], h[2], ((d[0], h[0]), (d[1], h[1])), p, inv_w, 1,
                         np.arange(6))
    e = 6.0 * error_coefficient(p) * h[2] ** 3 * k * inv_w
    assert got == pytest.approx(max(np.linalg.norm(e[:3]), np.linalg.norm(e[3:])),
                                rel=1e-8)


def test_accumulation_exponent():
    assert accumulation_exponent("unit-step") == 1.0
    assert accumulation_exponent("step") == 0.0
    assert accumulation_exponent(0.9) == 0.9
    for bad in (1.5, -0.1, "often"):
        with pytest.raises(OptionError, match="accumulation"):
            accumulation_exponent(bad)


def _top_joint():
    deck = api.load_deck(INPUTS / "heavy_top_joint.yaml")
    rot, _ = euler_reference(J_P, MASS * C, G, OMEGA0, [0.0, T_TOP])
    return deck, api.build_model(deck), rot[-1:], rot[-1] @ C


@pytest.mark.parametrize("rtol", [1e-3, 1e-4, 1e-5])
@pytest.mark.parametrize("joint", [False, True], ids=["pivot", "spherical-joint"])
def test_heavy_top_error_follows_tolerance(rtol, joint):
    """Global error within a factor 10 of rtol (measured, kappa 0.9: pivot 3.8, 4.5, 5.2 rtol;
    joint 0.26, 0.31, 0.36 rtol; no rejection: the position estimate does not see the
    period-2 oscillation of the index-3 accelerations that made the acceleration estimate
    reject 20-30 % of the attempts). Step count: this top's difficulty is uniform in time,
    so the best a controller can do is the uniform step of the same error (measured: within
    1-2 steps of it). Checked: a fixed run with 0.85 times as many steps as the adaptive
    run's attempts is less accurate, i.e. the adaptive run costs at most 1/0.85 = 1.18 times
    the fixed step of equal error."""
    if joint:
        deck, model, q_ref, x_ref = _top_joint()
    else:
        deck, model, q_ref = _top()
        x_ref = model.x0
    final, records, rejected = _adaptive(model, deck, rtol, T_TOP)
    assert final.time == pytest.approx(T_TOP, abs=1e-14)
    err = _error(final, x_ref, q_ref, model.length_scale)
    assert rtol / 10 <= err <= 10 * rtol, err
    assert all(r.error <= 1.0 for r in records)
    assert len(rejected) <= 1
    n = len(records) + len(rejected)
    fixed = _fixed(model, deck, T_TOP / round(0.85 * n), T_TOP)
    assert _error(fixed, x_ref, q_ref, model.length_scale) > err


@functools.cache
def _spin_up():
    text = re.sub(r"end: 30\n", "end: 3\n", (INPUTS / "spin_up.yaml").read_text())
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    a, b = _fixed(model, deck, 0.01, 3.0), _fixed(model, deck, 0.005, 3.0)
    # Richardson (order 2): x = (4 x_b - x_a) / 3, R = R_b exp(log(R_a^T R_b) / 3)
    rel = so3.log(np.einsum("nji,njk->nik", a.rotation_matrices(), b.rotation_matrices()))
    r_ref = np.einsum("nij,njk->nik", b.rotation_matrices(), so3.exp(rel / 3))
    return deck, model, (4 * b.x - a.x) / 3, r_ref


@pytest.mark.slow
def test_spin_up_error_follows_tolerance():
    """The flexible spin-up (inputs/spin_up.yaml, 10 elements, to t = 3; ~10 s). rtol 1e-3,
    1e-4: global error within a factor 10 of rtol (measured 0.39, 0.16 rtol). rtol 1e-4 and
    1e-5: fewer steps than the fixed step of the same error -- a fixed run with as many
    steps as the adaptive run's attempts is less accurate (measured 0.21 against 0.16 rtol
    at 1e-4; 0.30 against 0.04 rtol at 1e-5, where the fixed step of equal error needs
    ~310 steps against 115 attempts). Not reached: the factor 10 at 1e-5 (0.04 rtol, only
    the upper bound is checked) and fewer steps at 1e-3 (18 attempts against ~10)."""
    deck, model, x_ref, r_ref = _spin_up()
    length = model.length_scale
    errors = []
    for rtol in (1e-3, 1e-4, 1e-5):
        final, records, rejected = _adaptive(model, deck, rtol, 3.0)
        assert all(r.error <= 1.0 for r in records)
        err = _error(final, x_ref, r_ref, length)
        assert err <= 10 * rtol, (rtol, err)
        if rtol >= 1e-4:
            assert rtol / 10 <= err, (rtol, err)
        if rtol <= 1e-4:
            n = len(records) + len(rejected)
            fixed = _fixed(model, deck, 3.0 / n, 3.0)
            assert _error(fixed, x_ref, r_ref, length) > err, (rtol, n)
        errors.append(err)
    assert errors[2] < errors[1] < errors[0]   # the error follows the tolerance down


def test_min_step_stops_with_a_clear_message():
    deck, model, _ = _top()
    system, st = _start(model)
    ds = api.dynamic_settings(deck)
    s = AdaptiveSettings(end=T_TOP, integrator=ds.integrator, rtol=1e-9, newton=ds.newton,
                         min_step=1e-4, initial_step=1e-3)
    with pytest.raises(ConvergenceError, match="below min_step"):
        solve_dynamic_adaptive(system, st, s)


def _accuracy_deck(analysis: str, step: float = 0.001) -> str:
    text = deck_text(GA, step, T_TOP)
    return text.replace("  integrator: " + GA + "\n", analysis)


def test_deck_run_stores_steps_and_estimates(tmp_path):
    import h5py

    text = _accuracy_deck(f"  integrator: {GA}\n  accuracy: {{rtol: 1e-4, max_step: 0.002}}\n",
                          step=1e-5)
    deck = api.loads_deck(text)
    assert deck.analysis.accuracy.rtol == 1e-4
    out = tmp_path / "top.h5"
    result = api.solve(api.build_model(deck), deck, output=out)
    assert result.ok, result.message
    with h5py.File(out) as f:
        h = f["steps/step_size"][1:]
        assert f["steps/time"][-1] == pytest.approx(T_TOP)
        assert h[0] == pytest.approx(1e-5)             # `step` is the first step (accepted)
        assert h.max() <= 0.002 * (1 + 1e-12)
        assert np.all(f["steps/error_estimate"][1:] <= 1.0)
        assert f["steps/factorizations"][1:].min() >= 1
        assert "steps/rejected" in f


@pytest.mark.parametrize("analysis, message", [
    ("  integrator: {scheme: damped-newmark, alpha: 0.05}\n  accuracy: {rtol: 1e-4}\n",
     "second-order"),
    ("  integrator: " + GA + "\n  accuracy: {atol: 1e-4}\n", "missing `rtol`"),
    ("  integrator: " + GA + "\n  accuracy: {rtol: 1e-4, min_step: 1, max_step: 0.1}\n",
     "min_step"),
    ("  integrator: " + GA + "\n  line_search: false\n  newton: {line_search: true}\n",
     "both"),
    ("  integrator: " + GA + "\n  newton: {jacobian: sometimes}\n", "jacobian"),
    ("  integrator: " + GA + "\n  accuracy: {rtol: 1e-4, accumulation: 2}\n", "accumulation"),
    ("  integrator: " + GA + "\n  accuracy: {rtol: 1e-4, estimate: jerk}\n", "estimate"),
])
def test_deck_errors(analysis, message):
    with pytest.raises(DeckError, match=message):
        api.loads_deck(_accuracy_deck(analysis))


def test_deck_accuracy_estimate_keys_reach_the_solver():
    text = _accuracy_deck(f"  integrator: {GA}\n  accuracy: {{rtol: 1e-4, estimate: "
                          "acceleration, accumulation: 1}\n")
    s = api.dynamic_settings(api.loads_deck(text))
    assert (s.estimate, s.accumulation) == ("acceleration", 1.0)
    s = api.dynamic_settings(api.loads_deck(_accuracy_deck(
        f"  integrator: {GA}\n  accuracy: {{rtol: 1e-4}}\n")))
    assert (s.estimate, s.accumulation) == ("position", 0.9)


def test_static_deck_rejects_accuracy():
    text = (INPUTS / "bend45.yaml").read_text()
    text = text.replace("analysis:\n", "analysis:\n  accuracy: {rtol: 1e-4}\n", 1)
    with pytest.raises(DeckError, match="only for dynamic"):
        api.loads_deck(text)


# --- Jacobian reuse --------------------------------------------------------------------------

def _static(path, jacobian):
    deck = api.load_deck(path)
    model = api.build_model(deck)
    system = System(model)
    s = api.static_settings(deck)
    s = dataclasses.replace(s, newton=dataclasses.replace(s.newton, jacobian=jacobian))
    final, _ = solve_static(system, initial_state(model), s)
    return final, nw.factorization_count(system), model


def _dynamic(model, deck, jacobian, end):
    system, st = _start(model)
    s = api.dynamic_settings(deck)
    s = dataclasses.replace(s, end=end,
                            newton=dataclasses.replace(s.newton, jacobian=jacobian))
    return solve_dynamic(system, st, s), nw.factorization_count(system)


@pytest.mark.parametrize("path", ["bend45.yaml", "four_bar.yaml"])
def test_reuse_static_same_solution_fewer_factorizations(path):
    full, n_full, model = _static(INPUTS / path, "full")
    reuse, n_reuse, _ = _static(INPUTS / path, "reuse")
    # both stop at a scaled residual <= 1e-8: positions agree far below 1e-6 L
    assert np.abs(full.x - reuse.x).max() <= 1e-6 * model.length_scale
    assert n_reuse < n_full


@pytest.mark.parametrize("path", ["heavy_top_joint.yaml", "heavy_top.yaml"])
def test_reuse_dynamics_same_solution_fewer_factorizations(path):
    deck = api.load_deck(INPUTS / path)
    model = api.build_model(deck)
    end = 0.05 if path == "heavy_top_joint.yaml" else 0.5
    full, n_full = _dynamic(model, deck, "full", end)
    reuse, n_reuse = _dynamic(model, deck, "reuse", end)
    assert np.abs(full.x - reuse.x).max() <= 1e-6 * model.length_scale
    assert n_reuse < n_full


def test_deck_newton_keys_reach_the_solver():
    text = _accuracy_deck(f"  integrator: {GA}\n  newton: {{jacobian: reuse, contraction: 0.3,"
                          " max_iterations: 12}\n")
    s = api.dynamic_settings(api.loads_deck(text))
    assert (s.newton.jacobian, s.newton.contraction, s.newton.max_iterations) == (
        "reuse", 0.3, 12)
    text = (INPUTS / "bend45.yaml").read_text().replace(
        "analysis:\n", "analysis:\n  jacobian: reuse\n", 1)
    assert api.static_settings(api.loads_deck(text)).newton.jacobian == "reuse"


def test_rejected_steps_are_logged_and_counted(caplog):
    """A first step 100x too large for the tolerance is rejected, logged and counted."""
    deck, model, _ = _top()
    system, st = _start(model)
    ds = api.dynamic_settings(deck)
    s = AdaptiveSettings(end=T_TOP, integrator=ds.integrator, rtol=1e-4, newton=ds.newton,
                         initial_step=0.01)
    records = []
    with caplog.at_level("INFO", logger="mecano_py.solvers.adaptive"):
        solve_dynamic_adaptive(system, st, s, lambda _a, _b, r: records.append(r))
    assert records[0].rejected >= 1
    assert sum(r.rejected for r in records) == sum(1 for x in s.rejected if x[3] == "error")
    assert "rejected (error" in caplog.text
