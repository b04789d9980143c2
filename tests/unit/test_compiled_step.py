"""The compiled (numba) time step of small rigid-body models (mecano_py/solvers/compiled.py)
against the interpreted path, its own tangent, an independent reference, and its fallbacks.

numba compiles the kernels once per checkout (~50 s on the shared machine; the machine code
is cached next to the module, so later processes load it in ~0.3 s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from mecano_py import api  # noqa: E402
from mecano_py.assembly import System  # noqa: E402
from mecano_py.errors import OptionError  # noqa: E402
from mecano_py.recording import StepRecorder  # noqa: E402
from mecano_py.rotations import quat_to_matrix  # noqa: E402
from mecano_py.solvers import compiled  # noqa: E402
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic  # noqa: E402
from mecano_py.solvers.static import StepRecord  # noqa: E402

INPUTS = Path(__file__).resolve().parents[2] / "inputs"
SCHEMES = {"ga0.9": "generalized-alpha, rho_inf: 0.9", "ga0.5": "generalized-alpha, rho_inf: 0.5",
           "newmark": "newmark"}


def _deck(name: str, scheme: str, rotations: str, h: float, steps: int, kernel: str,
          **newton):
    extra = "".join(f", {k}: {v}" for k, v in newton.items())
    analysis = (f"{{type: dynamic, end: {steps * h!r}, step: {h!r}{extra}, integrator: "
                f"{{scheme: {SCHEMES[scheme]}, rotations: {rotations}, kernel: {kernel}}}}}")
    return api.loads_deck((INPUTS / name).read_text(), overrides={"analysis": analysis})


def _run(deck):
    """(final state, per-step recorder rows, records) of solve_dynamic on ``deck``."""
    model = api.build_model(deck)
    system = System(model)
    state, ev0 = initial_dynamic_state(system, system.initial_state())
    recorder = StepRecorder(model, dynamic=True)
    rows, records = [], []

    def on_step(st, ev, record):
        rows.append(recorder.row(st, ev, record))
        records.append(record)

    recorder.row(state, ev0, StepRecord(0, state.time, 0.0, 0, 0.0, 0.0, True, 0))
    end = solve_dynamic(system, state, api.dynamic_settings(deck), on_step)
    return end, rows, records


# Tolerances: the two paths do the same operations in another order (sums, and our LU
# instead of LAPACK's), so each step differs by a few eps; the increment's round-off is
# amplified by 1/(beta h^2) ~ 4e6 in the accelerations (and the multipliers, which balance
# them), and the errors of successive steps add up over the run. Measured over 300 steps:
# positions and rotations 1e-15 .. 1e-13, velocities <= 2e-12, accelerations and
# multipliers <= 3e-10 relative; the bounds below are 10-100 times that. Undamped Newmark
# on the joint top leaves the constraint modes undamped: there a 1e-15 relative change of
# the initial velocity moves the interpreted path's own multipliers by 3e-8 relative after
# 300 steps (accelerations 2e-9), so its bound on those is 1e-6.
@pytest.mark.parametrize("name", ["heavy_top.yaml", "heavy_top_joint.yaml"])
@pytest.mark.parametrize("rotations", ["material", "spatial"])
@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_compiled_step_equals_the_interpreted_one(name, rotations, scheme):
    steps = 300
    out = {}
    for kernel in ("interpreted", "compiled"):
        out[kernel] = _run(_deck(name, scheme, rotations, 1e-3, steps, kernel))
    (si, ri, ki), (sc, rc, kc) = out["interpreted"], out["compiled"]
    assert len(ki) == len(kc) == steps
    assert [r.iterations for r in ki] == [r.iterations for r in kc]
    assert [r.attempt_iterations for r in ki] == [r.attempt_iterations for r in kc]
    for a, b in zip(ki, kc, strict=True):
        assert a.time == b.time and a.step_size == b.step_size and a.cuts == b.cuts == 0
        # Newton's scaled residuals: equal down to their round-off floor (~1e-12 here)
        np.testing.assert_allclose(b.residuals, a.residuals, rtol=1e-3, atol=1e-10)

    def close(a, b, rel):
        scale = max(1.0, float(np.abs(a).max()))
        assert np.abs(np.asarray(a) - np.asarray(b)).max() <= rel * scale

    close(si.x, sc.x, 1e-12)
    close(si.q, sc.q, 1e-12)
    close(si.velocity, sc.velocity, 1e-10)
    loose = 1e-6 if scheme == "newmark" and si.multipliers is not None else 1e-8
    close(si.acceleration, sc.acceleration, loose)
    close(si.pseudo, sc.pseudo, loose)
    if si.multipliers is not None:
        close(si.multipliers, sc.multipliers, loose)
        close(si.joint_angle, sc.joint_angle, 1e-12)
    assert sc.step == si.step == steps and sc.carry["force_scale"] == pytest.approx(
        si.carry["force_scale"], rel=1e-10)
    # every recorded field of every step: energies, momenta, reactions, joint rows
    for a, b in zip(ri, rc, strict=True):
        assert a.keys() == b.keys()
        for key in a:
            va, vb = np.asarray(a[key], dtype=float), np.asarray(b[key], dtype=float)
            if key in ("steps/residual", "steps/increment"):
                continue      # Newton's last residual/correction: round-off themselves
            tol = loose if key.startswith(("supports", "joints", "state")) else 1e-10
            if key == "steps/constraint_violation":
                assert vb <= 1e-13 and va <= 1e-13
                continue
            scale = max(1.0, np.abs(va).max(initial=0.0))
            if key.startswith("energy/"):   # works and energies: against the energy's size
                scale = max(scale, abs(float(a["energy/kinetic"])))
            assert np.abs(va - vb).max(initial=0.0) <= tol * scale, key


@pytest.mark.parametrize("name", ["heavy_top.yaml", "heavy_top_joint.yaml"])
@pytest.mark.parametrize("rotations", ["material", "spatial"])
def test_kernel_tangent_against_central_differences(name, rotations):
    """S = dr/dq of the kernel at a mid-step iterate (with multipliers), by central
    differences along d <- d + (dx, T^-1 dtheta); B = dPhi/dq likewise. Step 1e-6: the
    truncation error ~ 1e-12 |r'''|, round-off ~ eps |r| / 1e-6 ~ 1e-7 of |S| (S carries
    M / (beta h^2) ~ 1e7): compared at 1e-6 of max |S|."""
    kernel = compiled._kernel_module()
    deck = _deck(name, "ga0.9", rotations, 1e-3, 10, "compiled")
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, system.initial_state())
    end = solve_dynamic(system, state, api.dynamic_settings(deck))
    runner = compiled.CompiledRunner(system, api.dynamic_settings(deck))
    rng = np.random.default_rng(3)
    d = rng.normal(scale=0.05, size=(model.n_nodes, 6))
    d[model.fixed] = 0.0
    lam = (np.zeros(0) if end.multipliers is None else end.multipliers + rng.normal(
        size=end.multipliers.size))
    jref = np.zeros(runner.nj)
    args = (end.x, end.q, end.velocity, end.acceleration, end.pseudo, 1e-3, runner.params0,
            runner.model_arrays, runner.joint_arrays)
    r0, s0, phi0, b0, tinv = kernel.iterate_terms(d, lam, jref, *args)
    free = system.pattern.free
    eps = 1e-6
    num = np.zeros((6 * model.n_nodes, free.size))
    bnum = np.zeros((phi0.size, free.size))
    for col, dof in enumerate(free):
        e = np.zeros(6 * model.n_nodes)
        e[dof] = eps
        vals = []
        for sign in (1.0, -1.0):
            step = (sign * e).reshape(-1, 6)
            dd = d.copy()
            dd[:, :3] += step[:, :3]
            dd[:, 3:] += np.einsum("nij,nj->ni", tinv, step[:, 3:])
            r, _, phi, _, _ = kernel.iterate_terms(dd, lam, jref, *args)
            vals.append((r, phi))
        num[:, col] = (vals[0][0] - vals[1][0]) / (2 * eps)
        bnum[:, col] = (vals[0][1] - vals[1][1]) / (2 * eps)
    s_free = s0[np.ix_(free, free)]
    assert np.abs(s_free - num[free]).max() <= 1e-6 * np.abs(s_free).max()
    if phi0.size:
        b_free = b0[:, free]
        assert np.abs(b_free - bnum).max() <= 1e-7
        # d r / d lambda = B^T (the joint forces are B^T lambda, linear in lambda: a large
        # step, so that the round-off of |r| ~ 1e6 does not matter)
        e = 100.0
        r1, *_ = kernel.iterate_terms(d, lam + e * np.eye(lam.size)[0], jref, *args)
        np.testing.assert_allclose((r1 - r0)[free] / e, b_free[0], atol=1e-9)


def test_compiled_top_against_the_independent_reference():
    """Both spatial-rate tops to T = 0.5 against DOP853 of Euler's equations
    (tests/verification/test_heavy_top.py): the centre-of-mass error is second order
    (h = 1e-3 and 5e-4, slope 2 within 0.15), below a bound at h = 1e-3 (measured 7.1e-5 on
    the joint top, 3.39e-3 on the pivot top as in tests/verification/test_spatial_rates.py),
    and equals the interpreted path's at h = 1e-3 to 1e-10."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "verification"))
    from test_heavy_top import J_P, MASS, OMEGA0, C, G, euler_reference

    ref = euler_reference(J_P, MASS * C, G, OMEGA0, [0.0, 0.5])[0][-1] @ C

    def error(name, h, kernel):
        end, _, _ = _run(_deck(name, "ga0.9", "spatial", h, round(0.5 / h), kernel))
        com = end.x[0] if name == "heavy_top_joint.yaml" else quat_to_matrix(end.q[0]) @ C
        return float(np.linalg.norm(com - ref))

    for name, bound in (("heavy_top_joint.yaml", 1e-4), ("heavy_top.yaml", 5e-3)):
        coarse, fine = error(name, 1e-3, "compiled"), error(name, 5e-4, "compiled")
        assert coarse < bound
        assert abs(np.log2(coarse / fine) - 2.0) < 0.15
        assert abs(coarse - error(name, 1e-3, "interpreted")) < 1e-10


def test_compiled_on_a_model_it_cannot_run_names_why():
    deck = api.loads_deck((INPUTS / "heavy_top.yaml").read_text(), overrides={
        "loads": "[{gravity: [0, 0, -9.81]}, {node: pivot, moment: [0, 0, 1]}]",
        "analysis.integrator": "{scheme: newmark, kernel: compiled}", "analysis.end": "0.1"})
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, system.initial_state())
    with pytest.raises(OptionError, match="compiled cannot be used: .*nodal loads"):
        solve_dynamic(system, state, api.dynamic_settings(deck))
    deck = _deck("heavy_top_joint.yaml", "ga0.9", "material", 1e-3, 5, "compiled",
                 jacobian="reuse")
    assert "jacobian: full" in compiled.ineligible(System(api.build_model(deck)),
                                                   api.dynamic_settings(deck))


def test_a_bad_kernel_value_is_a_deck_error():
    from mecano_py.errors import DeckError

    with pytest.raises(DeckError, match="kernel"):
        api.loads_deck((INPUTS / "heavy_top.yaml").read_text(), overrides={
            "analysis.integrator": "{scheme: newmark, kernel: fast}"})


def test_auto_and_the_environment_choose(monkeypatch):
    deck = _deck("heavy_top.yaml", "ga0.9", "material", 1e-3, 5, "auto")
    system = System(api.build_model(deck))
    state = system.initial_state()
    settings = api.dynamic_settings(deck)
    monkeypatch.setenv("MECANO_KERNEL", "interpreted")
    assert compiled.compiled_runner(system, state, settings, 10**6) is None
    monkeypatch.setenv("MECANO_KERNEL", "compiled")
    assert compiled.compiled_runner(system, state, settings, 5) is not None
    # ... where the model qualifies; elsewhere the variable is no error (the deck's
    # `kernel: compiled` is)
    beam = api.load_deck(INPUTS / "spin_up.yaml")
    beam_system = System(api.build_model(beam))
    assert compiled.compiled_runner(beam_system, beam_system.initial_state(),
                                    api.dynamic_settings(beam), 10**6) is None
    monkeypatch.delenv("MECANO_KERNEL")
    # auto: a short run is not worth numba's import
    assert compiled.compiled_runner(system, state, settings, 5) is None
    compiled.warm_up()       # the kernels in numba's cache: auto takes them on long runs
    assert compiled.cache_warm()
    assert compiled.compiled_runner(system, state, settings, 10**6) is not None
    # a cold cache (a compile costs ~50 s): auto runs interpreted
    monkeypatch.setattr(compiled, "cache_warm", lambda: False)
    assert compiled.compiled_runner(system, state, settings, 10**6) is None


def _kernel_failing_on(monkeypatch, failing: set[int]) -> list:
    """Make every CompiledRunner's kernel fail the steps that start after ``failing`` steps
    (no Newton iteration allowed: max_iterations 0), each in a call of its own; returns the
    list of the runners made."""
    made = []
    init = compiled.CompiledRunner.__init__

    class Kernel:
        def __init__(self, real):
            self.real = real

        def run_steps(self, count, step, n_steps, done, *args):
            args = list(args)
            if done in failing:
                nw = list(args[6])
                nw[3] = 0.0              # max_iterations
                args[6] = tuple(nw)
                return self.real.run_steps(1, step, n_steps, done, *args)
            count = min([count, *(f - done for f in failing if f > done)])
            return self.real.run_steps(count, step, n_steps, done, *args)

    def patched(self, system, settings):
        init(self, system, settings)
        self.kernel = Kernel(self.kernel)
        made.append(self)

    monkeypatch.setattr(compiled.CompiledRunner, "__init__", patched)
    return made


def test_a_step_the_kernel_cannot_converge_is_redone_by_the_interpreted_path(monkeypatch):
    """The kernel is given no Newton iteration (max_iterations 0: it fails) on steps 5, 6
    and 20: each is handed back and redone by the interpreted time_step, then the kernel
    takes the next ones; the run equals the interpreted one (to round-off)."""
    failing = {4, 5, 19}      # `done` before the step
    init = compiled.CompiledRunner.__init__
    made = _kernel_failing_on(monkeypatch, failing)
    steps = 40
    sc, rc, kc = _run(_deck("heavy_top_joint.yaml", "ga0.9", "spatial", 1e-3, steps,
                            "compiled"))
    si, ri, ki = _run(_deck("heavy_top_joint.yaml", "ga0.9", "spatial", 1e-3, steps,
                            "interpreted"))
    runner = made[0]
    assert runner.handed_back == len(failing) and runner.steps == steps - len(failing)
    assert [r.iterations for r in kc] == [r.iterations for r in ki]
    assert [r.time for r in kc] == [r.time for r in ki]
    np.testing.assert_allclose(sc.x, si.x, atol=1e-13)
    np.testing.assert_allclose(sc.velocity, si.velocity, atol=1e-10)
    # a model the kernel converges on every step: nothing handed back
    made.clear()
    monkeypatch.setattr(compiled.CompiledRunner, "__init__", init)
    deck = _deck("heavy_top.yaml", "ga0.9", "material", 1e-3, 20, "compiled")
    model = api.build_model(deck)
    system = System(model)
    state, _ = initial_dynamic_state(system, system.initial_state())
    runner = compiled.compiled_runner(system, state, api.dynamic_settings(deck), 20)
    out = runner.advance(state, 0, 20, 0, 0.0, 0, None)
    assert out[1] == 20 and runner.handed_back == 0 and runner.steps == 20


def test_restart_from_a_compiled_run_continues_it(tmp_path):
    """200 compiled steps stored; a restart from step 100 gives the stored steps 101..200
    again, bitwise (the kernel from the same state)."""
    text = (INPUTS / "heavy_top_joint.yaml").read_text()
    text = text.replace("  end: 1.0\n", "  end: 0.2\n").replace(
        "integrator: {scheme: generalized-alpha, rho_inf: 0.9}",
        "integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: spatial, "
        "kernel: compiled}")
    deck = tmp_path / "top.yaml"
    deck.write_text(text)
    first = api.run(deck, output=tmp_path / "top.h5")
    assert first.status == "completed" and first.steps == 201
    again = api.run(deck, output=tmp_path / "again.h5", restart=tmp_path / "top.h5",
                    from_step=100)
    assert again.status == "completed"
    for f in ("x", "q", "velocity", "acceleration", "pseudo", "multipliers", "joint_angle"):
        np.testing.assert_array_equal(getattr(again.state, f), getattr(first.state, f))


def test_a_restart_may_change_the_kernel(tmp_path):
    """An interpreted run continued by the compiled kernel (how the steps are computed, not
    what: restart.py lets `integrator.kernel` change) ends where the interpreted run does,
    to the round-off bounds of test_compiled_step_equals_the_interpreted_one."""
    text = (INPUTS / "heavy_top_joint.yaml").read_text().replace("  end: 1.0\n", "  end: 0.2\n")
    decks = {}
    for kernel in ("interpreted", "compiled"):
        decks[kernel] = tmp_path / f"{kernel}.yaml"
        decks[kernel].write_text(text.replace(
            "integrator: {scheme: generalized-alpha, rho_inf: 0.9}",
            f"integrator: {{scheme: generalized-alpha, rho_inf: 0.9, kernel: {kernel}}}"))
    first = api.run(decks["interpreted"], output=tmp_path / "first.h5")
    again = api.run(decks["compiled"], output=tmp_path / "again.h5",
                    restart=tmp_path / "first.h5", from_step=100)
    assert first.status == again.status == "completed"
    np.testing.assert_allclose(again.state.x, first.state.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(again.state.velocity, first.state.velocity, rtol=0,
                               atol=1e-10 * np.abs(first.state.velocity).max())
    assert [r.iterations for r in again.records] == [r.iterations for r in first.records][101:]


CHAIN = """mecano: 1
title: two bodies on spherical joints (one to the ground, one between them)
nodes:
  a: [0.3, 0, -1]
  b: [0.3, 0.5, -2]
rigid_bodies:
  one: {node: a, mass: 2, inertia: [0.2, 0.3, 0.1], center_of_mass: [0, 0.1, 0]}
  two: {node: b, mass: 1, inertia: [0.1, 0.05, 0.12]}
joints:
  pivot: {type: spherical, nodes: [ground, a], point: [0, 0, 0]}
  link: {type: spherical, nodes: [a, b], point: [0.3, 0.2, -1.5]}
initial:
  a: {angular_velocity: [0, 0, 3], frame: body}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 0.2
  step: 0.001
  integrator: {scheme: generalized-alpha, rho_inf: 0.8, rotations: ROT, kernel: KERNEL}
"""


@pytest.mark.parametrize("rotations", ["material", "spatial"])
def test_a_chain_of_bodies_with_a_joint_between_nodes(rotations):
    """A joint between two nodes (both ends with dofs) and a centre-of-mass offset: the same
    steps as the interpreted path (tolerances as above)."""
    runs = {}
    for kernel in ("interpreted", "compiled"):
        deck = api.loads_deck(CHAIN.replace("ROT", rotations).replace("KERNEL", kernel))
        runs[kernel] = _run(deck)
    (si, ri, ki), (sc, rc, kc) = runs["interpreted"], runs["compiled"]
    assert len(kc) == 200 and [r.iterations for r in ki] == [r.iterations for r in kc]
    for f, tol in (("x", 1e-12), ("q", 1e-12), ("velocity", 1e-10), ("multipliers", 1e-8)):
        a, b = getattr(si, f), getattr(sc, f)
        assert np.abs(a - b).max() <= tol * max(1.0, np.abs(a).max()), f
    # the reactions carry the multipliers' round-off (measured 1e-8 relative): 1e-7
    for a, b in zip(ri, rc, strict=True):
        for key, tol in (("energy/total", 1e-10), ("energy/kinetic", 1e-10),
                         ("joints/link/reaction", 1e-7), ("joints/pivot/reaction", 1e-7),
                         ("momentum/angular", 1e-10)):
            assert np.abs(np.asarray(a[key]) - b[key]).max() <= tol * max(
                1.0, np.abs(a[key]).max()), key


def test_output_every_stores_the_same_steps_with_the_same_counts():
    runs = {}
    for kernel in ("interpreted", "compiled"):
        deck = _deck("heavy_top_joint.yaml", "ga0.9", "spatial", 1e-3, 50, kernel,
                     output_every=7)
        runs[kernel] = _run(deck)
    ki, kc = runs["interpreted"][2], runs["compiled"][2]
    assert [(r.index, r.time, r.iterations, r.attempt_iterations) for r in ki] == [
        (r.index, r.time, r.iterations, r.attempt_iterations) for r in kc]
    assert len(kc) == 8 and kc[-1].time == pytest.approx(0.05)     # 7, 14, ..., 49 and 50


def test_api_records_the_same_factorisations_and_iterations():
    out = {}
    for kernel in ("interpreted", "compiled"):
        deck = _deck("heavy_top_joint.yaml", "ga0.9", "material", 1e-3, 30, kernel)
        res = api.solve(api.build_model(deck), deck)
        assert res.ok
        out[kernel] = [(r.iterations, r.factorizations, r.attempt_iterations)
                       for r in res.records]
    assert out["interpreted"] == out["compiled"]


@pytest.mark.parametrize("every, failing", [(1, set()), (7, set()), (3, {10, 11, 40})])
def test_the_block_path_reports_what_the_step_by_step_path_does(monkeypatch, every, failing):
    """api.solve without a file takes a chunk's stored steps at once (StepBlock, store.block);
    with a file it takes them one by one. Both give the same records (every field), the
    same final state, and energies equal to round-off (the blocks' against the file's rows,
    which the step-by-step path wrote); also with output_every and with steps handed back
    to the interpreted path."""
    from mecano_py.monitor import EnergyMonitor

    if failing:
        _kernel_failing_on(monkeypatch, failing)
    seen = []
    observe = EnergyMonitor.observe_block

    def watch(self, rows):
        seen.append({k: np.array(v) for k, v in rows.items()})
        observe(self, rows)

    monkeypatch.setattr(EnergyMonitor, "observe_block", watch)
    deck = _deck("heavy_top_joint.yaml", "ga0.9", "spatial", 1e-3, 600, "compiled",
                 output_every=every)
    model = api.build_model(deck)
    blocks = api.solve(model, deck)
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "steps.h5"
        steps = api.solve(model, deck, output=out)
        import h5py

        with h5py.File(out, "r") as f:
            rows = {k: f[k][()] for k in ("steps/time", "energy/kinetic", "energy/total",
                                          "energy/potential", "energy/drive_work")}
    assert blocks.ok and steps.ok and len(blocks.records) == len(steps.records) > 80 // every
    assert blocks.records == steps.records
    assert blocks.iterations == steps.iterations
    for name in ("x", "q", "velocity", "acceleration", "pseudo", "multipliers", "joint_angle"):
        np.testing.assert_array_equal(getattr(blocks.state, name), getattr(steps.state, name))
    assert blocks.warnings == steps.warnings
    # the energies the monitor read in blocks (the first row: the initial state's, alone)
    read = {k: np.concatenate([b[k] for b in seen]) for k in seen[0]}
    assert read["steps/time"].tolist() == rows["steps/time"].tolist()
    scale = np.abs(rows["energy/kinetic"]).max()
    for name in ("energy/kinetic", "energy/total", "energy/potential", "energy/drive_work"):
        # sums over nodes in another order: round-off of the energies in play per step
        np.testing.assert_allclose(read[name], rows[name], rtol=0, atol=1e-12 * scale,
                                   err_msg=name)


# --------------------------------------------------------------------------- hinge mechanisms

PENDULUM = """mecano: 1
title: rigid double pendulum on two hinges (axis y), released from rest at 0.5 and 0.8 rad
nodes:
  a: [0.2397127693021015, 0, -0.43879128094518636]
  b: [0.8381035840539643, 0, -1.2259359165639554]
rigid_bodies:
  one: {node: a, mass: 1.0, inertia: [0.09, 0.085, 0.01]}
  two: {node: b, mass: 0.7, inertia: [0.06, 0.055, 0.008]}
joints:
  pivot: {type: hinge, nodes: [ground, a], axis: [0, 1, 0], point: [0, 0, 0]}
  elbow: {type: hinge, nodes: [a, b], axis: [0, 1, 0],
          point: [0.479425538604203, 0, -0.8775825618903728]}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 1.0
  step: 0.001
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: ROT, kernel: KERNEL}
"""

CART = """mecano: 1
title: pendulum on a cart (prismatic joint along x to the ground, hinge about y)
nodes:
  cart: [0, 0, 0]
  bob: [0.2823212366975177, 0, -0.41266780745483916]
rigid_bodies:
  car: {node: cart, mass: 2.0, inertia: [0.05, 0.08, 0.07]}
  pend: {node: bob, mass: 0.5, inertia: [0.03, 0.032, 0.004], center_of_mass: [0, 0, -0.1]}
joints:
  guide: {type: prismatic, nodes: [ground, cart], axis: [1, 0, 0]}
  swing: {type: hinge, nodes: [cart, bob], axis: [0, 1, 0], point: [0, 0, 0]}
initial:
  cart: {velocity: [0.3, 0, 0]}
  bob: {velocity: [0.3, 0, 0]}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 1.0
  step: 0.001
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: ROT, kernel: KERNEL}
"""


def _datasets(path) -> dict:
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


# Tolerances (relative to each dataset's largest magnitude), from 1000 steps of both decks:
# the interpreted path run twice, once with one initial velocity changed by 1e-15 (an ulp),
# differs from itself by as much as the compiled path differs from it (measured, compiled /
# ulp control): positions, rotations, hinge angles, travels, energies <= 1.6e-14 / 1.4e-14;
# velocities and momenta <= 2.3e-12 / 2.8e-12; multipliers, reactions <= 1.4e-8 / 1.2e-8;
# accelerations <= 3.5e-8 / 4.4e-8; the constraint forces' work (energy/drive_work, ~1e-6
# J of index-3 round-off) 6e-8 / 5e-8. An index-3 multiplier balances position round-off
# divided by beta h^2 ~ 2.5e-7 s^2, which is why it cannot agree to 1e-12. Bounds: 10-100
# times the measurements; integer and flag datasets (iterations, factorisations, step
# counts, times) exactly equal.
def _runners_made(monkeypatch) -> list:
    """The CompiledRunners made from now on (to check that the kernel took the steps: a step
    it hands back is redone by the interpreted path, which would hide a wrong kernel)."""
    made = []
    init = compiled.CompiledRunner.__init__

    def patched(self, system, settings):
        init(self, system, settings)
        made.append(self)

    monkeypatch.setattr(compiled.CompiledRunner, "__init__", patched)
    return made


LOOSE = ("state/multipliers", "state/acceleration", "state/pseudo", "energy/drive_work")


@pytest.mark.parametrize("text, rotations", [(PENDULUM, "material"), (CART, "spatial")],
                         ids=["double_pendulum", "cart_pendulum"])
def test_hinge_mechanisms_equal_the_interpreted_path_in_every_dataset(
        tmp_path, monkeypatch, text, rotations):
    """1000 steps of a hinge double pendulum (material rates) and of a pendulum on a
    prismatic cart (spatial rates), compiled and interpreted: every dataset of the two HDF5
    files (tolerances above), equal Newton iterations per step, no step handed back."""
    made = _runners_made(monkeypatch)
    files = {}
    for kernel in ("interpreted", "compiled"):
        deck = tmp_path / f"{kernel}.yaml"
        deck.write_text(text.replace("ROT", rotations).replace("KERNEL", kernel))
        out = api.run(deck, output=tmp_path / f"{kernel}.h5")
        assert out.status == "completed" and out.steps == 1001
        files[kernel] = _datasets(tmp_path / f"{kernel}.h5")
    assert len(made) == 1 and made[0].steps == 1000 and made[0].handed_back == 0
    a, b = files["interpreted"], files["compiled"]
    assert a.keys() == b.keys()
    assert np.array_equal(a["steps/iterations"], b["steps/iterations"])
    for key in a:
        va, vb = np.asarray(a[key]), np.asarray(b[key])
        if va.dtype.kind not in "f" or key.startswith("steps/"):
            if key in ("steps/residual", "steps/increment", "steps/constraint_violation"):
                continue       # Newton's last residual/correction: round-off themselves
            assert np.array_equal(va, vb), key
            continue
        scale = max(np.abs(va).max(initial=0.0), 1e-300)
        if key in LOOSE or key.endswith("/reaction"):
            tol = 1e-6
        elif "velocity" in key or key.startswith("momentum/"):
            tol = 1e-10
        else:
            tol = 1e-12
        assert np.abs(va - vb).max(initial=0.0) <= tol * scale, key
    # the constraint rows stay at round-off, as interpreted
    assert b["steps/constraint_violation"].max() <= 1e-14
    assert b["steps/residual"].max() <= 1e-10 >= a["steps/residual"].max()


MECHANISM = """mecano: 1
title: hinges (ground at either end, between nodes) and a prismatic joint, tilted axes
nodes:
  a: [0, 0.5, 0]
  b: [0.4, 1.2, 0.3]
  c: [0.9, 1.0, 0.5]
  e: [-0.6, 0.2, 0.4]
rigid_bodies:
  top:
    node: a
    mass: 3.0
    inertia: [[0.30, 0.04, -0.02], [0.04, 0.20, 0.03], [-0.02, 0.03, 0.25]]
    center_of_mass: [0.1, 0.2, -0.05]
  bob: {node: b, mass: 1.5, inertia: [0.02, 0.03, 0.04], axes: [0.9, 0.3, -0.2, 0.2],
        center_of_mass: [-0.05, 0.1, 0.08]}
  slide: {node: c, mass: 0.8, inertia: [0.01, 0.02, 0.015], center_of_mass: [0.05, 0, 0.02]}
  side: {node: e, mass: 1.2, inertia: [0.03, 0.02, 0.025], center_of_mass: [0, 0.1, 0]}
joints:
  pivot: {type: hinge, nodes: [ground, a], axis: [0.2, 0.1, 1], point: [0, 0, 0]}
  elbow: {type: hinge, nodes: [a, b], axis: [1, 0.3, -0.2], point: [0.2, 0.9, 0.1]}
  rail: {type: prismatic, nodes: [b, c], axis: [0.3, -1, 0.4], point: [0.7, 1.1, 0.4]}
  door: {type: hinge, nodes: [e, ground], axis: [0, 0.6, 0.8], point: [-0.5, 0, 0.3]}
initial:
  a: {angular_velocity: [0, 0, 4], frame: body}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 0.02
  step: 0.01
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: ROT, kernel: compiled}
"""


# the same bodies on the other joint kinds: cylindrical (ground at A), universal (between
# nodes, and with the ground at B), rigid (between nodes)
OTHER_KINDS = MECHANISM.replace(
    "title: hinges (ground at either end, between nodes) and a prismatic joint, tilted axes",
    "title: cylindrical, universal and rigid joints, tilted axes").replace(
    "pivot: {type: hinge,", "pivot: {type: cylindrical,").replace(
    "elbow: {type: hinge, nodes: [a, b], axis: [1, 0.3, -0.2],",
    "elbow: {type: universal, nodes: [a, b], axis: [1, 0.3, -0.2], axis_b: [0.3, -1, 0],").replace(
    "rail: {type: prismatic, nodes: [b, c], axis: [0.3, -1, 0.4],",
    "rail: {type: rigid, nodes: [b, c],").replace(
    "door: {type: hinge, nodes: [e, ground], axis: [0, 0.6, 0.8],",
    "door: {type: universal, nodes: [e, ground], axis: [0, 0.6, 0.8], axis_b: [1, 0, 0],")
MECHANISMS = {"hinge_prismatic": MECHANISM, "other_kinds": OTHER_KINDS}


def kernel_differences(kernel, d, tinv, lam, pair, jref, args, free):
    """Central differences over the free dofs of the compiled kernel's ``iterate_terms`` at
    the increment ``d`` (a rotation dof moved through T^-1, as the kernel's spin): (dr/dq
    and dPhi/dq at multipliers ``lam``, step 1e-6; d(r(pair[0]) - r(pair[1]))/dq, step
    1e-4: a part of the iteration matrix in which the inertia cancels exactly, so round-off
    allows the larger step)."""
    n6 = d.size

    def at(dof, step):
        e = np.zeros(n6)
        e[dof] = step
        e = e.reshape(-1, 6)
        dd = d.copy()
        dd[:, :3] += e[:, :3]
        dd[:, 3:] += np.einsum("nij,nj->ni", tinv, e[:, 3:])
        r, _, phi, _, _ = kernel.iterate_terms(dd, lam, jref, *args)
        ra, *_ = kernel.iterate_terms(dd, pair[0], jref, *args)
        rb, *_ = kernel.iterate_terms(dd, pair[1], jref, *args)
        return r[free], phi, (ra - rb)[free]

    num = np.zeros((free.size, free.size))
    bnum = np.zeros((lam.size, free.size))
    pnum = np.zeros((free.size, free.size))
    for col, dof in enumerate(free):
        (rp, pp, _), (rm, pm, _) = at(dof, 1e-6), at(dof, -1e-6)
        num[:, col] = (rp - rm) / 2e-6
        bnum[:, col] = (pp - pm) / 2e-6
        (_, _, ap), (_, _, am) = at(dof, 1e-4), at(dof, -1e-4)
        pnum[:, col] = (ap - am) / 2e-4
    return num, bnum, pnum


@pytest.mark.parametrize("rotations", ["material", "spatial"])
@pytest.mark.parametrize("mechanism", list(MECHANISMS))
def test_mechanism_tangent_against_central_differences(mechanism, rotations):
    """The kernel's S and B with hinges (ground as either end, between nodes) and a
    prismatic joint between nodes, tilted axes (and the same bodies on cylindrical,
    universal and rigid joints), at an iterate turning one body by ~3.5 rad and multipliers
    far from equilibrium (so the joints' Hessians are not small):

    - S = dr/dq and B = dPhi/dq by central differences along d <- d + (dx, T^-1 dtheta)
      (step 1e-6, bounds as in test_kernel_tangent_against_central_differences);
    - the joints' part alone, S(lam) - S(0) against differences of r(lam) - r(0) (the
      inertia cancels exactly, so a step of 1e-4 leaves round-off ~ eps |r| / 1e-4 ~ 1e-8
      of |S(lam) - S(0)| ~ 1e2 and truncation ~ 1e-8 |f'''|: measured 7e-9 relative,
      bound 1e-6); the largest entry of the rotation rows' own Hessian (joints pivot,
      elbow, door: hinges, or cylindrical and universal ones) changed by 1e-3 of
      itself is rejected (by 800 times the bound; the kernel's hinge Hessian terms changed
      in its source by 1e-3 gave 7e-4 and 8e-4 relative: docs/theory.md);
    - the joint forces and their Hessian against the interpreted System.evaluate at the
      iterate's configuration (independent code: constraints/joints.py), to the round-off
      of the sums inertia + joints, eps |S| (measured 0.2 eps |S|; bound 2e-15 |S|)."""
    from mecano_py.rotations import quat_from_rotvec, quat_multiply, quat_normalize

    kernel = compiled._kernel_module()
    deck = api.loads_deck(MECHANISMS[mechanism].replace("ROT", rotations))
    model = api.build_model(deck)
    system = System(model)
    settings = api.dynamic_settings(deck)
    assert compiled.ineligible(system, settings) is None and not system.redundant
    state, _ = initial_dynamic_state(system, system.initial_state())
    end = solve_dynamic(system, state, settings)
    runner = compiled.CompiledRunner(system, settings)
    rng = np.random.default_rng(3)
    n = model.n_nodes
    d = rng.normal(scale=0.05, size=(n, 6))
    d[0, 3:] = 2.0 * rng.normal(size=3)
    lam = end.multipliers + 30.0 * rng.normal(size=end.multipliers.size)
    zero = np.zeros_like(lam)
    jref = np.zeros(runner.nj)
    args = (end.x, end.q, end.velocity, end.acceleration, end.pseudo, settings.step,
            runner.params0, runner.model_arrays, runner.joint_arrays)
    r0, s0, phi0, b0, tinv = kernel.iterate_terms(d, lam, jref, *args)
    rz, sz, *_ = kernel.iterate_terms(d, zero, jref, *args)
    free = system.pattern.free

    num, bnum, jnum = kernel_differences(kernel, d, tinv, lam, (lam, zero), jref, args, free)
    s_free = s0[np.ix_(free, free)]
    assert np.abs(s_free - num).max() <= 1e-6 * np.abs(s_free).max()
    assert np.abs(b0[:, free] - bnum).max() <= 1e-7
    joint = (s0 - sz)[np.ix_(free, free)]
    assert np.abs(joint - jnum).max() <= 1e-6 * np.abs(joint).max()
    np.testing.assert_allclose((r0 - rz)[free], b0[:, free].T @ lam, rtol=0,
                               atol=1e-12 * np.abs(r0).max())
    # mutation: the rotation rows' own Hessian (multipliers on the rotation rows of the
    # joints pivot, elbow and door only)
    rot_rows = np.isin(system.rows[:, 0], [0, 1, 3]) & (system.rows[:, 1] >= 3)
    _, sh, *_ = kernel.iterate_terms(d, np.where(rot_rows, lam, 0.0), jref, *args)
    hinge = (sh - sz)[np.ix_(free, free)]
    i, j = np.unravel_index(np.argmax(np.abs(hinge)), hinge.shape)
    bad = joint.copy()
    bad[i, j] += 1e-3 * hinge[i, j]
    assert np.abs(bad - jnum).max() > 1e-6 * np.abs(joint).max()
    # the interpreted joints at the iterate's configuration (static evaluation: the
    # inertia is not in it; the joints' part is its difference between lam and 0)
    st = end.copy()
    st.x = end.x + d[:, :3]
    st.q = quat_normalize(quat_multiply(end.q, quat_from_rotvec(d[:, 3:])))
    st.multipliers = lam
    ev = system.evaluate(st, end.time)
    st.multipliers = zero
    ev0 = system.evaluate(st, end.time)
    k_ref = np.asarray(ev.tangent.toarray() if hasattr(ev.tangent, "toarray") else ev.tangent)
    k0 = np.asarray(ev0.tangent.toarray() if hasattr(ev0.tangent, "toarray") else ev0.tangent)
    assert np.abs(joint - (k_ref - k0)).max() <= 2e-15 * np.abs(s_free).max()
    np.testing.assert_allclose((r0 - rz)[free], (ev.internal - ev0.internal)[free], rtol=0,
                               atol=1e-12 * np.abs(ev.internal - ev0.internal).max())
    np.testing.assert_allclose(phi0, ev.constraint, rtol=0, atol=1e-14)


def test_which_joint_models_the_kernel_runs():
    """Every joint kind runs compiled, and so do driven angles, node displacements and
    rotation motions (tests/unit/test_compiled_drives.py); `equal` motions stay interpreted,
    with the reason named."""
    text = PENDULUM.replace("ROT", "material").replace("KERNEL", "auto")

    def why(deck_text):
        deck = api.loads_deck(deck_text)
        return compiled.ineligible(System(api.build_model(deck)), api.dynamic_settings(deck))

    assert why(text) is None
    for kind in ("cylindrical", "universal, axis_b: [1, 0, 0]", "rigid", "prismatic"):
        assert why(text.replace("elbow: {type: hinge", f"elbow: {{type: {kind}")) is None
    for motion in ("{joint: pivot, angle: 1.0}", "{node: b, displacement: [0.1, 0, 0]}"):
        assert why(text + f"motions:\n  - {motion}\n") is None
    assert why(text + "motions:\n  - {node: b, rotation: [0, 0, 1]}\n") is None
    assert "global frame" in why(text + "motions:\n  - {equal: [a, b], direction: [0, 0, 1]}\n")



@pytest.mark.parametrize("mechanism, scheme, rotations", [
    ("hinge_prismatic", "ga0.9", "material"), ("hinge_prismatic", "ga0.5", "spatial"),
    ("hinge_prismatic", "newmark", "material"), ("other_kinds", "ga0.9", "spatial"),
    ("other_kinds", "newmark", "material")])
def test_3d_mechanisms_take_the_interpreted_steps(monkeypatch, mechanism, scheme, rotations):
    """The four-body mechanisms of the tangent test (hinges to the ground at either end and
    between nodes, a prismatic joint between nodes, tilted axes, one body spinning; and the
    same on cylindrical, universal and rigid joints), 200 steps of 5e-3 (2 Newton iterations
    each): the same iterations and final state as the interpreted path, every step taken by
    the kernel. Measured: positions, rotations, angles <= 5e-15, velocities <= 2.5e-12,
    multipliers <= 3.3e-8, accelerations <= 2.2e-8 relative (undamped Newmark the largest);
    bounds 10-100 times that, as in test_compiled_step_equals_the_interpreted_one."""
    made = _runners_made(monkeypatch)
    runs = {}
    for kernel in ("interpreted", "compiled"):
        text = (MECHANISMS[mechanism].replace("ROT", rotations)
                .replace("kernel: compiled", f"kernel: {kernel}")
                .replace("generalized-alpha, rho_inf: 0.9", SCHEMES[scheme])
                .replace("end: 0.02", "end: 1.0").replace("step: 0.01", "step: 0.005"))
        runs[kernel] = _run(api.loads_deck(text))
    (si, _, ki), (sc, _, kc) = runs["interpreted"], runs["compiled"]
    assert len(kc) == 200 and [r.iterations for r in ki] == [r.iterations for r in kc]
    assert sum(r.iterations for r in kc) == 400
    assert len(made) == 1 and made[0].steps == 200 and made[0].handed_back == 0
    for f, tol in (("x", 1e-13), ("q", 1e-13), ("joint_angle", 1e-13), ("velocity", 1e-10),
                   ("multipliers", 1e-6), ("acceleration", 1e-6)):
        a, b = getattr(si, f), getattr(sc, f)
        assert np.abs(a - b).max() <= tol * max(1.0, np.abs(a).max()), f


FOUR_BAR = """mecano: 1
title: four-bar of rigid links on four parallel hinges (3 redundant rows), falling
nodes:
  a: [0, 0, 0]
  b: [0, 1, 0]
  d: [4, 0, 0]
rigid_bodies:
  crank: {node: a, mass: 1.0, inertia: [0.1, 0.1, 0.1], center_of_mass: [0, 0.5, 0]}
  coupler: {node: b, mass: 1.0, inertia: [0.1, 0.1, 0.1], center_of_mass: [2, 1, 0]}
  rocker: {node: d, mass: 1.0, inertia: [0.1, 0.1, 0.1], center_of_mass: [0, 1.5, 0]}
joints:
  A: {type: hinge, nodes: [ground, a], axis: [0, 0, 1]}
  B: {type: hinge, nodes: [a, b], axis: [0, 0, 1]}
  C: {type: hinge, nodes: [b, d], axis: [0, 0, 1], point: [4, 3, 0]}
  D: {type: hinge, nodes: [ground, d], axis: [0, 0, 1]}
loads:
  - {gravity: [-5.0, -8.0, 0]}
analysis:
  type: dynamic
  end: 0.5
  step: 0.001
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, kernel: KERNEL}
"""


def test_a_closed_loop_of_parallel_hinges_runs_on_the_kept_rows(monkeypatch):
    """A planar four-bar closed by four parallel hinges: 20 rows for 18 dofs, 3 dropped as
    redundant (System._drop_redundant_rows); the kernel solves the kept rows as the
    interpreted path does. 500 steps, the crank turning ~1 rad: the same iterations and
    states to the bounds of the tests above. (Further on, at step 679 of this run, the
    violation after one iteration is 3.69e-15, 4 % above the threshold of the extra
    correction, 16 eps: there the two paths' round-off can decide differently, and they then
    differ by 1e-11; from the same state both take the same iterations.)"""
    made = _runners_made(monkeypatch)
    runs = {}
    for kernel in ("interpreted", "compiled"):
        deck = api.loads_deck(FOUR_BAR.replace("KERNEL", kernel))
        runs[kernel] = _run(deck)
    system = System(api.build_model(api.loads_deck(FOUR_BAR.replace("KERNEL", "auto"))))
    assert system.rows.shape[0] == 17 and len(system.redundant) == 3
    (si, _, ki), (sc, _, kc) = runs["interpreted"], runs["compiled"]
    assert len(made) == 1 and made[0].steps == 500 and made[0].handed_back == 0
    assert [r.iterations for r in ki] == [r.iterations for r in kc]
    assert abs(si.joint_angle[0]) > 0.5
    for f, tol in (("x", 1e-13), ("q", 1e-13), ("joint_angle", 1e-13), ("velocity", 1e-10),
                   ("multipliers", 1e-6), ("acceleration", 1e-6)):
        a, b = getattr(si, f), getattr(sc, f)
        assert np.abs(a - b).max() <= tol * max(1.0, np.abs(a).max()), f
