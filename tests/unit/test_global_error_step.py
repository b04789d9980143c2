"""The linearised time step that carries the global error estimate
(mecano_py/solvers/global_error.py) against a twin run started from a perturbed state: the
difference of the two runs is what the linearised step carries, to first order."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from mecano_py import api
from mecano_py import rotations as so3
from mecano_py.assembly import System
from mecano_py.solvers.dynamic import initial_dynamic_state, time_step
from mecano_py.solvers.global_error import GlobalErrorEstimate

ROOT = Path(__file__).resolve().parents[2]


def twin_runs(text: str, h: float, steps: int, dof: int, bump: float):
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    st, _ = initial_dynamic_state(system, system.initial_state())
    ds = api.dynamic_settings(deck)
    other = st.copy()
    dv = np.zeros(model.n_nodes * 6)
    dv[dof] = bump
    other.velocity = other.velocity + dv.reshape(-1, 6)
    est = GlobalErrorEstimate(system, ds.integrator, st, local_errors=False)
    est.xi[1] = dv.reshape(-1, 6)
    worst = 0.0
    for _ in range(steps):
        new, _, rep = time_step(system, st, h, ds.integrator, ds.newton, 1.0)
        new2, _, rep2 = time_step(system, other, h, ds.integrator, ds.newton, 1.0)
        assert rep.converged and rep2.converged
        est.advance(st, new)
        st, other = new, new2
        dx_est, dth_est = est.node_errors()
        dx = other.x - st.x
        dth = so3.log(np.einsum("nji,njk->nik", st.rotation_matrices(),
                                other.rotation_matrices()))
        scale = max(np.abs(dx).max(), np.abs(dth).max() * model.length_scale)
        diff = max(np.abs(dx_est - dx).max(), np.abs(dth_est - dth).max() * model.length_scale)
        worst = max(worst, diff / scale)
    return worst


@pytest.mark.parametrize("case", ["spin-up", "top"])
def test_linearised_step_follows_a_twin_run(case):
    """Spin-up (10 beam elements, driven hinge), 100 steps of 0.02 from a tip velocity
    1e-6 higher; the top on its spherical joint, 200 steps of 1e-3 from a spin 1e-6 rad/s
    higher (its frames turn by 0.15 rad a step: the transport of material rotation errors
    matters). Measured: the largest difference over the steps, relative to the runs'
    difference at that step, 2.9e-4 (spin-up) and 7.9e-8 (top: its second-order terms of
    a 1e-6 perturbation); allowed 3e-3 and 1e-5. Without the transport of rotation errors
    to the new frames the top's is 0.46, without T(psi)^-1 on the increment's change 0.29
    (both mutations run by hand)."""
    if case == "spin-up":
        text = (ROOT / "inputs" / "spin_up.yaml").read_text()
        text = re.sub(r"end: 30\n", "end: 2\n", text).replace("step: 0.01\n", "step: 0.02\n")
        worst = twin_runs(text, 0.02, 100, 6 * 1 + 1, 1e-6)
        assert worst < 3e-3, worst
    else:
        text = (ROOT / "inputs" / "heavy_top_joint.yaml").read_text()
        worst = twin_runs(text, 1e-3, 200, 4, 1e-6)
        assert worst < 1e-5, worst


def test_linearised_step_follows_a_twin_run_over_changing_steps():
    """Error-controlled steps change size, and the step rescales a_n first (a_n <- vdot_n +
    (h / h_prev)(a_n - vdot_n), solvers/adaptive.py); the carried error of a_n must be
    rescaled alike (``pseudo_ratio``). The top on its spherical joint, 120 steps cycling
    through 1e-3, 2e-3, 0.5e-3, both twins rescaled as the controller does: measured largest
    relative difference 7.8e-8 with the ratio (as at fixed steps), 4.6e-5 without it;
    allowed 1e-6, and without the ratio it must be off by more than 1e-5 (so the check can
    tell the two apart)."""
    from mecano_py.solvers.adaptive import _rescaled

    text = (ROOT / "inputs" / "heavy_top_joint.yaml").read_text()
    deck = api.loads_deck(text)
    model = api.build_model(deck)
    system = System(model)
    ds = api.dynamic_settings(deck)
    worst = {}
    for with_ratio in (True, False):
        st, _ = initial_dynamic_state(system, system.initial_state())
        other = st.copy()
        dv = np.zeros(model.n_nodes * 6)
        dv[4] = 1e-6
        other.velocity = other.velocity + dv.reshape(-1, 6)
        est = GlobalErrorEstimate(system, ds.integrator, st, local_errors=False)
        est.xi[1] = dv.reshape(-1, 6)
        h_prev, w = None, 0.0
        for k in range(120):
            h = (1e-3, 2e-3, 0.5e-3)[k % 3]
            ratio = 1.0 if h_prev is None else h / h_prev
            base, base2 = _rescaled(st, ratio), _rescaled(other, ratio)
            new, _, rep = time_step(system, base, h, ds.integrator, ds.newton, 1.0)
            new2, _, rep2 = time_step(system, base2, h, ds.integrator, ds.newton, 1.0)
            assert rep.converged and rep2.converged
            est.advance(st, new, ratio if with_ratio else 1.0)
            st, other, h_prev = new, new2, h
            dx_est, dth_est = est.node_errors()
            dx = other.x - st.x
            dth = so3.log(np.einsum("nji,njk->nik", st.rotation_matrices(),
                                    other.rotation_matrices()))
            lc = model.length_scale
            scale = max(np.abs(dx).max(), np.abs(dth).max() * lc)
            w = max(w, max(np.abs(dx_est - dx).max(), np.abs(dth_est - dth).max() * lc) / scale)
        worst[with_ratio] = w
    print(f"with the ratio {worst[True]:.2e}, without {worst[False]:.2e}")
    assert worst[True] < 1e-6 and worst[False] > 1e-5, worst


def test_linearised_step_follows_a_twin_run_through_unstable_spins():
    """inputs/spinning_body.yaml (a free body spinning about its intermediate axis: between
    its flips a perturbation grows as exp(5.77 t)), 2500 steps of 2e-3 (to t = 5, past two
    flips) from a spin 1e-6 rad/s higher about body axis 1. Measured: 1.9e-4 of the runs'
    difference at most (2.8e-4 to t = 8). With the step's last Newton factorisation instead
    of the converged state's iteration matrix (steps there converge in one iteration: the
    predictor's matrix) the same check gave 5.7 (75 to t = 8); refined once (two more
    residuals) it gave 1.9e-4 too, but cost as much as the converged state's own matrix
    (benchmarks/global_error_cost.py): the linearised step uses the latter. Allowed 1e-2."""
    text = (ROOT / "inputs" / "spinning_body.yaml").read_text().replace("step: 0.004",
                                                                        "step: 0.002")
    worst = twin_runs(text, 2e-3, 2500, 3, 1e-6)
    print(f"spinning body: largest difference {worst:.2e} of the runs' difference")
    assert worst < 1e-2, worst
