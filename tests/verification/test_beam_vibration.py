"""Small free vibrations of a straight cantilever: first two bending frequencies and energy.

Model (nondimensional units): L = 1 along x, 20 elements, clamped at x = 0, resultant section
with EI = 1, rho A = 1 and radius of gyration r = 0.002 (L / r = 500): EA = EI / r^2 = 2.5e5,
GA = 8e4 (about 5/6 G A with nu = 0.3), rho I = rho A r^2 = 4e-6. The Timoshenko corrections
(shear + rotary inertia, ~ (beta_i r)^2 (1 + EI / (GA r^2)) / 2) are < 2e-4 for mode 2.

Excitation: a triangular tip force pulse along y (peak 1e-3 at t = 0.075, zero from t = 0.15,
about T2 / 2, so modes above the second are weakly excited); the tip swings by ~1e-4 L, deep
in the linear range. Then free vibration to t = 5.6 (3.1 periods of mode 1) with newmark
(trapezoidal rule, no damping), h = 0.007: 41 steps per period of mode 2.

Measurement: a variable-projection least-squares fit of three sines (plus a constant) to the
tip y(t) after the pulse, started from the peaks of a zero-padded Hann-windowed FFT (of the
record, then of the residual of the fit so far). The
trapezoidal rule turns a mode omega into exactly omega_h with tan(omega_h h / 2) = omega h / 2
(period elongation ~ (omega h)^2 / 12 = 2e-3 for mode 2), so the fitted omega_h are mapped
back by omega = (2 / h) tan(omega_h h / 2). The measurement itself is checked against the
generalized eigenvalues of the model's tangent stiffness and mass matrices at rest: they agree
to ~1e-6 (asserted: 1e-4), so the errors below are the element's, not the measurement's.

Measured against Euler-Bernoulli omega_i = (beta_i L)^2 sqrt(EI / (rho A L^4)) = 3.51602,
22.0345:

    beam_mass    omega_1   error      omega_2   error
    lumped       3.51355   -0.070 %   22.0154   -0.087 %
    consistent   3.51695   +0.027 %   22.1644   +0.589 %

The two-node element (linear interpolation, one-point integration) is softer than exact with
the lumped mass and the consistent translational mass raises the frequencies: lumped is the
more accurate choice for this element (max error 0.09 % against 0.59 %, 20 elements), which
is asserted with a tighter bound (0.15 %; consistent: 0.8 %; both: the 1 % asked for).

Energy after the pulse (kinetic + strain; the loads do no more work):
- newmark: constant to 1.8e-9 (lumped) / 4.0e-9 (consistent) relative. The trapezoidal rule
  conserves the energy of a linear system exactly; what is left comes from the Newton
  tolerance (1e-8 relative residual, converged in 1 iteration per step) and the O(amplitude^2)
  geometric nonlinearity (tip rotation ~1e-4). Asserted: 1e-7.
- generalized-alpha rho_inf = 0.5: it decays (-0.6 % by t = 2.8, from the dissipation of mode
  2) but NOT monotonically step to step: 128 of 378 steps gain energy, by up to 1.5e-4 E. This
  is the scheme, not the program: the same scheme on a linear one-dof oscillator gains up to
  8e-5 E per step at omega h = 0.154 (mode 2 here) and 4e-7 at omega h = 0.025 (mode 1);
  the physical energy of the generalized-alpha family is only monotone for omega h >~ 0.8
  (test_generalized_alpha_one_dof_energy_is_not_monotone reproduces it without the program).
  What is asserted instead: the maxima over successive half periods of mode 1 (the period of
  mode 1's energy exchange) decrease strictly, the energy never exceeds its value at the end of
  the pulse by more than 3e-4, and it has decreased by the end.

Run time: ~7-10 s per newmark run (800 steps, every 2nd stored), ~5 s for the
generalized-alpha run (400 steps).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sl
from scipy.optimize import least_squares

from mecano_py import api
from mecano_py.assembly import System
from mecano_py.deck import loads_deck
from mecano_py.output import open_result
from mecano_py.solvers.dynamic import mass_matrix
from mecano_py.state import initial_state

H = 0.007
END = 5.6
PULSE_END = 0.15
BETA_L = np.array([1.875104, 4.694091])
OMEGA_EB = BETA_L**2          # sqrt(EI / (rho A L^4)) = 1


def deck_text(beam_mass: str, integrator: str, end: float, every: int) -> str:
    return f"""
mecano: 1
title: Cantilever free vibration after a tip pulse ({beam_mass} mass)
sections:
  slender:                       # EI = 1, rho A = 1, r = 0.002 (L / r = 500)
    stiffness: {{EA: 2.5e5, GA2: 8.0e4, GA3: 8.0e4, GJ: 0.77, EI2: 1.0, EI3: 1.0}}
    inertia: {{mass: 1.0, J2: 4.0e-6, J3: 4.0e-6}}
nodes:
  root: [0, 0, 0]
  tip: [1, 0, 0]
beams:
  b: {{section: slender, from: root, to: tip, elements: 20, orientation: [0, 0, 1]}}
supports:
  root: clamp
functions:
  pulse: {{table: [[0, 0], [{PULSE_END / 2}, 1], [{PULSE_END}, 0]]}}
loads:
  - {{node: tip, force: [0, 1.0e-3, 0], function: pulse}}
analysis:
  type: dynamic
  end: {end}
  step: {H}
  integrator: {integrator}
  beam_mass: {beam_mass}
  output_every: {every}
"""


class Run:
    def __init__(self, text: str, out: Path) -> None:
        deck = loads_deck(text)
        self.model = api.build_model(deck)
        result = api.solve(self.model, deck, output=out)
        assert result.status == "completed", result.message
        with open_result(out) as res:
            self.t = np.asarray(res.times)
            self.y = np.asarray(res.node("tip").position)[:, 1]
            self.kinetic = np.asarray(res["energy/kinetic"])
            self.strain = np.asarray(res["energy/strain"])
            self.total = np.asarray(res["energy/total"])
            self.work = np.asarray(res["energy/external_work"])

    def after_pulse(self) -> np.ndarray:
        return self.t > PULSE_END + 1e-9

    def energy(self) -> np.ndarray:
        """Kinetic + strain energy after the pulse."""
        sel = self.after_pulse()
        return (self.kinetic + self.strain)[sel]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Run]:
    folder = tmp_path_factory.mktemp("vibration")
    out = {}
    for mass in ("lumped", "consistent"):
        out[mass] = Run(deck_text(mass, "newmark", END, 2), folder / f"{mass}.h5")
    out["alpha"] = Run(deck_text("lumped", "{scheme: generalized-alpha, rho_inf: 0.5}", 2.8, 1),
                       folder / "alpha.h5")
    return out


def _basis(omega: np.ndarray, t: np.ndarray) -> np.ndarray:
    cols = [np.ones_like(t)]
    for w in omega:
        cols += [np.cos(w * t), np.sin(w * t)]
    return np.stack(cols, axis=1)


def _residual(omega: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    b = _basis(omega, t)
    c, *_ = np.linalg.lstsq(b, y, rcond=None)
    return b @ c - y


def fft_peaks(t: np.ndarray, y: np.ndarray, count: int) -> np.ndarray:
    """The ``count`` strongest spectral peaks (rad/time), Hann window, zero padding x16+.

    A peak closer than 3 natural bins (2 pi / record length) to a stronger one is a side lobe
    and skipped.
    """
    n = 1 << int(np.ceil(np.log2(16 * len(y))))
    spec = np.abs(np.fft.rfft((y - y.mean()) * np.hanning(len(y)), n))
    freq = 2 * np.pi * np.fft.rfftfreq(n, t[1] - t[0])
    local = np.flatnonzero((spec[1:-1] > spec[:-2]) & (spec[1:-1] >= spec[2:])) + 1
    bin_width = 2 * np.pi / (t[-1] - t[0])
    kept: list[float] = []
    for i in local[np.argsort(spec[local])[::-1]]:
        if all(abs(freq[i] - f) > 3 * bin_width for f in kept):
            kept.append(float(freq[i]))
        if len(kept) == count:
            break
    return np.sort(np.array(kept))


def measured_frequencies(run: Run, modes: int = 3) -> np.ndarray:
    """Circular frequencies of the tip response, corrected for the trapezoidal rule.

    Greedy: fit the two strongest FFT peaks, then add the strongest peak of the fit's
    residual and refit, until ``modes`` sines are fitted.
    """
    sel = run.after_pulse()
    t, y = run.t[sel], run.y[sel]
    y = y / np.abs(y).max()
    guess = fft_peaks(t, y, 2)
    while True:
        fit = least_squares(_residual, guess, args=(t, y), x_scale=guess,
                            xtol=1e-15, ftol=1e-15, gtol=1e-15)
        assert fit.success
        if guess.size == modes:
            break
        guess = np.sort(np.append(fit.x, fft_peaks(t, fit.fun, 1)))
    assert np.sqrt(np.mean(fit.fun**2)) < 2e-3       # three sines describe the record
    return 2.0 / H * np.tan(np.sort(fit.x) * H / 2.0)


def discrete_frequencies(model) -> np.ndarray:
    """Bending frequencies of the model at rest: K phi = omega^2 M phi (each one is double)."""
    system = System(model)
    state = initial_state(model)
    k = system.evaluate(state, 0.0).tangent.toarray()
    m = mass_matrix(system, state).toarray()
    omega = np.sqrt(sl.eigh(k, m, eigvals_only=True)[:6])
    return omega[::2]


@pytest.mark.parametrize("mass", ["lumped", "consistent"])
def test_measurement_recovers_the_model_eigenvalues(runs, mass):
    measured = measured_frequencies(runs[mass])
    exact = discrete_frequencies(runs[mass].model)
    assert np.abs(measured[:2] / exact[:2] - 1).max() < 1e-4


@pytest.mark.parametrize(("mass", "bound"), [("lumped", 1.5e-3), ("consistent", 8e-3)])
def test_frequencies_match_euler_bernoulli(runs, mass, bound):
    error = measured_frequencies(runs[mass])[:2] / OMEGA_EB - 1
    assert np.abs(error).max() < 1e-2                # what was asked, both mass matrices
    assert np.abs(error).max() < bound               # measured: 8.7e-4 / 5.9e-3
    assert abs(error[0]) < 1e-3                      # mode 1: -7.0e-4 / +2.7e-4


def test_lumped_is_softer_and_more_accurate_than_consistent(runs):
    lumped = measured_frequencies(runs["lumped"])[:2] / OMEGA_EB - 1
    consistent = measured_frequencies(runs["consistent"])[:2] / OMEGA_EB - 1
    assert np.all(lumped < consistent)
    assert lumped[1] < 0 < consistent[1]
    assert np.abs(lumped).max() < np.abs(consistent).max()


@pytest.mark.parametrize("mass", ["lumped", "consistent"])
def test_newmark_conserves_energy_after_the_pulse(runs, mass):
    run = runs[mass]
    e = run.energy()
    assert e[0] > 0
    assert np.abs(e / e[0] - 1).max() < 1e-7         # measured 1.8e-9 / 4.0e-9
    # the stored total (kinetic + strain - work) is constant too: the work stops growing
    total = run.total[run.after_pulse()]
    assert np.abs(total - total[0]).max() < 1e-7 * e[0]
    assert np.ptp(run.work[run.after_pulse()]) < 1e-12 * e[0]


def test_generalized_alpha_dissipates_after_the_pulse(runs):
    run = runs["alpha"]
    e = run.energy()
    t = run.t[run.after_pulse()]
    e = e / e[0]
    half_period = np.pi / OMEGA_EB[0]                # period of mode 1's energy exchange
    window = ((t - t[0]) // half_period).astype(int)
    maxima = np.array([e[window == k].max() for k in range(window.max() + 1)])
    assert maxima.size >= 3
    assert np.all(np.diff(maxima) < 0)               # measured 1.00015, 0.99760, 0.99572
    assert e.max() < 1 + 3e-4                        # in-period oscillation of the scheme
    assert np.diff(e).max() < 3e-4                   # measured 1.5e-4 per step at most
    assert e[-1] < 0.998                             # measured 0.99396 at t = 2.8


def _one_dof_alpha_energy(omega_h: float, rho_inf: float = 0.5, steps: int = 400):
    """Energy history of x'' + omega^2 x = 0 with the solver's generalized-alpha form."""
    am, af = (2 * rho_inf - 1) / (rho_inf + 1), rho_inf / (rho_inf + 1)
    gamma = 0.5 + af - am
    beta = 0.25 * (gamma + 0.5) ** 2
    w2 = omega_h**2                                   # h = 1
    x, v = 0.0, 1.0
    vd = a = -w2 * x
    energy = [0.5 * v * v + 0.5 * w2 * x * x]
    c = (1 - am) / ((1 - af) * beta)
    for _ in range(steps):
        # vd1 = c (x1 - x - v - (1/2 - beta) a) + (am a - af vd) / (1 - af) = -w2 x1
        rest = c * (-x - v - (0.5 - beta) * a) + (am * a - af * vd) / (1 - af)
        x1 = -rest / (c + w2)
        a1 = (x1 - x - v - (0.5 - beta) * a) / beta
        v = v + (1 - gamma) * a + gamma * a1
        x, a, vd = x1, a1, -w2 * x1
        energy.append(0.5 * v * v + 0.5 * w2 * x * x)
    return np.array(energy)


def test_generalized_alpha_one_dof_energy_is_not_monotone():
    """Why step-to-step decay is not asserted above: the scheme itself does not give it."""
    mode2 = _one_dof_alpha_energy(22.0 * H)
    assert np.diff(mode2).max() / mode2[0] > 5e-5     # 8.0e-5: gains energy on some steps
    assert mode2[-1] < mode2[0]                       # while it dissipates on average
    stiff = _one_dof_alpha_energy(2.0)
    assert np.diff(stiff).max() <= 0                  # monotone only for large omega h
