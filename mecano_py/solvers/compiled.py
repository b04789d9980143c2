"""The compiled (numba) time step of small rigid-body models: eligibility, choice, chunked runs.

``solve_dynamic`` (solvers/dynamic.py) asks :func:`compiled_runner` once per run; when it
returns a runner, the steps are taken by the numba loop of solvers/compiled_kernel.py in
chunks, and every stored step is handed to ``on_step`` as the interpreted path does (a
State and an Evaluation carrying what the recorder reads). A step whose Newton solve fails
in the kernel is handed back: the interpreted ``time_step`` redoes it with its halving, and
the kernel resumes from the state it reaches.

The model class (anything else runs interpreted; :func:`ineligible` names why):
- every node carries a rigid body (mass > 0, inertia about the node positive definite; a
  centre-of-mass offset is allowed), and nothing else: no beams, springs, attached nodes;
- loads: constant gravity only (no nodal loads, no time functions on gravity);
- supports, and joints of every kind to the ground or between nodes; drives of a joint's
  hinge angle or travel, node displacement and node rotation motions (their time functions
  are evaluated here, vectorised over a chunk's step times, and handed to the kernel: the
  drive values amplitude f(t_{n+1}) per row, the rotations exp(f v) of turning grounds); no
  `equal` motions (frames fixed in the global frame);
- fixed steps of the generalized-alpha family (``IntegratorParams``), material or spatial
  rate relations; Newton with ``jacobian: full``; a dense iteration matrix (small models).

The knob: ``analysis.integrator.kernel`` = ``auto`` (default) | ``interpreted`` |
``compiled``. ``compiled`` raises an OptionError naming why it cannot be used. ``auto``
takes the kernel when numba imports, the model qualifies, the run has at least
AUTO_MIN_STEPS steps (importing numba and loading the cached machine code cost ~0.5 s) and
the kernels are in numba's cache (compiling them costs ~50 s: :func:`warm_up`). The
environment variable ``MECANO_KERNEL`` overrides ``auto``: ``interpreted``, or
``compiled`` (the kernel wherever the model qualifies, never an error). Measurements:
docs/theory.md, "Compiled time step".
"""

from __future__ import annotations

import os
import sys

import numpy as np

from mecano_py.errors import OptionError

KERNELS = ("auto", "interpreted", "compiled")
#: fewest steps for which ``auto`` takes the kernel: it saves ~1 ms per step, and importing
#: numba with the cached kernels costs ~0.4 s (measured: docs/performance.md)
AUTO_MIN_STEPS = 2000
AUTO_ENABLED = True
CHUNK = 256          # steps per kernel call (the per-step outputs of one chunk are kept)
#: the joint kinds the kernel runs, by name: every kind of constraints/joints.py KINDS (each
#: tested against the interpreted path in tests/unit/test_compiled_step.py)
COMPILED_JOINTS = ("rigid", "spherical", "hinge", "cylindrical", "prismatic", "universal")
#: the hidden joints of node motions the kernel runs (model.py, _joints): (locked
#: translations, rotation mode) of a `displacement` (its travel driven) and of a `rotation`
#: (a turning ground frame, all rotations locked)
MOTION_JOINTS = {"displacement": ((False, False, False), 0),
                 "rotation": ((False, False, False), 2)}


def ineligible(system, settings) -> str | None:
    """Why the compiled step cannot run this model and settings (None: it can)."""
    from mecano_py.functions import ConstantFunction
    from mecano_py.solvers.dynamic import DynamicSettings

    model = system.model
    n = model.n_nodes
    if not isinstance(settings, DynamicSettings):
        return "it runs fixed steps only (not error-controlled ones)"
    if settings.newton.jacobian != "full":
        return f"it needs `jacobian: full` (not `{settings.newton.jacobian}`)"
    if model.n_elements or model.groups:
        return "the model has beam elements"
    if model.springs is not None:
        return "the model has springs or dampers"
    if model.element_mass is not None:
        return "the model has consistent beam mass"
    if model.attached_node.size:
        return "the model has nodes attached to rigid bodies"
    if model.loads.size:
        return "the model has nodal loads (only constant gravity is supported)"
    ni = model.inertia
    if n == 0 or ni.size != n or not np.array_equal(ni.node, np.arange(n)):
        return "not every node carries a rigid body"
    if np.any(ni.mass <= 0):
        return "a node has no mass"
    try:
        if np.any(np.linalg.eigvalsh(0.5 * (ni.inertia + np.swapaxes(ni.inertia, 1, 2)))
                  <= 0):
            return "a node's inertia is not positive definite"
    except np.linalg.LinAlgError:
        return "a node's inertia is not positive definite"
    if model.gravity:
        for _, f in model.gravity:
            if type(model.functions[f]) is not ConstantFunction:
                return "gravity varies in time"
        w = model.weight
        if w.size and (w.size != n or not np.array_equal(w.node, np.arange(n))):
            return "gravity acts on nodes without a rigid body"
    g = model.joints
    if g is not None and g.size:
        if g.global_frame is not None and np.any(g.global_frame):
            return "a joint frame is fixed in the global frame (an `equal` motion)"
        from mecano_py.constraints.joints import KINDS  # here: only models with joints

        known = {KINDS[name] for name in COMPILED_JOINTS} | set(MOTION_JOINTS.values())
        kinds = {(tuple(bool(b) for b in lock), int(mode))
                 for lock, mode in zip(g.lock_u, g.rot_mode, strict=True)}
        if not kinds <= known:
            return "the model has a joint kind the kernel does not know"
    if not system.dense:
        return "the model is too large for the dense kernel"
    return None


def requested_kernel(settings) -> str:
    """The kernel asked for: the deck's ``integrator.kernel``, with MECANO_KERNEL overriding
    ``auto``: ``interpreted``, or ``compiled`` as "prefer" (the kernel wherever the model
    qualifies and numba imports, whatever the run's length and the cache; never an error,
    so that the variable set for A/B timings does not stop runs the kernel cannot take)."""
    mode = getattr(getattr(settings, "integrator", None), "kernel", "auto") or "auto"
    env = os.environ.get("MECANO_KERNEL", "").strip().lower()
    if mode == "auto" and env:
        if env not in KERNELS:
            raise OptionError(f"MECANO_KERNEL=`{env}`: valid values are "
                              f"{', '.join(KERNELS)}")
        mode = "prefer" if env == "compiled" else env
    return mode


def _kernel_module():
    """solvers/compiled_kernel.py (imports numba). Where the package folder is not writable
    numba caches in its user-wide folder; where no cache folder can be made at all, the
    kernels are compiled in a temporary folder."""
    try:
        from mecano_py.solvers import compiled_kernel
    except RuntimeError as exc:         # numba: "cannot cache function ...: no locator"
        if "cache" not in str(exc):
            raise
        import tempfile

        import numba

        numba.config.CACHE_DIR = os.path.join(tempfile.gettempdir(), "mecano-numba-cache")
        sys.modules.pop("mecano_py.solvers.compiled_kernel", None)
        from mecano_py.solvers import compiled_kernel
    return compiled_kernel


def numba_missing() -> str | None:
    """Why numba cannot be used (None: it imports)."""
    try:
        import numba  # noqa: F401
    except ImportError as exc:     # also a broken install (llvmlite missing)
        return f"numba is not installed ({exc}); install the `fast` extra: " \
               "pip install 'mecano_py[fast]'"
    return None


def compiled_runner(system, state, settings, steps: int):
    """A :class:`CompiledRunner` when the compiled step is to run (see the module's text),
    else None. Raises OptionError for ``kernel: compiled`` that cannot be honoured."""
    mode = requested_kernel(settings)
    if mode == "interpreted":
        return None
    reason = ineligible(system, settings)
    if reason is None and any(h is not None for h in state.histories):
        reason = "the state carries beam histories"
    if mode == "compiled":
        missing = numba_missing()
        if reason is not None or missing is not None:
            raise OptionError(f"analysis.integrator.kernel: compiled cannot be used: "
                              f"{reason or missing}")
        return CompiledRunner(system, settings)
    if mode == "prefer":
        return None if reason is not None or numba_missing() is not None else \
            CompiledRunner(system, settings)
    if not AUTO_ENABLED or reason is not None or steps < AUTO_MIN_STEPS \
            or not cache_warm() or numba_missing() is not None:
        return None
    return CompiledRunner(system, settings)


def _cache_folders() -> list[str]:
    """Where numba keeps the kernels' machine code: the package folder's __pycache__, the
    NUMBA_CACHE_DIR, the temporary fallback of :func:`_kernel_module`."""
    import tempfile

    here = os.path.dirname(os.path.abspath(__file__))
    out = [os.path.join(here, "__pycache__"),
           os.path.join(tempfile.gettempdir(), "mecano-numba-cache")]
    if os.environ.get("NUMBA_CACHE_DIR"):
        out.append(os.environ["NUMBA_CACHE_DIR"])
    return out


def cache_warm() -> bool:
    """True when the compiled kernels are in numba's cache (loading them costs ~0.4 s;
    compiling them ~50 s, which ``auto`` never pays: :func:`warm_up` or one run with
    ``kernel: compiled`` fills the cache)."""
    # an index older than the kernel's source is stale: numba would compile again
    source = os.path.join(os.path.dirname(os.path.abspath(__file__)), "compiled_kernel.py")
    made = os.path.getmtime(source)
    for folder in _cache_folders():
        for root, _, files in os.walk(folder):
            if any(f.startswith("compiled_kernel.run_steps-") and f.endswith(".nbi")
                   and os.path.getmtime(os.path.join(root, f)) >= made for f in files):
                return True
    return False


def warm_up() -> float:
    """Compile the kernels (or load them from the cache) on a one-body model; returns the
    seconds it took. After it, ``kernel: auto`` can take the compiled step."""
    import time
    from dataclasses import replace

    from mecano_py import api
    from mecano_py.assembly import System
    from mecano_py.solvers.dynamic import initial_dynamic_state

    start = time.perf_counter()
    deck = api.loads_deck(_WARM_DECK)
    system = System(api.build_model(deck))
    state, _ = initial_dynamic_state(system, system.initial_state())
    settings = api.dynamic_settings(deck)
    for spatial in (False, True):
        spec = replace(settings, integrator=replace(settings.integrator, spatial=spatial))
        CompiledRunner(system, spec).advance(state, 0, 2, 0, 0.0, 0, None)
    return time.perf_counter() - start


_WARM_DECK = """mecano: 1
nodes: {a: [0, 1, 0]}
rigid_bodies: {body: {node: a, mass: 1, inertia: [1, 2, 3]}}
joints: {pivot: {type: spherical, nodes: [ground, a], point: [0, 0, 0]}}
loads: [{gravity: [0, 0, -9.81]}]
analysis: {type: dynamic, end: 0.002, step: 0.001}
"""


class CompiledRunner:
    """The model and settings in the kernel's arrays; :meth:`advance` runs steps."""

    def __init__(self, system, settings) -> None:
        from mecano_py.solvers.newton import _model_weights

        self.kernel = _kernel_module()
        self.system = system
        self.settings = settings
        model = system.model
        n = model.n_nodes
        self.n = n
        p = settings.integrator
        self.params0 = (float(p.alpha_m), float(p.alpha_f), float(p.beta), float(p.gamma),
                        1.0 if p.spatial else 0.0)
        ni = model.inertia
        self.gravity = system.gravity(0.0)
        wm, ws = np.zeros(n), np.zeros((n, 3))
        self.with_weight = bool(model.gravity and model.weight.size)
        if self.with_weight:
            wm[model.weight.node] = model.weight.mass
            ws[model.weight.node] = model.weight.first_moment
        self.model_arrays = (np.ascontiguousarray(ni.mass, dtype=float),
                             np.ascontiguousarray(ni.first_moment, dtype=float),
                             np.ascontiguousarray(ni.inertia, dtype=float), wm, ws,
                             np.ascontiguousarray(self.gravity, dtype=float))
        g = model.joints
        rows = np.ascontiguousarray(system.rows if g is not None else np.zeros((0, 2)),
                                    dtype=np.int64)
        if g is not None and g.size:
            phi0 = np.zeros((g.size, 3)) if g.phi0 is None else np.ascontiguousarray(
                g.phi0[:, :3], dtype=float)
            self.joint_arrays = (np.ascontiguousarray(g.nodes[:, 0], dtype=np.int64),
                                 np.ascontiguousarray(g.nodes[:, 1], dtype=np.int64),
                                 np.ascontiguousarray(g.frame_a, dtype=float),
                                 np.ascontiguousarray(g.frame_b, dtype=float),
                                 np.ascontiguousarray(g.offset_a, dtype=float),
                                 np.ascontiguousarray(g.offset_b, dtype=float), phi0, rows,
                                 np.ascontiguousarray(g.rot_mode, dtype=np.int64),
                                 np.zeros(rows.shape[0]),
                                 np.repeat(np.eye(3)[None], g.size, axis=0))
            self.nj = g.size
        else:
            e = np.zeros(0, dtype=np.int64)
            self.joint_arrays = (e, e.copy(), np.zeros((0, 3, 3)), np.zeros((0, 3, 3)),
                                 np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), rows,
                                 e.copy(), np.zeros(0), np.zeros((0, 3, 3)))
            self.nj = 0
        self._motions(system, rows)
        self.joints = g is not None
        self.nc = int(rows.shape[0])
        nw = settings.newton
        self.newton = (float(nw.tolerance), float(nw.increment_tolerance),
                       float(nw.constraint_tolerance), float(nw.max_iterations),
                       1.0 if nw.line_search else 0.0, float(nw.max_backtracks),
                       float(nw.max_rotation_step))
        self.free = np.ascontiguousarray(system.pattern.free, dtype=np.int64)
        self.fixed = np.ascontiguousarray(model.fixed, dtype=np.bool_)
        r_w, d_w, d_scale = _model_weights(model)
        self.weights = (np.array(r_w, dtype=float), np.array(d_w, dtype=float),
                        np.array(d_scale, dtype=float))
        # per constraint row: the violation's divisor, and the joint of a driven hinge-angle
        # row (-1 elsewhere), whose round-off test is relative to the angle (newton.py)
        self.divisor = np.array([np.where(rows[:, 1] < 3, model.length_scale, 1.0),
                                 np.where(rows[:, 1] == 6, rows[:, 0], -1)], dtype=float
                                ).reshape(2, -1)
        m = model.n_elements
        self._empty = (np.zeros((m, 6)), np.zeros((m, 6)), np.zeros(m))
        self.steps = 0          # steps the kernel took
        self.handed_back = 0    # steps it handed back to the interpreted path

    def _motions(self, system, rows: np.ndarray) -> None:
        """The drives (constraint row, amplitude, function) and rotation motions (joint,
        rotation vector, function) whose values the kernel takes per step."""
        model = system.model
        self.drives = []
        self.turns = []
        if model.joints is None or not model.joints.size:
            return
        if model.drive_function is not None:
            where = {(int(j), int(r)): i for i, (j, r) in enumerate(rows)}
            for j, r in np.argwhere(model.drive_function >= 0):
                if (int(j), int(r)) in where:       # (a row dropped as redundant: not solved)
                    self.drives.append((where[(int(j), int(r))],
                                        float(model.drive_amplitude[j, r]),
                                        model.functions[model.drive_function[j, r]]))
        if model.turn_function is not None:
            for j in np.flatnonzero(model.turn_function >= 0):
                self.turns.append((int(j), np.asarray(model.turn_vector[j], dtype=float),
                                   model.functions[model.turn_function[j]]))

    def motion_values(self, t: float, done: int, count: int) -> tuple:
        """(times, drive values, ground rotations) at the ends of the next ``count`` steps
        from time ``t`` (step ``done``), for run_steps: the times as the step loop makes
        them (t_prev + min(h, target - t_prev)); the drives' amplitude f(t) per constraint
        row (the interpreted System._constraints' values) and exp(f(t) v) of the rotation
        motions' grounds (System.joint_group's), each function evaluated on all the times
        at once. Empty arrays where the model has none."""
        if not self.drives and not self.turns:
            return self._no_motion
        h = float(self.settings.step)
        # every step but the first starts on the grid (the loop sets t = target): the same
        # float operations as run_steps', elementwise
        target = np.arange(done + 1, done + count + 1, dtype=np.int64) * h
        start = np.concatenate([[float(t)], target[:-1]])
        times = start + np.minimum(h, target - start)
        values = np.zeros((count if self.drives else 0, self.nc))
        for r, amplitude, func in self.drives:
            values[:, r] = amplitude * _on_times(func, times)
        turned = np.zeros((count if self.turns else 0, self.nj, 3, 3))
        if self.turns:
            from mecano_py.rotations import exp as so3_exp

            turned[:] = np.eye(3)
            for j, vector, func in self.turns:
                turned[:, j] = so3_exp(vector[None, :] * _on_times(func, times)[:, None])
        return times, values, turned

    @property
    def _no_motion(self) -> tuple:
        return np.zeros(0), np.zeros((0, self.nc)), np.zeros((0, self.nj, 3, 3))

    def _new_rec(self, c: int) -> tuple:
        """Per-step outputs of a chunk of ``c`` steps (fresh arrays: the States and
        Evaluations handed out are views of them)."""
        n, k, nc = self.n, self.nj, self.nc
        e = np.empty
        return (e(c), e(c), e(c, dtype=np.int64), e(c), e(c),
                e((c, self.settings.newton.max_iterations + 1)), e(c, dtype=np.int64),
                e((c, n, 3)), e((c, n, 4)), e((c, n, 6)), e((c, n, 6)), e((c, n, 6)),
                e((c, nc)), e((c, k)), e((c, 6 * n)), e((c, 6 * n)), e((c, k, 12)),
                e((c, nc)), e((c, k)), e((c, n, 6)), e((c, n, 3, 3)))

    def advance(self, state, done: int, n_steps: int, index: int, force_scale: float,
                unreported: int, on_step):
        """Steps from ``state`` (step ``done``) until ``n_steps`` or a step the kernel
        cannot converge; ``on_step`` for every stored step. Returns (state, done, index,
        force_scale, unreported) as solve_dynamic keeps them."""
        from mecano_py.solvers.newton import _cache

        counter = _cache(self.system)

        settings = self.settings
        every = settings.output_every
        cls = type(state)
        x = np.array(state.x, dtype=float)
        q = np.array(state.q, dtype=float)
        v = np.array(state.velocity, dtype=float)
        vd = np.array(state.acceleration, dtype=float)
        a = np.array(state.pseudo, dtype=float)
        lam = np.zeros(self.nc) if state.multipliers is None else np.array(
            state.multipliers, dtype=float)
        jang = np.zeros(self.nj) if state.joint_angle is None else np.array(
            state.joint_angle, dtype=float)
        t = float(state.time)
        last = None      # the State of the last step taken, when stored
        took = 0
        moved = False
        while done < n_steps:
            count = min(CHUNK, n_steps - done)
            rec = self._new_rec(count)
            took, ok = self.kernel.run_steps(
                count, float(settings.step), n_steps, done, t, force_scale,
                (x, q, v, vd, a, lam, jang), self.params0, self.model_arrays,
                self.joint_arrays, self.newton, self.free, self.fixed, *self.weights,
                self.divisor, rec, self.motion_values(t, done, count))
            took = int(took)
            self.steps += took
            moved = moved or took > 0
            if took:
                last = None
            if took:
                its = rec[2][:took].astype(np.int64)
                within = np.cumsum(its)    # factorisations: one per Newton iteration
                before = counter.factorizations
                counter.factorizations = before + int(within[-1])
                numbers = np.arange(done + 1, done + took + 1)
                kept = (np.flatnonzero((numbers % every == 0) | (numbers == n_steps))
                        if on_step is not None else np.zeros(0, dtype=np.int64))
                # iterations since the previous stored step (this one's included)
                total = within + unreported
                attempts = np.diff(np.concatenate([[0], total[kept]]))
                unreported = int(total[-1] - (total[kept[-1]] if kept.size else 0))
                if kept.size:
                    block = StepBlock(self, cls, rec, kept, np.arange(index + 1,
                                      index + 1 + kept.size), numbers[kept], attempts)
                    block.factorizations_before = int(within[-1])   # taken with the chunk,
                    block.factorizations_at = within[kept]          # up to each stored step
                    index += int(kept.size)
                    sink = getattr(on_step, "block", None)
                    if sink is not None:      # the chunk's stored steps at once
                        sink(block)
                        if kept[-1] == took - 1:
                            last = block.state(kept.size - 1)
                    else:                     # one by one, each when its count is reached
                        for i in range(kept.size):
                            counter.factorizations = before + int(within[kept[i]])
                            st, ev, record = block.step(i)
                            on_step(st, ev, record)
                            if kept[i] == took - 1:
                                last = st
                        counter.factorizations = before + int(within[-1])
                done += took
                force_scale = float(rec[1][took - 1])
                t = float(rec[0][took - 1])
            if not ok:
                self.handed_back += 1
                break
        # the state the run goes on from: the last step's (the stored object itself)
        if last is not None:
            state = last
        elif moved:
            st = cls(t, x.copy(), q.copy(), [], v.copy(), vd.copy(), a.copy(),
                     multipliers=lam.copy() if self.joints else None,
                     joint_angle=jang.copy() if self.joints else None)
            st.step, st.carry = done, {"force_scale": force_scale}
            state = st
        return state, done, index, force_scale, unreported


def _on_times(func, times: np.ndarray) -> np.ndarray:
    """f(t) for every time of ``times`` (one vectorised call; one call per time where the
    function does not keep the shape)."""
    out = np.asarray(func.value(times), dtype=float)
    if out.shape != times.shape:
        out = np.array([float(func.value(float(t))) for t in times])
    return out


class StepBlock:
    """The stored steps of one chunk of compiled steps, as arrays (views of the chunk's own
    arrays, never written again): what ``on_step.block`` receives instead of one call per
    step. ``len`` stored steps; ``state(i)``, ``evaluation(i)``, ``record(i)`` and ``step(i)``
    = (state, evaluation, record) make the objects ``on_step`` would have received."""

    def __init__(self, runner: CompiledRunner, state_type, rec: tuple, kept: np.ndarray,
                 indices: np.ndarray, numbers: np.ndarray, attempts: np.ndarray) -> None:
        (r_time, _, r_it, r_res, r_inc, r_hist, r_nh, r_x, r_q, r_v, r_vd, r_a, r_lam,
         r_jang, r_int, r_ext, r_jf, r_phi, r_trav, r_gf, r_rot) = rec
        self.runner, self.state_type = runner, state_type
        self.time, self.iterations = r_time[kept], r_it[kept]
        self.residual, self.increment = r_res[kept], r_inc[kept]
        self.history, self.history_length = r_hist[kept], r_nh[kept]
        self.x, self.q, self.velocity = r_x[kept], r_q[kept], r_v[kept]
        self.acceleration, self.pseudo = r_vd[kept], r_a[kept]
        self.multipliers, self.joint_angle = r_lam[kept], r_jang[kept]
        self.internal, self.external = r_int[kept], r_ext[kept]
        self.joint_force, self.constraint, self.travel = r_jf[kept], r_phi[kept], r_trav[kept]
        self.gravity_force, self.rotation = r_gf[kept], r_rot[kept]
        self.force_scale = rec[1][kept]
        self.index, self.number, self.attempts = indices, numbers, attempts

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def state(self, i: int):
        """The State of stored step ``i`` (its step count and carry-over set)."""
        joints = self.runner.joints
        st = self.state_type(float(self.time[i]), self.x[i], self.q[i], [], self.velocity[i],
                             self.acceleration[i], self.pseudo[i],
                             multipliers=self.multipliers[i] if joints else None,
                             joint_angle=self.joint_angle[i] if joints else None)
        st.step, st.carry = int(self.number[i]), {"force_scale": float(self.force_scale[i])}
        return st

    def evaluation(self, i: int, state=None):
        """The Evaluation of stored step ``i`` (what the recorder reads) at ``state``."""
        from mecano_py.assembly import Evaluation

        runner = self.runner
        internal, external = self.internal[i], self.external[i]
        strain, resultant, energy = runner._empty
        ev = Evaluation(internal - external, internal, external, None, strain, resultant,
                        energy, [], runner.gravity)
        ev.rotation = self.rotation[i]
        ev.rotation_of = None if state is None else state.q
        ev.gravity_force = self.gravity_force[i] if runner.with_weight else None
        if runner.joints:
            ev.joint_force = self.joint_force[i]
            ev.constraint = self.constraint[i]
            ev.joint_angle = self.joint_angle[i].copy()
            ev.joint_travel = self.travel[i]
            ev.constraint_rows = runner.system.rows
        return ev

    def record(self, i: int, factorizations: int = 0):
        """The StepRecord of stored step ``i``."""
        from mecano_py.solvers.static import StepRecord

        nh = int(self.history_length[i])
        return StepRecord(int(self.index[i]), float(self.time[i]), self.runner.settings.step,
                          int(self.iterations[i]), float(self.residual[i]),
                          float(self.increment[i]), True, 0,
                          tuple(self.history[i, :nh].tolist()), int(self.attempts[i]),
                          factorizations=int(factorizations))

    def records(self, factorizations) -> list:
        """The StepRecords of all stored steps (``record(i, factorizations[i])`` each),
        made from Python numbers taken out of the arrays at once."""
        from mecano_py.solvers.static import StepRecord

        h = self.runner.settings.step
        histories = self.history.tolist()
        return [StepRecord(index, time, h, its, res, inc, True, 0, tuple(hist[:nh]), tried,
                           factorizations=count)
                for index, time, its, res, inc, hist, nh, tried, count in zip(
                    self.index.tolist(), self.time.tolist(), self.iterations.tolist(),
                    self.residual.tolist(), self.increment.tolist(), histories,
                    self.history_length.tolist(), self.attempts.tolist(),
                    np.asarray(factorizations).tolist(), strict=True)]

    def step(self, i: int) -> tuple:
        """(state, evaluation, record) of stored step ``i``, as ``on_step`` receives them."""
        st = self.state(i)
        return st, self.evaluation(i, st), self.record(i)


__all__ = ["AUTO_MIN_STEPS", "KERNELS", "CompiledRunner", "StepBlock", "cache_warm",
           "compiled_runner", "ineligible", "requested_kernel", "warm_up"]
