"""The compiled (numba) time step of rigid mechanisms with drives and imposed motions
(mecano_py/solvers/compiled.py, compiled_kernel.py): a driven hinge angle (with the turn
counting of the continuous joint angle), a driven travel, a node displacement motion and a
node rotation motion (a turning ground frame), against the interpreted path in every dataset
of the HDF5 file, and the kernel's iteration matrix with a driven row against central
differences of its residual.

numba compiles the kernels once per checkout (~50 s; cached next to the module).
"""

from __future__ import annotations

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from test_compiled_step import kernel_differences  # noqa: E402  (the same folder)

from mecano_py import api  # noqa: E402
from mecano_py.assembly import System  # noqa: E402
from mecano_py.errors import OptionError  # noqa: E402
from mecano_py.solvers import compiled  # noqa: E402
from mecano_py.solvers.dynamic import initial_dynamic_state, solve_dynamic  # noqa: E402

CRANK = """mecano: 1
title: rigid crank driven at 20 rad/s about y (3.8 turns in 1.2 s), a pendulum on its pin
nodes:
  a: [0, 0, 0]
  b: [0.3, 0, -0.4]
rigid_bodies:
  crank: {node: a, mass: 2.0, inertia: [0.02, 0.06, 0.05], center_of_mass: [0.15, 0, 0]}
  bob: {node: b, mass: 0.6, inertia: [0.012, 0.015, 0.004], center_of_mass: [0, 0, -0.05]}
joints:
  pivot: {type: hinge, nodes: [ground, a], axis: [0, 1, 0], point: [0, 0, 0]}
  pin: {type: hinge, nodes: [a, b], axis: [0, 1, 0], point: [0.3, 0, 0]}
functions:
  spin: {expression: "omega * t", constants: {omega: 20}}
motions:
  - {joint: pivot, angle: 1, function: spin}
initial:
  a: {angular_velocity: [0, 20, 0]}
  b: {velocity: [-8, 0, -6], angular_velocity: [0, 20, 0]}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 1.2
  step: 0.002
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: ROT, kernel: KERNEL}
"""

SLIDER_CRANK = """mecano: 1
title: rigid slider-crank (crank 0.1, rod 0.3) in the xy plane, crank driven at 20 rad/s
nodes:
  a: [0, 0, 0]
  b: [0.1, 0, 0]
  c: [0.4, 0, 0]
rigid_bodies:
  crank: {node: a, mass: 1.0, inertia: [0.001, 0.002, 0.002], center_of_mass: [0.05, 0, 0]}
  rod: {node: b, mass: 0.5, inertia: [0.0005, 0.004, 0.004], center_of_mass: [0.15, 0, 0]}
  slider: {node: c, mass: 0.8, inertia: [0.001, 0.001, 0.001]}
joints:
  pivot: {type: hinge, nodes: [ground, a], axis: [0, 0, 1], point: [0, 0, 0]}
  crank_pin: {type: hinge, nodes: [a, b], axis: [0, 0, 1], point: [0.1, 0, 0]}
  wrist: {type: hinge, nodes: [b, c], axis: [0, 0, 1], point: [0.4, 0, 0]}
  guide: {type: prismatic, nodes: [ground, c], axis: [1, 0, 0]}
functions:
  spin: {expression: "omega * t", constants: {omega: 20}}
motions:
  - {joint: pivot, angle: 1, function: spin}
initial:
  a: {angular_velocity: [0, 0, 20]}
  b: {velocity: [0, 2, 0], angular_velocity: [0, 0, -6.666666666666667]}
loads:
  - {gravity: [0, -9.81, 0]}
analysis:
  type: dynamic
  end: 1.2
  step: 0.002
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: ROT, kernel: KERNEL}
"""

TRAVEL = """mecano: 1
title: a cart whose travel is driven, a block whose displacement is imposed, pendulums on both
nodes:
  cart: [0, 0, 0]
  bob: [0.2823212366975177, 0, -0.41266780745483916]
  block: [0, 1, 0]
  ball: [0.1, 1.2, -0.5]
rigid_bodies:
  car: {node: cart, mass: 2.0, inertia: [0.05, 0.08, 0.07]}
  pend: {node: bob, mass: 0.5, inertia: [0.03, 0.032, 0.004], center_of_mass: [0, 0, -0.1]}
  box: {node: block, mass: 1.0, inertia: [0.01, 0.01, 0.01]}
  sphere: {node: ball, mass: 0.4, inertia: [0.002, 0.002, 0.002]}
joints:
  guide: {type: prismatic, nodes: [ground, cart], axis: [1, 0, 0]}
  swing: {type: hinge, nodes: [cart, bob], axis: [0, 1, 0], point: [0, 0, 0]}
  hook: {type: spherical, nodes: [block, ball], point: [0, 1, 0]}
supports:
  block: [y, z, rx, ry, rz]
functions:
  shake: {expression: "1 - cos(4 * t)"}
motions:
  - {joint: guide, travel: 0.2, function: shake}
  - {node: block, displacement: [0.1, 0, 0], function: {expression: "1 - cos(3 * t)"}}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 1.2
  step: 0.002
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: ROT, kernel: KERNEL}
"""

ROTATION = """mecano: 1
title: a hub turned about z by a rotation motion (to 8 rad/s), a pendulum hinged on it
nodes:
  hub: [0, 0, 0]
  bob: [0.2, 0, -0.3]
rigid_bodies:
  disc: {node: hub, mass: 3.0, inertia: [0.02, 0.02, 0.04]}
  pend: {node: bob, mass: 0.5, inertia: [0.004, 0.004, 0.001], center_of_mass: [0, 0, -0.05]}
supports:
  hub: [x, y, z]
joints:
  swing: {type: hinge, nodes: [hub, bob], axis: [0, 1, 0], point: [0.2, 0, 0]}
functions:
  turn: {expression: "8 * t - 4 * (1 - exp(-2 * t))"}
motions:
  - {node: hub, rotation: [0, 0, 1], function: turn}
loads:
  - {gravity: [0, 0, -9.81]}
analysis:
  type: dynamic
  end: 1.2
  step: 0.002
  integrator: {scheme: generalized-alpha, rho_inf: 0.9, rotations: ROT, kernel: KERNEL}
"""

DECKS = {"crank_pendulum": CRANK, "slider_crank": SLIDER_CRANK, "travel_displacement": TRAVEL,
         "rotation_motion": ROTATION}


def _datasets(path) -> dict:
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


def _runners_made(monkeypatch) -> list:
    """The CompiledRunners made from now on (a step handed back to the interpreted path
    would hide a wrong kernel: the test checks that the kernel took every step)."""
    made = []
    init = compiled.CompiledRunner.__init__

    def patched(self, system, settings):
        init(self, system, settings)
        made.append(self)

    monkeypatch.setattr(compiled.CompiledRunner, "__init__", patched)
    return made


# Tolerances (relative to each dataset's largest magnitude), from the 600 steps of each deck
# and both rate relations, measured against two controls of the interpreted path itself:
# gravity changed by 1e-15 relative (an ulp of the initial data), and each step's drive
# value changed by an ulp (`omega * t * 3 / 3`): a driven mechanism does not amplify an
# initial perturbation, but the compiled path's round-off enters at every step, as the
# second control's does. Largest over the decks, compiled / per-step control: positions,
# rotations, joint angles and travels 2.7e-14 / 3.0e-14 (the hub's angle 1.4e-13, after its
# one step that round-off decides, below: one correction more); energies and the drive's
# work 1.8e-12 / 3.0e-12; velocities and momenta 1.3e-12 / 2.0e-12; multipliers and
# reactions (the drive's among them) 2.0e-9 / 2.2e-9; accelerations 7.6e-9 / 4.8e-9. (The
# index-3 multipliers balance position round-off divided by beta h^2 ~ 1e-6 s^2.) Bounds:
# 13-77 times the measurements (7 times the hub's angle); integer and flag datasets
# (iterations, factorisations, counts, times) exactly equal, but at a step where the extra
# correction of constraint rows above round-off (16 eps: solvers/newton.py) is decided by
# round-off: a driven angle row is the continuous angle minus f(t), whose round-off is a few
# ulps of the angle (4 ulps of 6.8 rad are 16 eps), so the two paths can disagree on it.
# The crank deck does so once (step 338, the angle at 6.76 rad: 2 vs 3 iterations; its
# violation after 2 iterations 1.8e-15 interpreted, above 3.6e-15 compiled), and so does the
# hub (step 101, its rotation rows: 1 vs 2); such a step is allowed one iteration more or
# less, at most twice in 600 steps.
TOL = {"position": 1e-12, "energy": 1e-10, "velocity": 1e-10, "loose": 1e-7}
LOOSE = ("state/multipliers", "state/acceleration", "state/pseudo")
CONSTRAINT_ROUNDOFF = 16 * np.finfo(float).eps


def _tolerance(key: str) -> float:
    if key in LOOSE or key.endswith("/reaction"):
        return TOL["loose"]
    if "velocity" in key or key.startswith("momentum/"):
        return TOL["velocity"]
    if key.startswith("energy/"):
        return TOL["energy"]
    return TOL["position"]


@pytest.mark.parametrize("name, rotations", [("crank_pendulum", "material"),
                                             ("slider_crank", "spatial"),
                                             ("travel_displacement", "material"),
                                             ("rotation_motion", "spatial")])
def test_driven_mechanisms_equal_the_interpreted_path_in_every_dataset(
        tmp_path, monkeypatch, name, rotations):
    """600 steps of h = 2e-3, compiled and interpreted: a crank driven through 3.8 turns
    with a pendulum on its pin (the continuous joint angle counts the turns: it ends at
    24 rad), a rigid slider-crank driven through 3.8 turns (3 redundant rows dropped), a
    cart on a driven travel and a block on a displacement motion: every dataset of the two
    HDF5 files (tolerances above; the joints' angles, travels and reactions, the drive's
    among them, included), equal Newton iterations per step, no step handed back."""
    made = _runners_made(monkeypatch)
    files = {}
    for kernel in ("interpreted", "compiled"):
        deck = tmp_path / f"{kernel}.yaml"
        deck.write_text(DECKS[name].replace("ROT", rotations).replace("KERNEL", kernel))
        out = api.run(deck, output=tmp_path / f"{kernel}.h5")
        assert out.status == "completed" and out.steps == 601
        files[kernel] = _datasets(tmp_path / f"{kernel}.h5")
    assert len(made) == 1 and made[0].steps == 600 and made[0].handed_back == 0
    assert made[0].drives or made[0].turns      # the kernel took the motions' values
    a, b = files["interpreted"], files["compiled"]
    assert a.keys() == b.keys()
    ia, ib = a["steps/iterations"], b["steps/iterations"]
    differ = np.flatnonzero(ia != ib)
    assert differ.size <= 2 and np.all(np.abs(ia - ib)[differ] == 1)
    # there the run with fewer iterations stopped at a violation within a factor 2 below the
    # threshold
    fewer = np.where(ia < ib, a["steps/constraint_violation"],
                     b["steps/constraint_violation"])[differ]
    assert np.all((fewer <= CONSTRAINT_ROUNDOFF) & (fewer >= CONSTRAINT_ROUNDOFF / 2))
    same = np.ones(ia.size, dtype=bool)
    same[differ] = False
    for key in a:
        va, vb = np.asarray(a[key]), np.asarray(b[key])
        if va.dtype.kind not in "f" or key.startswith("steps/"):
            if key in ("steps/residual", "steps/increment", "steps/constraint_violation"):
                continue       # Newton's last residual/correction: round-off themselves
            if key in ("steps/iterations", "steps/factorizations"):
                va, vb = va[same], vb[same]
            assert np.array_equal(va, vb), key
            continue
        scale = max(np.abs(va).max(initial=0.0), 1e-300)
        assert np.abs(va - vb).max(initial=0.0) <= _tolerance(key) * scale, key
    assert b["steps/constraint_violation"].max() <= 1e-13
    if name == "crank_pendulum":
        # the drive followed through 3.8 turns: the pivot's continuous angle is 20 t
        angle, t = b["joints/pivot/angle"], b["steps/time"]
        assert angle[-1] == pytest.approx(24.0, abs=1e-12)
        np.testing.assert_allclose(angle, 20.0 * t, rtol=0, atol=1e-12)
        assert np.abs(b["joints/pivot/reaction"]).max() > 1.0   # the drive works


def _mid_run(text: str, rotations: str, steps: int = 40):
    """(system, settings, state after ``steps`` compiled steps, runner) of a deck."""
    deck = api.loads_deck(text.replace("ROT", rotations).replace("KERNEL", "compiled")
                          .replace("end: 1.2", f"end: {steps * 0.002!r}"))
    system = System(api.build_model(deck))
    settings = api.dynamic_settings(deck)
    assert compiled.ineligible(system, settings) is None
    state, _ = initial_dynamic_state(system, system.initial_state())
    end = solve_dynamic(system, state, settings)
    return system, settings, end, compiled.CompiledRunner(system, settings)


# the crank with its pin tilted and driven too (relative to the crank): a driven hinge
# between two nodes, so that every block of the angle's Hessian (AA, AB, BA, BB) is used
TILTED = CRANK.replace("pin: {type: hinge, nodes: [a, b], axis: [0, 1, 0]",
                       "pin: {type: hinge, nodes: [a, b], axis: [0.3, 1, 0.2]").replace(
    "  - {joint: pivot, angle: 1, function: spin}\n",
    "  - {joint: pivot, angle: 1, function: spin}\n"
    "  - {joint: pin, angle: 0.5, function: {expression: \"sin(3 * t)\"}}\n")


@pytest.mark.parametrize("name, joint, rotations", [
    ("crank_pendulum", 0, "material"), ("slider_crank", 0, "spatial"),
    ("tilted_pin", 1, "material")])
def test_driven_row_in_the_iteration_matrix_against_central_differences(name, joint,
                                                                        rotations):
    """The kernel's S, B and Phi with a driven hinge angle (to the ground; and between two
    nodes on a tilted axis), at an iterate turning the crank by ~2 rad, the driven joint's
    angle reference 2 pi behind (the row is the continuous angle), and multipliers far from
    equilibrium:

    - S = dr/dq and B = dPhi/dq by central differences along d <- d + (dx, T^-1 dtheta)
      (step 1e-6: truncation ~1e-12 |r'''|, round-off eps |r| / 1e-6 ~ 1e-7 of |S|, which
      carries M / (beta h^2) ~ 1e6; bound 1e-6 of max |S|; B bound 1e-7);
    - the driven row's own part, S(lam_angle) - S(0) (multiplier on the angle row alone:
      the inertia cancels exactly), against differences of r(lam_angle) - r(0) (step 1e-4:
      round-off ~ eps |r| / 1e-4, truncation ~ 1e-8 |f'''|; bound 1e-6 of its largest
      entry); its largest entry changed by 1e-3 of itself is rejected by that bound;
    - Phi of the angle row = (continuous angle) - f(t), B^T lambda = the forces, and the
      angle row's forces and Hessian against the interpreted System.evaluate (independent
      code: constraints/joints.py, hinge_angle_row and angle_hessian) to round-off."""
    from mecano_py.rotations import quat_from_rotvec, quat_multiply, quat_normalize

    system, settings, end, runner = _mid_run(TILTED if name == "tilted_pin" else DECKS[name],
                                             rotations)
    kernel = runner.kernel
    model = system.model
    n = model.n_nodes
    rows = system.rows
    r6 = int(np.flatnonzero((rows[:, 0] == joint) & (rows[:, 1] == 6))[0])
    rng = np.random.default_rng(5)
    d = rng.normal(scale=0.05, size=(n, 6))
    d[0, 3:] = 0.0
    axis = model.joints.frame_a[0][:, 0]
    d[0, 3:] = 2.0 * axis + 0.05 * rng.normal(size=3)
    d[model.fixed] = 0.0
    lam = end.multipliers + 30.0 * rng.normal(size=end.multipliers.size)
    zero = np.zeros_like(lam)
    only = np.where(np.arange(lam.size) == r6, lam, 0.0)
    jref = end.joint_angle - 2 * np.pi * (np.arange(runner.nj) == joint)
    t1 = end.time + settings.step
    runner.joint_arrays[9][:] = 0.0
    for j in np.flatnonzero(model.drive_function[:, 6] >= 0):     # the drives at t1
        f = model.functions[model.drive_function[j, 6]]
        row = np.flatnonzero((rows[:, 0] == j) & (rows[:, 1] == 6))[0]
        runner.joint_arrays[9][row] = model.drive_amplitude[j, 6] * float(f.value(t1))
    drive = runner.joint_arrays[9][r6]
    args = (end.x, end.q, end.velocity, end.acceleration, end.pseudo, settings.step,
            runner.params0, runner.model_arrays, runner.joint_arrays)
    r0, s0, phi0, b0, tinv = kernel.iterate_terms(d, lam, jref, *args)
    rz, sz, *_ = kernel.iterate_terms(d, zero, jref, *args)
    ro, so, *_ = kernel.iterate_terms(d, only, jref, *args)
    free = system.pattern.free

    num, bnum, anum = kernel_differences(kernel, d, tinv, lam, (only, zero), jref, args, free)
    s_free = s0[np.ix_(free, free)]
    assert np.abs(s_free - num).max() <= 1e-6 * np.abs(s_free).max()
    assert np.abs(b0[:, free] - bnum).max() <= 1e-7
    assert np.abs(b0[r6, free]).max() > 0.5          # the angle row is in B
    own = (so - sz)[np.ix_(free, free)]
    assert np.abs(own).max() > 1.0                   # ... and its Hessian in S
    assert np.abs(own - anum).max() <= 1e-6 * np.abs(own).max()
    i, j = np.unravel_index(np.argmax(np.abs(own)), own.shape)
    bad = own.copy()
    bad[i, j] *= 1.0 + 1e-3
    assert np.abs(bad - anum).max() > 1e-6 * np.abs(own).max()
    np.testing.assert_allclose((r0 - rz)[free], b0[:, free].T @ lam, rtol=0,
                               atol=1e-12 * np.abs(r0).max())
    # the interpreted rows, forces and Hessian at the iterate's configuration (static
    # evaluation at t1: the inertia is not in it; the joints' part is its difference)
    st = end.copy()
    st.x = end.x + d[:, :3]
    st.q = quat_normalize(quat_multiply(end.q, quat_from_rotvec(d[:, 3:])))
    st.joint_angle = jref
    st.multipliers = only
    ev = system.evaluate(st, t1)
    st.multipliers = zero
    ev0 = system.evaluate(st, t1)

    def dense(m):
        return np.asarray(m.toarray() if hasattr(m, "toarray") else m)

    k_own = dense(ev.tangent) - dense(ev0.tangent)
    # round-off of the sums inertia + joints: eps |S| (|S| ~ 1e6 here)
    assert np.abs(own - k_own).max() <= 2e-15 * np.abs(s_free).max()
    np.testing.assert_allclose((ro - rz)[free], (ev.internal - ev0.internal)[free], rtol=0,
                               atol=2e-15 * np.abs(r0).max())
    np.testing.assert_allclose(phi0, ev.constraint, rtol=0, atol=1e-14)
    np.testing.assert_allclose(b0[:, free], dense(ev.constraint_jacobian), rtol=0, atol=1e-14)
    # the row is the continuous angle minus the drive: past a turn, not wrapped
    assert phi0[r6] == pytest.approx(ev.joint_angle[joint] - drive, abs=1e-14)
    assert abs(ev.joint_angle[joint] - jref[joint]) <= np.pi


def test_which_motions_the_kernel_runs():
    """Driven angles and travels, node displacements and node rotations run compiled;
    `equal` motions (a frame fixed in the global frame) stay interpreted, and
    `kernel: compiled` on them is an OptionError naming why."""
    def system_of(text):
        deck = api.loads_deck(text)
        return System(api.build_model(deck)), api.dynamic_settings(deck), deck

    for text in DECKS.values():
        system, settings, _ = system_of(text.replace("ROT", "material")
                                        .replace("KERNEL", "auto"))
        assert compiled.ineligible(system, settings) is None
    equal = TRAVEL.replace("ROT", "material").replace("KERNEL", "compiled").replace(
        "end: 1.2", "end: 0.01").replace(
        "motions:\n", "motions:\n  - {equal: [cart, block], direction: [0, 0, 1]}\n")
    system, settings, _ = system_of(equal)
    state, _ = initial_dynamic_state(system, system.initial_state())
    with pytest.raises(OptionError, match="compiled cannot be used: .*global frame"):
        solve_dynamic(system, state, settings)


def test_a_driven_step_handed_back_realigns_the_drive_values(monkeypatch):
    """The kernel is given no Newton iteration on the steps after 5, 6 and 300 steps (it
    fails them: each is handed back and redone by the interpreted time_step, in the middle
    of a chunk); the kernel resumes with the drive values of the following steps' times,
    and the run ends where the interpreted one does (bounds of the dataset test), with the
    driven angle at 20 t."""
    failing = {5, 6, 300}
    made = []
    init = compiled.CompiledRunner.__init__

    class Kernel:
        def __init__(self, real):
            self.real = real

        def run_steps(self, count, step, n_steps, done, *args):
            args = list(args)
            if done in failing:
                nw = list(args[6])
                nw[3] = 0.0              # max_iterations: the step fails
                args[6] = tuple(nw)
                return self.real.run_steps(1, step, n_steps, done, *args)
            count = min([count, *(f - done for f in failing if f > done)])
            return self.real.run_steps(count, step, n_steps, done, *args)

    def patched(self, system, settings):
        init(self, system, settings)
        self.kernel = Kernel(self.kernel)
        made.append(self)

    monkeypatch.setattr(compiled.CompiledRunner, "__init__", patched)
    ends = {}
    for kernel in ("interpreted", "compiled"):
        deck = api.loads_deck(CRANK.replace("ROT", "spatial").replace("KERNEL", kernel)
                              .replace("end: 1.2", "end: 0.8"))
        system = System(api.build_model(deck))
        state, _ = initial_dynamic_state(system, system.initial_state())
        ends[kernel] = solve_dynamic(system, state, api.dynamic_settings(deck))
    assert made[0].handed_back == len(failing) and made[0].steps == 400 - len(failing)
    a, b = ends["interpreted"], ends["compiled"]
    assert b.time == a.time == pytest.approx(0.8) and b.joint_angle[0] == pytest.approx(
        16.0, abs=1e-12)
    for f, tol in (("x", 1e-12), ("q", 1e-12), ("joint_angle", 1e-12), ("velocity", 1e-10),
                   ("multipliers", 1e-7), ("acceleration", 1e-7)):
        va, vb = getattr(a, f), getattr(b, f)
        assert np.abs(va - vb).max() <= tol * max(1.0, np.abs(va).max()), f
