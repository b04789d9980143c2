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
fixed step of the same error. Measured (benchmarks/adaptive_steps.py, benchmarks/README.md;
attempts = accepted + rejected steps): heavy top 4.3-5.8 rtol, joint top 0.29-0.40 rtol over
rtol 1e-3 ... 1e-6 (global error ~ rtol^0.96), no rejection, attempts = the fixed step of
equal error (pivot) or 1-2 more (joint): their difficulty is uniform in time, so the
uniform step is what a controller can at best find; checked below to 5 %. Spin-up (its
horizon 1 / omega_1 = 0.26 s, a held structure: error_horizon): error / rtol at the end
0.50, 5.2, 1.6, 0.22, max over the accepted steps 0.88, 5.2, 5.3, 3.9; attempts 8, 16, 40,
118 against 9, 9, 49, 438 fixed steps of equal end error, 6, 9, 29, 107 of equal maximum
error (the early large steps' errors persist as a bending vibration: no local controller
beats uniform steps on this motion). The opt-in `propagation: linear, start: jerk` (steps
~ G^(-1/3) for a linear growth G of early errors, a jerk-sized first step) beats the fixed
step on both tops at every rtol: tests/unit/test_adaptive_propagation.py.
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


def _spin_run(model, deck, rtol, **keys):
    """The spin-up to t = 3 with error-controlled steps (AdaptiveSettings ``keys``): the
    sampled (t, x, R) of every accepted step, the step records and the settings."""
    system, st = _start(model)
    ds = api.dynamic_settings(deck)
    s = AdaptiveSettings(end=3.0, integrator=ds.integrator, rtol=rtol, newton=ds.newton,
                         **keys)
    samples = [(st.time, st.x.copy(), st.rotation_matrices())]
    records = []

    def keep(a, _b, r):
        samples.append((a.time, a.x.copy(), a.rotation_matrices()))
        records.append(r)

    solve_dynamic_adaptive(system, st, s, keep)
    return samples, records, s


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


def _top_case(joint):
    if joint:
        deck, model, q_ref, x_ref = _top_joint()
    else:
        deck, model, q_ref = _top()
        x_ref = model.x0
    return deck, model, q_ref, x_ref


@pytest.mark.parametrize("rtol", [1e-3, 1e-4, 1e-5,
                                  pytest.param(1e-6, marks=pytest.mark.slow)])
@pytest.mark.parametrize("joint", [False, True], ids=["pivot", "spherical-joint"])
def test_heavy_top_error_follows_tolerance(rtol, joint):
    """Global error within a factor 10 of rtol (measured: pivot 4.3, 4.7, 5.2, 5.8 rtol;
    joint 0.29, 0.32, 0.36, 0.40 rtol), with no rejection (the position estimate does not
    see the period-2 oscillation of the index-3 accelerations; the second step, sized from
    the acceleration estimate, is not allowed to grow). Steps: this top's difficulty is
    uniform in time (the estimate is constant to 2 digits once the controller has settled),
    so the best a controller can do is the uniform step of the same error; measured equal
    (pivot) or 1-2 more (joint, out of 33 ... 849). Checked: a fixed run with 95 % of the
    adaptive run's attempts is less accurate, i.e. the adaptive run costs at most 1 / 0.95
    times the fixed step of equal error."""
    deck, model, q_ref, x_ref = _top_case(joint)
    final, records, rejected = _adaptive(model, deck, rtol, T_TOP)
    assert final.time == pytest.approx(T_TOP, abs=1e-14)
    err = _error(final, x_ref, q_ref, model.length_scale)
    assert rtol / 10 <= err <= 10 * rtol, err
    assert all(r.error <= 1.2 for r in records)
    assert not rejected
    n = len(records) + len(rejected)
    fixed = _fixed(model, deck, T_TOP / int(0.95 * n), T_TOP)
    assert _error(fixed, x_ref, q_ref, model.length_scale) > err


@pytest.mark.parametrize("joint", [False, True], ids=["pivot", "spherical-joint"])
def test_heavy_top_tolerance_proportionality(joint):
    """err ~ rtol^p over two decades with p = 0.96 measured (both tops; 1 would be exact
    proportionality, 2 / (3 - kappa) = 0.95 is what a sum of local errors gives with
    kappa = 0.9): 0.9 <= p <= 1.05."""
    deck, model, q_ref, x_ref = _top_case(joint)
    errs = [_error(_adaptive(model, deck, rtol, T_TOP)[0], x_ref, q_ref, model.length_scale)
            for rtol in (1e-3, 1e-5)]
    p = np.log10(errs[0] / errs[1]) / 2
    assert 0.9 <= p <= 1.05, (errs, p)


def test_start_and_end_cost_at_most_two_steps():
    """The first step (a guess, 1e-2 sqrt(rtol) T: 5e-6 s here, 1 % of the step needed) is
    accepted and only measures the scale: the second is sized from its estimate (growth up
    to 100), and the second is not grown before the position estimate has measured one, so
    the controller reaches its settled step within 2-3 steps; the last steps are evened out
    (each at most 10 % longer than proposed), so none is short. Measured on the pivot top at
    rtol 1e-4: 95 accepted steps, T / (median step) = 94.4. Before: 98 (a ramp of factors
    2 from the second step, two half steps at the end of 0.6 of the settled one)."""
    deck, model, _ = _top()
    _, records, rejected = _adaptive(model, deck, 1e-4, T_TOP)
    h = np.array([r.step_size for r in records])
    settled = np.median(h)
    assert not rejected
    assert len(records) <= np.ceil(T_TOP / settled) + 2, (len(records), T_TOP / settled)
    assert h[-4:].min() >= 0.9 * settled and h[-4:].max() <= 1.1 * settled * 1.02, h[-4:]
    assert h[2:].min() >= 0.8 * settled, h[:6]


class _GridReference:
    """A reference known at fixed steps (t, x, R, v): cubic Hermite in between (positions
    with velocities; rotations in the Lie algebra, psi(0) = 0, psi(1) = log(R_k^T R_k+1),
    psi' = h Omega at both ends). On the spin-up's 0.01 grid it agrees with the same
    construction on a 5e-4 grid (Richardson of 5e-4 / 2.5e-4) to 4e-9 (of L, rad)."""

    def __init__(self, samples):
        self.ts = np.array([s[0] for s in samples])
        self.samples = samples

    def at(self, t):
        k = min(max(int(np.searchsorted(self.ts, t) - 1), 0), len(self.ts) - 2)
        (t0, x0, r0, v0), (t1, x1, r1, v1) = self.samples[k], self.samples[k + 1]
        h = t1 - t0
        s = (t - t0) / h
        h10, h01, h11 = s ** 3 - 2 * s ** 2 + s, -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
        x = (1 - h01) * x0 + h10 * h * v0[:, :3] + h01 * x1 + h11 * h * v1[:, :3]
        psi = h10 * h * v0[:, 3:] + h11 * h * v1[:, 3:] + h01 * so3.log(
            np.einsum("nji,njk->nik", r0, r1))
        return x, np.einsum("nij,njk->nik", r0, so3.exp(psi))


def _sampled(model, deck, h, end):
    """Fixed steps h: samples (t, x, R, v) at every step, the initial state included."""
    system, st = _start(model)
    s = dataclasses.replace(api.dynamic_settings(deck), step=h, end=end)
    out = [(st.time, st.x.copy(), st.rotation_matrices(), st.velocity.copy())]
    solve_dynamic(system, st, s, lambda a, _b, _r: out.append(
        (a.time, a.x.copy(), a.rotation_matrices(), a.velocity.copy())))
    return out


@functools.cache
def _spin_up():
    text = re.sub(r"end: 30\n", "end: 3\n", (INPUTS / "spin_up.yaml").read_text())
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    a, b = _sampled(model, deck, 0.01, 3.0), _sampled(model, deck, 0.005, 3.0)[::2]
    # Richardson (order 2) at every 0.01: x = (4 x_b - x_a) / 3, R = R_b exp(log(R_a^T R_b)
    # / 3); velocities of the finer run (they only shape the interpolation)
    ref = []
    for (t, xa, ra, _), (_, xb, rb, vb) in zip(a, b, strict=True):
        rel = so3.log(np.einsum("nji,njk->nik", ra, rb))
        ref.append((t, (4 * xb - xa) / 3, np.einsum("nij,njk->nik", rb, so3.exp(rel / 3)), vb))
    return deck, model, _GridReference(ref)


def _spin_errors(samples, ref, length):
    """(error at the end, max over the samples) of samples (t, x, R, ...)."""
    e = []
    for t, x, r, *_ in samples:
        xr, rr = ref.at(t)
        dx = np.linalg.norm(x - xr, axis=1).max() / length
        e.append(max(dx, np.linalg.norm(so3.log(np.einsum("nji,njk->nik", rr, r)),
                                        axis=1).max()))
    return e[-1], max(e)


def test_error_horizon_is_the_first_period_of_a_held_structure():
    """error_horizon: 1 / omega_min on the joints' tangent space. The spin-up's beam is
    clamped to a hub whose angle is imposed, so at rest it is a cantilever: omega_1 =
    1.8751^2 sqrt(EI / (rho A L^4)) = 3.798 rad/s (Euler-Bernoulli; 10 elements give 3.788,
    shear and rotary inertia change it by < 1e-3): horizon 0.263 s within 1 %. The tops
    turn freely (gravity makes K indefinite, with a zero about the vertical): the whole run."""
    from mecano_py.solvers.adaptive import error_horizon

    deck, model, _ = _spin_up()
    system, st = _start(model)
    omega1 = 1.8751 ** 2 * np.sqrt(1.4e4 / (1.2 * 10.0 ** 4))
    assert error_horizon(system, st, 3.0) == pytest.approx(1 / omega1, rel=0.01)
    assert error_horizon(system, st, 0.1) == 0.1
    for joint in (False, True):
        _, top, *_ = _top_case(joint)
        system, st = _start(top)
        assert error_horizon(system, st, T_TOP) == T_TOP


@pytest.mark.slow
def test_spin_up_error_follows_tolerance():
    """The flexible spin-up (inputs/spin_up.yaml, 10 elements, to t = 3; ~20 s), rtol 1e-3 ...
    1e-5, with the default horizon (1 / omega_1 = 0.264 s: a held structure). The global
    error at the end and its maximum over the accepted steps are within a factor 10 of rtol
    (measured end 0.50, 5.2, 1.6 rtol; max 0.88, 5.2, 5.3 rtol). Steps: fewer than the fixed
    step of equal error at the end at 1e-3 and 1e-5 (8 and 40 attempts; the fixed runs with
    as many steps are less accurate: they need 9 and 49), not at 1e-4 (16 against 9: at
    h ~ 0.3 the fixed step's error hardly grows with h); against the fixed step of equal
    *maximum* error the adaptive run costs 1.3-1.8 times more (its early steps are large and
    their errors persist as a vibration of the first bending mode): checked at 1e-5 that a
    fixed run with 1 / 1.5 of the attempts has a larger maximum (measured 1.38)."""
    deck, model, ref = _spin_up()
    length = model.length_scale
    maxima = []
    for rtol in (1e-3, 1e-4, 1e-5):
        samples, records, s = _spin_run(model, deck, rtol)
        assert all(r.error <= 1.2 for r in records)
        end, top = _spin_errors(samples, ref, length)
        assert rtol / 10 <= end <= 10 * rtol, (rtol, end)
        assert rtol / 10 <= top <= 10 * rtol, (rtol, top)
        maxima.append(top)
        n = len(records) + len(s.rejected)
        if rtol in (1e-3, 1e-5):
            fixed_end, _ = _spin_errors(_sampled(model, deck, 3.0 / n, 3.0), ref, length)
            assert fixed_end > end, (rtol, n, fixed_end, end)
        if rtol == 1e-5:
            _, fixed_max = _spin_errors(_sampled(model, deck, 3.0 / round(n / 1.5), 3.0),
                                        ref, length)
            assert fixed_max > top, (n, fixed_max, top)
    assert maxima[2] < maxima[1] < maxima[0]   # the error follows the tolerance down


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
        assert np.all(f["steps/error_estimate"][1:] <= 1.2)   # `accept`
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
    ("  integrator: " + GA + "\n  accuracy: {rtol: 1e-4, horizon: always}\n", "horizon"),
    ("  integrator: " + GA + "\n  accuracy: {rtol: 1e-4, horizon: -1}\n", "horizon"),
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
    assert (s.estimate, s.accumulation, s.horizon) == ("position", 0.9, "auto")
    for value, expected in (("run", "run"), ("0.5", 0.5)):
        s = api.dynamic_settings(api.loads_deck(_accuracy_deck(
            f"  integrator: {GA}\n  accuracy: {{rtol: 1e-4, horizon: {value}}}\n")))
        assert s.horizon == expected
    with pytest.raises(OptionError, match="horizon"):
        deck, model, _ = _top()
        system, st = _start(model)
        solve_dynamic_adaptive(system, st, AdaptiveSettings(
            end=T_TOP, integrator=api.dynamic_settings(deck).integrator, rtol=1e-3,
            horizon="often"))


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
