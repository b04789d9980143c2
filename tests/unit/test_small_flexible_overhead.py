"""The per-step savings for small flexible mechanisms give the bits of the paths they skip.

- newton_solve evaluates the trial state of the iteration expected to converge without its
  tangent, and makes the tangent only when the tests without a round-off floor do not pass
  (solvers/newton.py, ``_converges_without_floor``). Forcing the tangent at every trial (the
  behaviour before) must give the same run to the last bit: every step's time, iterations,
  residual ratios, and the final positions, rotations, velocities and multipliers.
- the inertia of several nodes keeps hat(s) and the constant blocks of its mass matrix
  (elements/inertia.py, ``_constants``): checked against those blocks written out.
- a piecewise function at one time takes its piece on that time, no masks: checked bit for
  bit against the same function on an array of times (the mask path).
"""

from __future__ import annotations

import numpy as np
import pytest

from mecano_py import api
from mecano_py.elements import inertia
from mecano_py.elements.inertia import NodalInertia
from mecano_py.functions import PiecewiseFunction, parse_function
from mecano_py.rotations import exp as so3_exp
from mecano_py.rotations import hat
from mecano_py.solvers import newton

RNG = np.random.default_rng(20261213)

# a flexible pendulum: 6 beam elements on a free hinge under gravity (2 iterations per step;
# the trial of the second converges on the ratio test, so the tangent is skipped there)
PENDULUM = """
mecano: 1
sections:
  beam:
    stiffness: {EA: 1.0e6, GA2: 4.0e5, GA3: 4.0e5, GJ: 200, EI2: 300, EI3: 300}
    inertia: {mass: 2.0, J2: 1.0e-3, J3: 1.0e-3}
nodes:
  hub: [0, 0, 0]
  tip: [2, 0, 0]
beams:
  arm: {section: beam, from: hub, to: tip, elements: 6, orientation: [0, 0, 1]}
joints:
  hub: {type: hinge, nodes: [ground, hub], axis: [0, 0, 1]}
loads:
  - {gravity: [0, -9.81, 0]}
analysis:
  type: dynamic
  end: 0.05
  step: 0.001
"""


def _run(monkeypatch, force_tangent: bool):
    deck = api.loads_deck(PENDULUM)
    model = api.build_model(deck)
    calls = {"lazy": 0}
    real = newton._converges_without_floor

    def spy(*args, **kwargs):
        done = False if force_tangent else real(*args, **kwargs)
        calls["lazy"] += done      # trials whose tangent was skipped
        return done

    monkeypatch.setattr(newton, "_converges_without_floor", spy)
    result = api.solve(model, deck)
    assert result.ok
    return result, calls["lazy"]


def test_skipped_trial_tangent_gives_the_same_bits(monkeypatch):
    lazy, n_lazy = _run(monkeypatch, False)
    full, _ = _run(monkeypatch, True)
    assert n_lazy > 0          # some tangent was skipped (else the test proves nothing)
    assert lazy.iterations == full.iterations
    assert [(r.time, r.iterations, r.residual, r.residuals) for r in lazy.records] == \
        [(r.time, r.iterations, r.residual, r.residuals) for r in full.records]
    a, b = lazy.state, full.state
    for name in ("x", "q", "velocity", "acceleration", "multipliers", "joint_angle"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name


@pytest.mark.parametrize("k", [5, inertia.KEPT_CONSTANTS_NODES + 1])   # kept / made anew
def test_inertia_constants_are_the_written_out_blocks(k):
    m = RNG.uniform(0.1, 5.0, k)
    s = RNG.normal(size=(k, 3))
    a = RNG.normal(size=(k, 3, 3))
    j = a @ np.swapaxes(a, 1, 2) + np.eye(3)
    ni = NodalInertia(np.arange(k), m, s, j)
    r = so3_exp(RNG.normal(size=(k, 3)))
    res = inertia._all_nodes(ni, r, *(RNG.normal(size=(k, 3)) for _ in range(3)), True)
    again = inertia._all_nodes(ni, r, *(RNG.normal(size=(k, 3)) for _ in range(3)), True)
    hs = hat(s)
    for out in (res, again):   # made once, then kept: the same blocks both times
        assert out.mass[:, :3, :3].tobytes() == (m[:, None, None] * np.eye(3)).tobytes()
        assert out.mass[:, 3:, 3:].tobytes() == j.tobytes()
        assert out.mass[:, :3, 3:].tobytes() == (-r @ hs).tobytes()
        assert out.mass[:, 3:, :3].tobytes() == (hs @ np.swapaxes(r, 1, 2)).tobytes()
    # a changed array (a new model's) is seen: the kept blocks are made again
    ni2 = NodalInertia(ni.node, 2.0 * m, s, j)
    out = inertia._all_nodes(ni2, r, *(RNG.normal(size=(k, 3)) for _ in range(3)), True)
    assert np.array_equal(out.mass[:, 0, 0], 2.0 * m)


@pytest.mark.parametrize("what", ["value", "rate", "acceleration"])
def test_piecewise_at_one_time_is_the_mask_path(what):
    spec = {"piecewise": [
        {"until": 1.5, "expression": "w/T * (t^2/2 + (T/(2*pi))^2 * (cos(2*pi*t/T) - 1))"},
        {"until": 3.0, "ramp": {"start": 1.5, "end": 3.0, "from": 0.2, "to": 1.0}},
        {"expression": "w * (t - T/2) + sin(t)"}], "constants": {"w": 4, "T": 1.5}}
    f = parse_function(spec, name="drive")
    assert isinstance(f, PiecewiseFunction)
    times = np.concatenate([RNG.uniform(-1.0, 5.0, 300), [0.0, 1.5, 3.0]])
    many = getattr(f, what)(times)                    # the mask path, all pieces at once
    one = np.array([getattr(f, what)(float(t)) for t in times])
    assert one.tobytes() == many.tobytes()


@pytest.mark.parametrize("ground", [None, 0, 1, "some"])
def test_joint_kernels_sharing_and_skipped_zeroing_keep_the_bits(ground):
    """The angle's row and Hessian share the dots' gradients through ``angle_terms``; the
    analytic Hessians do not zero again the blocks of an end that is the ground at every
    joint (left at their zeros): both against the kernels without either, bit for bit."""
    from mecano_py.constraints import joints as jk

    rng = np.random.default_rng(7)
    k = 8
    nodes = np.stack([np.arange(k) % 3, (np.arange(k) + 1) % 3], axis=1)
    if ground == "some":
        nodes[::3, 0] = jk.GROUND
        nodes[1::3, 1] = jk.GROUND
    elif ground is not None:
        nodes[:, ground] = jk.GROUND
    g = jk.JointGroup(nodes=nodes, frame_a=so3_exp(rng.normal(size=(k, 3))),
                      frame_b=so3_exp(rng.normal(size=(k, 3))),
                      offset_a=rng.normal(size=(k, 3)), offset_b=rng.normal(size=(k, 3)),
                      lock_u=rng.random((k, 3)) < 0.7,
                      rot_mode=np.array([jk.FREE, jk.AXIS, jk.ALL, jk.CROSS] * 2))
    x, rot = 2.0 * rng.normal(size=(3, 3)), so3_exp(rng.normal(size=(3, 3)))
    lam, mu = rng.normal(size=(k, 6)) * g.active, rng.normal(size=k)
    ends = jk._ends(g, x, rot)
    terms = jk.angle_terms(g, ends)
    row = jk.hinge_angle_row(g, x, rot, ends, terms)    # makes the gradients, kept on terms
    assert terms.grads is not None
    hess = jk.angle_hessian(g, x, rot, mu, ends, terms)  # takes them from there
    assert row.tobytes() == jk.hinge_angle_row(g, x, rot, ends).tobytes()
    assert hess.tobytes() == jk.angle_hessian(g, x, rot, mu, ends).tobytes()
    for h in (hess, jk.joint_hessian(g, x, rot, lam, ends)):
        assert h.tobytes() == jk._without_ground(g, h.copy()).tobytes()


@pytest.mark.parametrize("text", [
    "w/T * (t^2/2 + (T/(2*pi))^2 * (cos(2*pi*t/T) - 1))",
    "max(0, min(1, t - 0.5)) * sin(w*t)^2 - abs(t - T) / (1 + t^2)",
    "sqrt(abs(t)) * exp(-t/T) + log(1 + t^2) - tan(t/10)",
    "-t^3 + 2", "t", "3.5", "-(w)"])
def test_expression_program_is_the_tree_walk(text):
    """``functions.evaluate`` runs a post-order program of the AST: the same ufunc calls as
    the tree walk it replaced (``_evaluate_tree``), so the same bits, for the expression and
    its two derivatives (shared subtrees), on times of every sign, NaN and infinities."""
    from mecano_py import functions as fn

    f = fn.ExpressionFunction(text, {"w": 4.0, "T": 1.5})
    times = np.concatenate([RNG.uniform(-5.0, 5.0, 200), [0.0, -0.0, np.nan, np.inf, -np.inf]])
    for tree in (f.ast, f.d1, f.d2):
        for t in (times, times[3], np.float64(times[7])):
            fast = np.asarray(fn.evaluate(tree, t))
            ref = np.asarray(fn._evaluate_tree(tree, t))
            assert fast.shape == ref.shape and fast.dtype == ref.dtype
            assert fast.tobytes() == ref.tobytes()
