"""Why a mechanism stops or changes branch: the spectrum of the constraint Jacobian B.

Both checks work on B̃, the constraint Jacobian B (rows: joint and drive equations, columns:
free dofs) made dimensionless (translational rows divided by the model size L, translation
columns multiplied by L) with every row scaled to unit length, split into blocks of rows
that share no column (B̃ is block diagonal over them). Its singular
values σ_1 >= ... >= σ_c measure how independent the equations are; ρ = σ_c / σ_1 is 1 for
orthogonal rows and 0 when they become dependent (rank lost: a locked or singular linkage).
The left singular vector u of σ_c is a set of joint forces in equilibrium by themselves (a
self-stress): its large entries name the joints and drives that become dependent.

- :func:`explain_failure`: called only when Newton has failed for good. It returns a
  clause naming the joints and drives when (a) ρ <= SINGULAR at the last converged state or
  at the failed iterate, or (b) extrapolated from the last two converged states, ρ reaches
  zero within the failed increment (ρ² falls linearly with the load level towards a dead
  point, ρ itself towards a crossing of branches), or (c) without a previous state
  (dynamics) ρ <= NEAR_ALONE at the state reached. A drive whose removal leaves the other
  equations independent "asks for a position the linkage cannot reach" (a dead point of the
  driven coordinate); otherwise "the mechanism locks". It never raises: on any trouble it
  returns "" and the old message stands.
- :class:`BranchMonitor`: during a static analysis, ρ of every converged increment (the
  eigenvalues of the Gram matrix B̃ B̃ᵀ of each block of coupled rows: small problems). A
  deep local minimum (a V: ρ_k <= DIP_RATIO of both neighbours and <= DIP_LEVEL) is a
  singular configuration passed
  between increments k - 1 and k + 1 (a change point, where two branches of the linkage
  meet). With u, v the singular vectors at the minimum, s_j = uᵀ B̃_j v changes sign along
  a branch that goes through the singular point and keeps its sign when the solution moves
  to the other branch (the scalar picture: f = x (x - λ) has f_x = -λ on x = 0 and +λ on
  x = λ). A kept sign is warned about, naming the increment, the load level and the joints.

The determinant of the saddle-point iteration matrix is no test here: for a mechanism whose
drives fix every dof (B square) det [[K, Bᵀ], [B, 0]] = ±det(B)² never changes sign, and in
general a rank loss of B is a double root of it.
"""

from __future__ import annotations

import logging
import math

import numpy as np

log = logging.getLogger(__name__)

SINGULAR = 1e-6       # ρ below which the equations are dependent to round-off
NEAR = 0.05           # ρ below which a dependence is "near" (extrapolation, dips)
NEAR_ALONE = 0.01     # ρ of the state reached that names the joints without a trend
DIP_RATIO = 0.5       # a dip: ρ_k at most this share of both neighbours
DIP_LEVEL = NEAR      # ... and at most this
SHARE = 0.3           # a row is named when |u_i| >= SHARE max |u|
MONITOR_MAX_BLOCK = 300  # rows of a coupled block beyond which the monitor stops (cost c^3)
FAILURE_MAX_BLOCK = 2000  # ... and the failure diagnosis skips the block
DENSE_ENTRIES = 2_000_000   # B̃ smaller than this is sliced dense (faster than sparse)
MAX_EVENTS = 5           # branch changes warned about, the rest counted


# --- the scaled Jacobian and its spectrum ----------------------------------------------------

def scaled_jacobian(system, ev) -> tuple | None:
    """(B̃ as CSR (c, free), rows (c, 2)) at an evaluation (dimensionless); None without
    constraint rows."""
    b = ev.constraint_jacobian
    rows = ev.constraint_rows
    if b is None or rows is None or b.shape[0] == 0:
        return None
    import scipy.sparse as sp

    # a copy as canonical CSR (small systems hold B dense)
    b = b.tocsr(copy=True) if sp.issparse(b) else sp.csr_matrix(np.asarray(b))
    b.sum_duplicates()
    length = float(system.model.length_scale)
    row_of = np.repeat(np.arange(b.shape[0]), np.diff(b.indptr))
    free = system.pattern.free[b.indices]
    b.data = b.data * np.where(rows[row_of, 1] < 3, 1.0 / length, 1.0) * np.where(
        free % 6 < 3, length, 1.0)
    norms = np.sqrt(np.bincount(row_of, weights=b.data * b.data, minlength=b.shape[0]))
    b.data = b.data / np.where(norms > 0, norms, 1.0)[row_of]
    return b, rows


_COMPONENTS: dict = {}    # sparsity pattern of B̃ -> its blocks (a run keeps one pattern)


def components(b) -> list[np.ndarray]:
    """Groups of rows of B̃ that share columns (directly or through others): B̃ is block
    diagonal over them, so its singular values are those of the blocks. Keeps every dense
    problem small (LAPACK on small blocks, and no threads that a loaded machine stalls)."""
    key = (b.shape, b.indptr.tobytes(), b.indices.tobytes())
    got = _COMPONENTS.get(key)
    if got is not None:
        return got
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    pattern = sp.csr_matrix((np.ones(b.nnz), b.indices, b.indptr), shape=b.shape)
    n, labels = connected_components(pattern @ pattern.T, directed=False)
    order = np.argsort(labels, kind="stable")
    blocks = np.split(order, np.flatnonzero(np.diff(labels[order])) + 1) if n else []
    out = [(rows, np.unique(b[rows].indices)) for rows in blocks]
    if len(_COMPONENTS) > 8:
        _COMPONENTS.clear()
    _COMPONENTS[key] = out
    return out


class Spectrum:
    """Singular values of B̃ (descending, ``sigma``); with ``vectors`` the left singular
    vector ``u`` (c,) of the smallest; ``block``: the rows of the block it belongs to."""

    def __init__(self, b, max_block: int | None = None, vectors: bool = True) -> None:
        c = b.shape[0]
        sigmas, best = [], (math.inf, None, None)
        self.too_large = False
        whole = b.toarray() if b.shape[0] * b.shape[1] <= DENSE_ENTRIES else None
        for rows, cols in components(b):
            if max_block is not None and rows.size > max_block:
                self.too_large = True
                continue
            dense = (b[rows][:, cols].toarray() if whole is None
                     else whole[np.ix_(rows, cols)])
            gram = dense @ dense.T
            # Gram matrix: accurate for ρ down to ~1e-8, far below every threshold here
            if vectors:
                w, vec = np.linalg.eigh(gram)
            else:
                w, vec = np.linalg.eigvalsh(gram), None
            s = np.sqrt(np.clip(w, 0.0, None))
            sigmas.append(s)
            if s[0] < best[0]:
                best = (float(s[0]), rows, None if vec is None else vec[:, 0])
        self.sigma = np.sort(np.concatenate(sigmas))[::-1] if sigmas else np.zeros(0)
        self.u = np.zeros(c)
        self.block = best[1] if best[1] is not None else np.zeros(0, dtype=np.int64)
        if best[2] is not None:
            self.u[best[1]] = best[2]

    @property
    def rho(self) -> float:
        return _rho(self.sigma)


def _rho(sigma: np.ndarray) -> float:
    if sigma.size == 0 or sigma[0] <= 0:
        return 1.0
    return float(sigma[-1] / sigma[0])


def _is_drive(model, j: int, r: int) -> bool:
    driven = model.drive_function is not None and model.drive_function[j, r] >= 0
    turned = model.turn_function is not None and model.turn_function[j] >= 0
    return bool(driven or turned)


def _entity(model, j: int, r: int) -> str:
    """How a constraint row is named: ``joint `A```, ``drive `D` (angle)``, ``motion `m```."""
    name = model.joint_names[j] if j < len(model.joint_names) else f"#{j}"
    if name.startswith("motions["):
        return f"motion `{name}`"
    if _is_drive(model, j, r):
        return f"drive `{name}` ({'angle' if r == 6 else 'travel'})"
    return f"joint `{name}`"


def _join(names: list[str]) -> str:
    """`a`, `a` and `b`, `a`, `b` and `c`; joints gathered: joints `A`, `B` and drive `D`."""
    groups: dict[str, list[str]] = {}
    for n in names:
        kind, rest = n.split(" ", 1)
        groups.setdefault(kind, []).append(rest)
    parts = []
    for kind, items in groups.items():
        plural = kind + "s" if len(items) > 1 else kind
        body = items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]
        parts.append(f"{plural} {body}")
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def dependent_entities(model, rows: np.ndarray, u: np.ndarray) -> list[str]:
    """Names of the joints and drives whose rows carry the left null vector ``u`` (c,),
    largest share first."""
    a = np.abs(u)
    if a.size == 0 or a.max() <= 0:
        return []
    weight: dict[str, float] = {}
    for i in np.flatnonzero(a >= SHARE * a.max()):
        name = _entity(model, int(rows[i, 0]), int(rows[i, 1]))
        weight[name] = max(weight.get(name, 0.0), float(a[i]))
    return sorted(weight, key=lambda k: -weight[k])


def _spectrum_at(system, state, t: float):
    """(Spectrum, B̃, rows) at a state and level, or None."""
    if state is None or not np.all(np.isfinite(state.x)) or not np.all(np.isfinite(state.q)):
        return None
    ev = system.evaluate(state, t, with_tangent=False)
    got = scaled_jacobian(system, ev)
    if got is None or not np.all(np.isfinite(got[0].data)):
        return None
    return Spectrum(got[0], FAILURE_MAX_BLOCK), got[0], got[1]


# --- a run that failed -----------------------------------------------------------------------

def explain_failure(system, converged, iterate, t_reached: float, t_failed: float,
                    previous=None, level: str = "load level") -> str:
    """A clause on why Newton failed at ``t_failed`` from ``converged`` (reached at
    ``t_reached``), if the joints are the cause; "" otherwise (and on any error).

    ``iterate``: the failed Newton iterate (evaluated at ``t_failed``); ``previous``: the
    converged state before ``converged`` (at its own ``time``), for the extrapolation of ρ².
    ``level`` words the abscissa: "load level" (statics) or "t" (dynamics)."""
    try:
        return _explain(system, converged, iterate, t_reached, t_failed, previous, level)
    except Exception as exc:  # noqa: BLE001 - a diagnosis must never hide the failure itself
        log.debug("constraint diagnosis failed: %s", exc)
        return ""


def _at(level: str, t: float) -> str:
    return f"{level} = {t:.6g}" if level == "t" else f"{level} {t:.6g}"


def _explain(system, converged, iterate, t_reached, t_failed, previous, level) -> str:
    model = system.model
    if model.joints is None or model.n_constraints == 0:
        return ""
    at_conv = _spectrum_at(system, converged, t_reached)
    if at_conv is None:
        return ""
    candidates = [(at_conv, t_reached, "reached")]
    at_iter = None
    if iterate is not None:
        try:
            at_iter = _spectrum_at(system, iterate, t_failed)
        except Exception:  # noqa: BLE001 - a wild iterate: judge by the converged state
            at_iter = None
        if at_iter is not None:
            candidates.append((at_iter, t_failed, "iterate"))
    rho_conv = at_conv[0].rho
    where = None
    # (a) dependent to round-off where the run stands or where Newton went
    for spec, t, what in candidates:
        if spec[0].rho <= SINGULAR:
            where = (spec, t, what, None)
            break
    # (b) ρ extrapolated to zero within the failed increment: ρ² falls linearly towards a
    # dead point (a limit of the driven coordinate), ρ itself towards a singular point of
    # the joints (two branches crossing); either estimate qualifies, the class picks one
    zeros = None
    if where is None and previous is not None and rho_conv <= NEAR:
        at_prev = _spectrum_at(system, previous, float(previous.time))
        if at_prev is not None:
            r0, r1 = at_prev[0].rho, rho_conv
            t0 = float(previous.time)
            if r0 > r1 and t_reached > t0:
                zeros = (t_reached + r1 * r1 * (t_reached - t0) / (r0 * r0 - r1 * r1),
                         t_reached + r1 * (t_reached - t0) / (r0 - r1))
                if min(zeros) <= t_failed + (t_failed - t_reached):
                    where = (at_conv, t_reached, "ahead", zeros)
    # (c) no history (dynamics): the state reached is within NEAR_ALONE of dependent
    if where is None and previous is None and rho_conv <= NEAR_ALONE:
        where = (at_conv, t_reached, "near", None)
    if where is None:
        return ""
    (spec, b, rows), t, what, zeros = where
    sigma = spec.sigma
    c = rows.shape[0]
    small = int(np.sum(sigma <= max(10 * sigma[-1], SINGULAR * sigma[0])))
    small = max(1, min(small, c))
    names = dependent_entities(model, rows, spec.u)
    if not names:
        return ""
    rank = f"rank {c - small} of {c}"
    # a drive that leaves the other equations independent: a dead point of what it drives
    drive_rows = np.array([_is_drive(model, int(j), int(r)) for j, r in rows])
    drives = [n for n in names if n.startswith(("drive ", "motion "))
              and _drive_named(model, rows, drive_rows, n)]
    cannot_reach = False
    if drives and drive_rows.any() and not drive_rows.all():
        rho_others = Spectrum(b[np.flatnonzero(~drive_rows)], FAILURE_MAX_BLOCK).rho
        cannot_reach = rho_others > 10 * spec.rho and rho_others > NEAR
    detail = f"smallest singular value of the constraint Jacobian {_rho(sigma):.2g} of the largest"
    if what == "ahead":
        t_zero = zeros[0] if cannot_reach else zeros[1]
        when = (f"at {_at(level, t_zero)} (extrapolated; {rank}; {detail} at "
                f"{_at(level, t)})")
    elif what == "near":
        when = f"near {_at(level, t)} ({rank}; {detail})"
    else:
        state = "at the state reached" if what == "reached" else "where Newton went"
        when = f"{state}, {_at(level, t)} ({rank})"
    if cannot_reach:
        rest = [n for n in names if n not in drives]
        on = f" on those of {_join(rest)}" if rest else ""
        return (f"{_join(drives)} asks for a position the linkage cannot reach: a dead point, "
                f"where its equation becomes dependent{on} {when}")
    return (f"the mechanism locks (a singular configuration of its joints): the constraints "
            f"of {_join(names)} become dependent {when}")


def _drive_named(model, rows, drive_rows, name: str) -> bool:
    """Whether the entity ``name`` is one of the drive rows."""
    return any(_entity(model, int(j), int(r)) == name
               for (j, r), d in zip(rows, drive_rows, strict=True) if d)


# --- branch changes in statics ----------------------------------------------------------------

class BranchMonitor:
    """Watches ρ of the constraint Jacobian over the converged increments of a static run
    and warns when the solution changes branch at a singular configuration of the joints."""

    def __init__(self, system) -> None:
        self.system = system
        model = system.model
        rows = getattr(system, "rows", np.zeros((0, 2)))
        self.active = model.joints is not None and rows.shape[0] > 0
        self.window: list[tuple] = []     # (index, level, Spectrum, B̃, rows) of the last 3
        self.events: list[str] = []
        self.passed: list[float] = []     # singular points passed on the branch (logged)
        self.extra = 0

    def observe(self, ev, record) -> None:
        """Take the converged increment ``record`` with its evaluation ``ev``."""
        if not self.active:
            return
        try:
            self._observe(ev, record)
        except Exception as exc:  # noqa: BLE001 - a monitor must never stop a run
            log.debug("branch monitor off: %s", exc)
            self.active = False

    def _observe(self, ev, record) -> None:
        got = scaled_jacobian(self.system, ev)
        if got is None:
            return
        b, rows = got
        spec = Spectrum(b, MONITOR_MAX_BLOCK, vectors=False)
        if spec.too_large:
            log.info("branch monitor off: a block of more than %d coupled constraint rows",
                     MONITOR_MAX_BLOCK)
            self.active = False
            return
        self.window.append((int(record.index), float(record.time), spec, b, rows))
        if len(self.window) > 3:
            self.window.pop(0)
        if len(self.window) == 3:
            self._check()

    def _check(self) -> None:
        (_, _, p0, b0, _), (k, t, p1, b1, rows), (_, _, p2, b2, _) = self.window
        r1 = p1.rho
        if not (r1 <= DIP_LEVEL and r1 <= DIP_RATIO * p0.rho and r1 <= DIP_RATIO * p2.rho):
            return
        if b0.shape != b1.shape or b2.shape != b1.shape or p1.block.size == 0:
            return
        # singular vectors of the block of the smallest singular value, at the dip
        block = p1.block
        cols = np.unique(np.concatenate([m[block].indices for m in (b0, b1, b2)]))
        dense = [m[block][:, cols].toarray() for m in (b0, b1, b2)]
        uu, _, vt = np.linalg.svd(dense[1], full_matrices=False)
        u, v = uu[:, -1], vt[-1]
        s_before, s_after = float(u @ dense[0] @ v), float(u @ dense[2] @ v)
        model = self.system.model
        full = np.zeros(rows.shape[0])
        full[block] = u
        names = dependent_entities(model, rows, full)
        if not math.isfinite(s_before * s_after) or not names:
            return
        if s_before * s_after < 0:      # along one branch through the singular point
            self.passed.append(t)
            log.info("passed a singular configuration of %s near load level %.6g on its "
                     "branch", _join(names), t)
            return
        if len(self.events) >= MAX_EVENTS:
            self.extra += 1
            return
        size = f"{r1:.2g} of" if r1 >= 1e-7 else "round-off, below 1e-7 of"
        self.events.append(
            f"the static analysis changed branch near load level {t:.6g} (stored step {k}): "
            f"the constraints of {_join(names)} become dependent there (a change point of "
            f"the linkage: smallest singular value of the constraint Jacobian {size} "
            "the largest), and the solution went on along the other branch that meets "
            "there; statics has nothing to choose between them: check the motion, or run "
            "it dynamically (inertia keeps to the branch)")

    def warnings(self) -> list[str]:
        """The branch changes seen, one message each (at most MAX_EVENTS)."""
        out = list(self.events)
        if self.extra:
            out.append(f"the static analysis changed branch {self.extra} more time(s)")
        return out


# --- a static tangent that is singular: an unresisted motion ---------------------------------

#: dense null-space search up to this many unknowns (free dofs + constraint rows): its SVD
#: costs 0.36 s at 1000, 3.3 s at 2000 and 12 s at 3000 (one thread), added to a failure
UNRESISTED_MAX_SIZE = 1500
#: the equilibrated saddle matrix's smallest singular value below this share of its largest:
#: singular. Measured: 3e-18 on a linkage of free hinges (exactly singular, round-off);
#: 2e-8 on inputs/cantilever_tip_load.yaml (40 elements, EA L^2 / EI = 1e5), which goes as
#: EI / (EA L^2), so ~2e-13 for the slenderest beams tried (L/r = 1e5): still held
UNRESISTED_RATIO = 1e-15


def unresisted_motion(system, state, t: float) -> str:
    """A clause naming the dofs of a motion that no stiffness, support or joint resists at
    ``state`` under the loads of level ``t`` (the static tangent with the joints is singular
    along it), or "" if there is none, the model is too large, or anything fails.

    The motion is the null vector of [K Bᵀ; B 0] equilibrated by rows and columns; a node is
    named with its dofs whose share of the motion (translations over the model size L,
    rotations in rad) is at least a third of the largest."""
    try:
        return _unresisted(system, state, t)
    except Exception as exc:  # noqa: BLE001 - a diagnosis must never hide the failure itself
        log.debug("unresisted-motion diagnosis failed: %s", exc)
        return ""


def _unresisted(system, state, t: float) -> str:
    from mecano_py.solvers.dynamic import DOF_NAMES

    model = system.model
    free = system.pattern.free
    ev = system.evaluate(state, t, with_tangent=True)
    b = ev.constraint_jacobian
    n, m = free.size, (0 if b is None else b.shape[0])
    if n + m > UNRESISTED_MAX_SIZE:
        return ""

    def dense(a) -> np.ndarray:
        return a.toarray() if hasattr(a, "toarray") else np.asarray(a)

    a = np.zeros((n + m, n + m))
    a[:n, :n] = dense(ev.tangent)[:n, :n]
    if m:
        a[n:, :n] = dense(b)[:, :n]
        a[:n, n:] = a[n:, :n].T
    if not np.all(np.isfinite(a)):
        return ""
    size = np.abs(a).max(axis=1)
    scale = 1.0 / np.sqrt(np.where(size > 0, size, 1.0))
    sigma_u, sigma, vt = np.linalg.svd(scale[:, None] * a * scale[None, :])
    if sigma[-1] > UNRESISTED_RATIO * sigma[0]:
        return ""
    motion = scale[:n] * vt[-1, :n]              # back to displacements, spins
    share = np.abs(motion).reshape(-1)
    rotational = (free % 6) >= 3
    share = np.where(rotational, share, share / max(model.length_scale, 1e-300))
    named: dict[str, list[str]] = {}
    for k in np.flatnonzero(share >= share.max() / 3):
        dof = int(free[k])
        named.setdefault(model.node_names[dof // 6], []).append(DOF_NAMES[dof % 6])
    listed = "; ".join(f"`{node}` ({', '.join(d)})" for node, d in list(named.items())[:8])
    more = f" and {len(named) - 8} more nodes" if len(named) > 8 else ""
    return (f"the tangent at load level {t:.6g} has a motion that no stiffness, support or "
            f"joint resists, mostly {listed}{more}: a static analysis needs every motion held "
            "(a support, a drive in `motions`, a spring, or an element), or run it as "
            "`type: dynamic`")
