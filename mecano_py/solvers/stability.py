"""Whether a static equilibrium is stable: the inertia of the converged tangent stiffness.

Load-controlled Newton iterations converge to *an* equilibrium near their iterates, stable or
not. Past a bifurcation (a column above its Euler load) an increment can land on the
unstable branch and the run goes on along it, `completed` (docs/robustness.md, "Defects
found and not fixed", item 5). For conservative loads the tangent stiffness at an
equilibrium is symmetric (to the convergence tolerance) and the equilibrium is stable when
it is positive definite on the free dofs, so the monitor counts the negative eigenvalues of
its symmetric part at every converged increment and warns once, at the first increment that
has more of them than the first one watched.

It watches static analyses without joints or imposed motions (their saddle-point matrices
are indefinite by construction: diagnose.BranchMonitor watches those) whose loads are all
conservative: dead forces, distributed forces and gravity, with springs and bushings (a dead
or follower moment, or a follower force, is not conservative in 3-D, and then the symmetric
part's inertia is no stability test). Small systems only (MAX_DOFS free dofs, ~26 nodes): a
dense Cholesky factorisation per increment (the eigenvalues where it fails), plus a tangent
assembly where Newton skipped it at the converged state. Measured with one BLAS thread:
within the noise (a few %) at 48 and 120 free dofs (inputs/bend45.yaml, the column below);
at 240 (inputs/cantilever_tip_load.yaml, 5.7 ms an increment) it would add ~2 ms an
increment, 35 %, hence the limit. An eigenvalue counts as negative below -limit
(:func:`negative_eigenvalues`: round-off and the tangent's skew-symmetric part). Measured
on the column of tests/unit/test_stability.py (20 elements, 120 free dofs, EA L^2 / EI =
1e7): none up to P_cr, then 2 (the two planes of bending) on the straight branch, the
smallest -4.8e-3 against a largest of 2e8.
"""

from __future__ import annotations

import logging

import numpy as np

log = logging.getLogger(__name__)

MAX_DOFS = 160          # largest free-dof count watched (a dense factorisation per increment)
NEGATIVE_RTOL = 1e-12   # eigenvalues below -NEGATIVE_RTOL * max |eigenvalue| are negative
SKEW_FACTOR = 10.0      # ... and below -SKEW_FACTOR * |skew-symmetric part of the tangent|


def negative_eigenvalues(k: np.ndarray) -> int:
    """How many eigenvalues of the symmetric part of ``k`` (n, n) lie below -limit: limit =
    NEGATIVE_RTOL times its infinity norm (round-off: the axial stiffness of slender beams
    makes the largest eigenvalue 1e10 times the bending ones) or SKEW_FACTOR times the
    Frobenius norm of the skew part (what the convergence tolerance leaves of it at an
    equilibrium; it bounds the 2-norm), whichever is larger. 0 at once when a Cholesky
    factorisation of the symmetric part shifted by +limit succeeds (the stable equilibria:
    a sixth of the cost of the eigenvalues); else the eigenvalues are counted (numpy only:
    a small run never imports scipy, tests/unit/test_startup_imports.py)."""
    skew = 0.5 * (k - k.T)
    sym = k - skew
    limit = max(NEGATIVE_RTOL * float(np.max(np.abs(sym).sum(axis=1))),
                SKEW_FACTOR * float(np.linalg.norm(skew)))
    try:                       # the usual case, positive definite: a Cholesky says so
        np.linalg.cholesky(sym + limit * np.eye(k.shape[0]))
        return 0
    except np.linalg.LinAlgError:
        pass
    return int(np.count_nonzero(np.linalg.eigvalsh(sym) < -limit))


def watched(model) -> bool:
    """Whether the monitor applies to ``model`` (statics is the caller's test)."""
    if model.joints is not None:
        return False
    loads = model.loads
    if loads.is_moment.size and (bool(loads.is_moment.any()) or bool(loads.is_follower.any())):
        return False
    return True


class StabilityMonitor:
    """Counts the negative eigenvalues of the symmetric part of the free tangent stiffness of
    every converged static increment; :meth:`warnings` names the first increment that has
    more of them than the first increment watched."""

    def __init__(self, system) -> None:
        self.system = system
        self.active = watched(system.model) and system.pattern.n_free <= MAX_DOFS
        self.reference: int | None = None    # negative eigenvalues of the first increment
        if self.active:       # Newton keeps its last tangent for us (newton._JacobianCache)
            from mecano_py.solvers.newton import _cache

            _cache(system).keep_tangent = True
        self.first_unstable: tuple[float, int, int] | None = None   # (time, index, count)

    def observe(self, state, ev, record) -> None:
        """Take the converged increment ``record`` at ``state`` with its evaluation ``ev``
        (whose tangent, when Newton skipped it at the converged state, is assembled here)."""
        if not self.active or self.first_unstable is not None or record.index == 0:
            return
        try:
            self._observe(state, ev, record)
        except Exception as exc:  # noqa: BLE001 - a monitor must never stop a run
            log.debug("stability monitor off: %s", exc)
            self.active = False

    def _observe(self, state, ev, record) -> None:
        tangent = getattr(ev, "tangent", None)
        if tangent is None:
            # the tangent of the iteration before convergence, where Newton skipped the
            # converged state's (its inertia is the same unless an eigenvalue is within the
            # last correction of zero); assembled here only where there is none
            from mecano_py.solvers.newton import _cache

            tangent = _cache(self.system).last_tangent
            _cache(self.system).last_tangent = None
        if tangent is None:
            tangent = self.system.evaluate(state, state.time, with_tangent=True).tangent
        k = tangent.toarray() if hasattr(tangent, "toarray") else np.asarray(tangent)
        if k.size == 0:
            return
        negative = negative_eigenvalues(k)
        if self.reference is None:
            self.reference = negative
        elif negative > self.reference:
            self.first_unstable = (float(record.time), int(record.index), negative)

    def warnings(self) -> list[str]:
        if self.first_unstable is None:
            return []
        time, index, count = self.first_unstable
        had = "none" if not self.reference else str(self.reference)
        return [f"the equilibrium reached at t = {time:.6g} (increment {index}) is unstable: "
                f"its stiffness has {count} negative eigenvalue{'s' if count > 1 else ''} "
                f"(the first increment had {had}); the structure buckled or snapped and the "
                "load-controlled increments may follow an unstable branch from there (a "
                "nearly straight column above its Euler load, say); give it a larger "
                "imperfection (a lateral load of ~1 % of the axial one) or other increments "
                "(docs/theory.md, \"Buckling\")"]
