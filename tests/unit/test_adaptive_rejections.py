"""The warning of an error-controlled run whose attempts are often rejected
(solvers/adaptive.py: rejection_warnings), on the spin-up deck where it was found: with
rho_inf 0.9 its weakly damped bending modes start ringing once the steps reach ~0.03 s
(t ~ 10 s), the estimate then jumps 0.3 ... 1.2 from step to step and ~10 % of the attempts
are rejected; with rho_inf 0.7 the same run has a handful."""

from __future__ import annotations

from pathlib import Path

import pytest

from mecano_py import api
from mecano_py.deck.overrides import parse_assignments
from mecano_py.solvers.adaptive import (
    REJECTED_SHARE,
    REJECTIONS_NOTED,
    AdaptiveSettings,
    rejection_warnings,
)
from mecano_py.solvers.dynamic import IntegratorParams

SPIN_UP = Path(__file__).resolve().parents[2] / "inputs" / "spin_up.yaml"


def _settings(rejections: list) -> AdaptiveSettings:
    s = AdaptiveSettings(end=1.0, integrator=IntegratorParams(0.0, 0.0, 0.25, 0.5), rtol=1e-3)
    s.rejected.extend(rejections)
    return s


def test_thresholds_count_error_rejections_only():
    """At least REJECTIONS_NOTED error rejections and REJECTED_SHARE of the attempts; Newton
    failures (reason not "error") count as attempts but are not what the message explains."""
    n = REJECTIONS_NOTED
    errors = [(0.1 * i, 0.01, 1.5, "error") for i in range(n)]
    accepted_at_share = round(n / REJECTED_SHARE) - n     # n of n / share attempts
    assert rejection_warnings(_settings(errors), accepted_at_share)
    assert not rejection_warnings(_settings(errors), accepted_at_share + 1)
    assert not rejection_warnings(_settings(errors[:-1]), 0)       # too few to be a pattern
    failures = [(0.1 * i, 0.01, float("nan"), "no progress") for i in range(n)]
    assert not rejection_warnings(_settings(errors[:-1] + failures), 0)
    text = rejection_warnings(_settings(errors), 0, rho_inf=0.9)[0]
    # 90 % of them from the third (20 // 10 = 2nd index) rejection's time
    assert text.startswith(f"{n} of {n} error-controlled attempts were rejected (100 %, 90 % "
                           "of them from t = 0.2)")
    assert "this run's: 0.9" in text


def _spin_up(rho_inf: float) -> api.RunResult:
    deck = api.load_deck(SPIN_UP, overrides=parse_assignments(
        ["analysis.end=12", "analysis.accuracy.rtol=1e-3",
         f"analysis.integrator.rho_inf={rho_inf}"]))
    return api.solve(api.build_model(deck), deck, output=None)


@pytest.mark.parametrize("rho_inf", [0.9, 0.7])
def test_the_spin_up_is_told_when_its_steps_are_rejected(rho_inf):
    """rho_inf 0.9: the warning, with the counts of the run (the stored steps' `rejected`
    sum to the rejections; attempts = accepted steps + rejections + Newton failures, `cuts`);
    rho_inf 0.7: none. Measured:
    37 of 355 attempts (0.9) and 3 of 161 (0.7), so the share threshold (5 %) sits between
    them with a factor 2 either way."""
    result = _spin_up(rho_inf)
    assert result.status == "completed"
    rejected = sum(r.rejected for r in result.records)
    attempts = result.steps - 1 + rejected + sum(r.cuts for r in result.records)
    notes = [w for w in result.warnings if "error-controlled attempts were rejected" in w]
    if rho_inf == 0.9:
        assert rejected >= 2 * REJECTED_SHARE * attempts
        assert notes and notes[0].startswith(f"{rejected} of {attempts} ")
        assert "this run's: 0.9" in notes[0]
    else:
        assert rejected <= 0.5 * REJECTED_SHARE * attempts
        assert not notes
