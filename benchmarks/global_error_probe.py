"""A global error estimate for the spin-up, probed: the linearised time step carries an error
vector xi along a fixed-step run, fed with the local error estimate of solvers/adaptive.py
(benchmarks/README.md, "A global error estimate, probed"). Not used by the program.

The linearised step: with xi = (dq, dv, da, dvd) at t_n (free dofs; rotations as material
vectors, added, which is exact for the spin-up's rotations about one axis), the step's
relations give the parts of da_{n+1}, dv_{n+1}, dvd_{n+1} without the new increment, the
residual's directional derivative r' along them (central differences of the residual at
the converged state) and the constraints' c', and the increment's change dd solves
[S B^T; B 0] [dd; mu] = -[r'; c'] with S the iteration matrix at the converged state.
``--twin`` checks this against a second run whose tip starts with a velocity 1e-6 higher
(no estimate fed in); otherwise the position estimate C h^3 d3q/dt3 is added to dq after
every step (``--velocity``: and the velocity's C_v h^3 d4q/dt4, from the third difference of
the velocities, to dv; ``--lag K``: the estimates' translations turned by K steps of each
node's spin first, since the differences are centred before the step) and |xi| is compared
with the true error (Richardson reference of adaptive_steps.py).

    cd /work/main && python benchmarks/global_error_probe.py --cache /tmp/refs          # ~3 min
    cd /work/main && python benchmarks/global_error_probe.py --cache /tmp/refs --velocity
    cd /work/main && python benchmarks/global_error_probe.py --twin --end 21
    cd /work/main && python benchmarks/global_error_probe.py --problem top-joint --end 0.5 \
        --step 0.001 --twin        # the top on its spherical joint (its deck's rho_inf 0.9)

The program's own estimate (``analysis: {global_error: true}``, mecano_py/solvers/
global_error.py) is this probe with the velocity's local error and the differences taken
to the step's middle (instead of ``--lag``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT))

import adaptive_steps as bench  # noqa: E402
from spin_up_long_error import setup  # noqa: E402

from mecano_py import api  # noqa: E402
from mecano_py import rotations as so3  # noqa: E402
from mecano_py.assembly import DynamicTerms  # noqa: E402
from mecano_py.solvers import adaptive  # noqa: E402
from mecano_py.solvers.dynamic import time_step  # noqa: E402


def _dense(a):
    return a.toarray() if sp.issparse(a) else np.asarray(a)


def velocity_error_coefficient(p) -> float:
    """C_v of the velocity's local error C_v h^3 d4q/dt4 (scheme minus exact), from the
    Taylor expansion of v_{n+1} = v_n + h (1 - gamma) a_n + h gamma a_{n+1} with the
    pseudo-acceleration a_k = vdot(t_k + delta h) + c2 h^2 vdot'' of the recurrence."""
    d = p.alpha_m - p.alpha_f
    c2 = ((1 - p.alpha_f) - (1 - p.alpha_m) * (1 + d) ** 2 - p.alpha_m * d * d) / 2
    return ((1 - p.gamma) * d * d + p.gamma * (1 + d) ** 2) / 2 + c2 - 1.0 / 6.0


def run(rho_inf: float, h: float, end: float, twin: bool, cache: str | None,
        velocity: bool = False, lag: float = 0.0, problem: str = "spin-up") -> None:
    if problem == "spin-up":
        deck, model, ref = setup(rho_inf, cache)
    else:   # the top on its spherical joint (inputs/heavy_top_joint.yaml, rho_inf 0.9)
        deck = api.load_deck(ROOT / "inputs" / "heavy_top_joint.yaml")
        model = api.build_model(deck)
        ref = bench.GridReference(*bench._cached(
            cache, f"top_joint_richardson_{end:g}",
            lambda: bench.richardson(model, deck, int(round(end / 2.5e-5)), end)))
    system, st = bench.start(model)
    ds = api.dynamic_settings(deck)
    p, newton = ds.integrator, ds.newton
    free = system.pattern.free
    nf, n6, lc = free.size, model.n_nodes * 6, model.length_scale
    beta, gamma, am, af = p.beta, p.gamma, p.alpha_m, p.alpha_f
    c_mass = (1 - am) / ((1 - af) * beta * h * h)
    c_gyro = gamma / (beta * h)
    tip = int(np.argmax(np.linalg.norm(model.x0, axis=1)))

    def residual(new, tinv, dq, dv, dvd):
        full = np.zeros(n6)
        full[free] = dq
        cfg = new.moved(full, "additive")
        v = new.velocity.copy().reshape(-1)
        v[free] += dv
        vd = new.acceleration.copy().reshape(-1)
        vd[free] += dvd
        dyn = DynamicTerms(v.reshape(-1, 6), vd.reshape(-1, 6), c_mass, c_gyro, tinv)
        ev = system.evaluate(cfg, new.time, with_tangent=False, dynamics=dyn)
        return ev.residual[free], (ev.constraint if ev.constraint is not None else np.zeros(0))

    xq, xv, xa, xvd = (np.zeros(nf) for _ in range(4))

    def lead(e, state):
        """The estimate's translations turned by `lag` steps of each node's spin (the
        divided differences are centred `lag` steps before the step's middle)."""
        if not lag:
            return e
        full = np.zeros(n6)
        full[free] = e
        full = full.reshape(-1, 6)
        spin = np.einsum("nij,nj->ni", state.rotation_matrices(), state.velocity[:, 3:])
        full[:, :3] = np.einsum("nij,nj->ni", so3.exp(lag * h * spin), full[:, :3])
        return full.reshape(-1)[free]
    other = None
    if twin:
        other = st.copy()
        bump = np.zeros(n6)
        bump[6 * tip + (1 if problem == "spin-up" else 4)] = 1e-6   # the top: its spin
        other.velocity = other.velocity + bump.reshape(-1, 6)
        xv = bump[free].copy()
    history: list = []
    velocities = [st.velocity.reshape(-1)[free].copy()]   # the last three (free dofs)
    c_v = velocity_error_coefficient(p)
    force = 0.0
    steps = int(round(end / h))
    every = max(1, int(round((3.0 if problem == "spin-up" else end / 10) / h)))
    print(f"{problem}, {p.name} {deck.analysis.integrator.rho_inf}, h = {h}, node {tip}; "
          + ("twin run: its difference against xi" if twin else
             "xi fed with the position estimate, against the true error"))
    for n in range(steps):
        new, _, report = time_step(system, st, h, p, newton, force)
        if not report.converged:
            raise SystemExit(f"step {n} did not converge: {report.reason}")
        force = max(force, report.reference)
        d = adaptive.increment(system, st, new)
        psi = so3.log(np.einsum("nji,njk->nik", st.rotation_matrices(),
                                new.rotation_matrices()))
        tinv = so3.tangent_inv(psi)
        # material rotation errors move to the new frames: R_n exp(e) exp(psi) =
        # R_{n+1} exp(exp(psi)^T e)
        full = np.zeros(n6)
        full[free] = xq
        full = full.reshape(-1, 6)
        full[:, 3:] = np.einsum("nji,nj->ni", so3.exp(psi), full[:, 3:])
        xq = full.reshape(-1)[free]
        da0 = (-xv / h - (0.5 - beta) * xa) / beta
        dv0 = xv + h * ((1 - gamma) * xa + gamma * da0)
        dvd0 = ((1 - am) * da0 + am * xa - af * xvd) / (1 - af)
        eps = 1e-6 / max(np.abs(xq).max(), h * np.abs(dv0).max(), 1e-30)
        rp, cp = residual(new, tinv, eps * xq, eps * dv0, eps * dvd0)
        rm, cm = residual(new, tinv, -eps * xq, -eps * dv0, -eps * dvd0)
        dyn = DynamicTerms(new.velocity, new.acceleration, c_mass, c_gyro, tinv)
        ev = system.evaluate(new, new.time, with_tangent=True, dynamics=dyn)
        s_mat, b = _dense(ev.tangent), ev.constraint_jacobian
        rhs = -(rp - rm) / (2 * eps)
        if b is not None and b.shape[0]:
            bd = _dense(b)
            c = bd.shape[0]
            scale = float(np.mean(np.abs(np.diag(s_mat))))
            a = np.zeros((nf + c, nf + c))
            a[:nf, :nf], a[nf:, :nf], a[:nf, nf:] = s_mat, scale * bd, scale * bd.T
            dd = np.linalg.solve(a, np.concatenate([rhs, -scale * (cp - cm) / (2 * eps)]))[:nf]
        else:
            dd = np.linalg.solve(s_mat, rhs)
        xq = xq + dd
        full = np.zeros(n6)       # the increment's change: T(psi)^-1 on the rotations
        full[free] = dd
        full = full.reshape(-1, 6)
        full[:, 3:] = np.einsum("nij,nj->ni", tinv, full[:, 3:])
        dd = full.reshape(-1)[free]
        xa = da0 + dd / (beta * h * h)
        xv = dv0 + gamma * dd / (beta * h)
        xvd = dvd0 + c_mass * dd
        if len(history) == 2 and not twin:
            (d1, h1), (d2, h2) = history
            g1, g2, g3 = d1 / h1, d2 / h2, d / h
            f3 = ((g3 - g2) / (h2 + h) - (g2 - g1) / (h1 + h2)) / (h1 + h2 + h)
            xq = xq + lead(6.0 * adaptive.error_coefficient(p) * h ** 3 * f3, new)
        vn = new.velocity.reshape(-1)[free]
        if velocity and len(velocities) == 3 and not twin:   # uniform steps
            xv = xv + lead(c_v * (vn - 3 * velocities[2] + 3 * velocities[1] - velocities[0]),
                           new)
        velocities = (velocities + [vn.copy()])[-3:]
        history = (history + [(d, h)])[-2:]
        st = new
        if other is not None:
            other, _, report = time_step(system, other, h, p, newton, force)
        if (n + 1) % every and n + 1 != steps:
            continue
        q6 = np.zeros(n6)
        q6[free] = xq
        q6 = q6.reshape(-1, 6)
        hub = st.rotation_matrices()[0]
        if other is not None:
            diff = hub.T @ (other.x - st.x)[tip]
            mine = hub.T @ q6[tip, :3]
            print(f"t = {st.time:5.2f}  twin - run at node {tip} (hub frame) {diff[0]:+.3e} "
                  f"{diff[1]:+.3e}   xi {mine[0]:+.3e} {mine[1]:+.3e}")
            continue
        xr, rr = ref.at([st.time])[0]
        true = bench.error(st.x, st.rotation_matrices(), xr, rr, lc)
        est = max(np.linalg.norm(q6[:, :3], axis=1).max() / lc,
                  np.linalg.norm(q6[:, 3:], axis=1).max())
        tt = (hub.T @ (st.x - xr)[tip])[1]
        te = (hub.T @ q6[tip, :3])[1]
        print(f"t = {st.time:5.2f}  error/L true {true:.2e} xi {est:.2e}   node {tip} "
              f"tangential true {tt:+.2e} xi {te:+.2e}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rho-inf", type=float, default=0.7)
    ap.add_argument("--step", type=float, default=0.024)
    ap.add_argument("--end", type=float, default=30.0)
    ap.add_argument("--twin", action="store_true", help="check the linearised step")
    ap.add_argument("--problem", choices=["spin-up", "top-joint"], default="spin-up")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--velocity", action="store_true",
                    help="also feed the velocity's local error C_v h^3 d4q/dt4")
    ap.add_argument("--lag", type=float, default=0.0,
                    help="turn the estimates' translations by this many steps of spin")
    args = ap.parse_args()
    run(args.rho_inf, args.step, args.end, args.twin, args.cache, args.velocity, args.lag,
        args.problem)


if __name__ == "__main__":
    main()
