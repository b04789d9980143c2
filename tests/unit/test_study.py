"""mecano_py.study: Richardson's order and extrapolation, the ladder, quantities, bookkeeping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mecano_py import api, study
from mecano_py.errors import OptionError


@pytest.fixture(scope="module")
def top():
    return api.load_deck("inputs/heavy_top_joint.yaml")


@pytest.fixture(scope="module")
def bend():
    return api.load_deck("inputs/bend45.yaml")


@pytest.mark.parametrize("h", [(0.04, 0.02, 0.01), (0.03, 0.02, 0.005)])
@pytest.mark.parametrize("p", [1.0, 2.0, 3.5])
def test_observed_order_of_a_pure_power_is_exact(h, p):
    # u(h) = u* + C h^p exactly: the observed order is p to the root finder's tolerance
    # (1e-10) or to round-off for a constant ratio
    u = [3.0 + 7.0 * x**p for x in h]
    got = study.observed_order(h, abs(u[0] - u[1]), abs(u[1] - u[2]))
    assert got == pytest.approx(p, abs=1e-8)


def test_observed_order_undefined():
    assert math.isnan(study.observed_order((0.04, 0.02, 0.01), 1.0, 0.0))   # converged
    assert math.isnan(study.observed_order((0.01, 0.02, 0.04), 1.0, 0.5))   # not refining


def test_richardson_removes_the_leading_term():
    # u(h) = a + C h^2 + D h^3 (vectors): with the observed order, the extrapolation of the
    # two finest levels leaves an error O(h^3), far below the finest level's own error
    h = [0.04, 0.02, 0.01]
    a = np.array([[[1.0, -2.0, 0.5]]])
    c, d = np.array([3.0, 1.0, -2.0]), np.array([0.5, 0.2, 0.1])
    vals = [a + c * x**2 + d * x**3 for x in h]
    star, p, source, observed = study.richardson(h, vals, nominal=2.0)
    assert source == "observed" and p == pytest.approx(2.0, abs=0.05)
    assert study.norm(star - a) < 0.05 * study.norm(vals[-1] - a)
    # pure h^2 with two levels: the nominal order recovers a to round-off
    vals2 = [a + c * x**2 for x in h[1:]]
    star2, p2, source2, _ = study.richardson(h[1:], vals2, nominal=2.0)
    assert source2 == "nominal" and p2 == 2.0
    np.testing.assert_allclose(star2, a, atol=1e-14)


def test_norm_is_the_largest_euclidean_norm_over_nodes_and_times():
    a = np.zeros((2, 3, 3))
    a[1, 2] = [3.0, 4.0, 0.0]
    a[0, 0] = [1.0, 1.0, 1.0]
    assert study.norm(a) == 5.0


def test_parse_quantity(top, bend):
    q = study.parse_quantity("joint:pivot.force", top)
    assert (q.kind, q.name, q.field) == ("joint", "pivot", "force")
    assert study.parse_quantity("node:*.position", bend).name == "*"
    assert study.parse_quantity("energy", bend).kind == "energy"
    for text, words in [("node:com.velocity", "dynamics only"),
                        ("node:bend.1.position", "unknown node `bend.1`"),
                        ("joint:pivot.angle", "spherical joint has no angle"),
                        ("node:tip", "expected node:NAME.FIELD")]:
        deck = top if "pivot" in text else bend
        with pytest.raises(OptionError, match=words.replace(".", r"\.")):
            study.parse_quantity(text, deck)


def test_build_ladder_sorts_coarse_first_and_refines_together(top):
    kind, levels = study.build_ladder(top, steps=[0.001, 0.004, 0.002], tolerance=[1e-8])
    assert kind == "steps"
    assert [lv.resolution for lv in levels] == [0.004, 0.002, 0.001]
    assert levels[0].overrides == {"analysis.step": "0.004", "analysis.tolerance": "1e-08"}
    kind, levels = study.build_ladder(top, tolerance=[1e-4, 1e-8, 1e-6])
    assert kind == "tolerance" and [lv.label for lv in levels] == ["tol=0.0001", "tol=1e-06",
                                                                   "tol=1e-08"]
    with pytest.raises(OptionError, match="repeats"):
        study.build_ladder(top, steps=[0.002, 0.002])


def test_parse_elements(bend):
    assert study.parse_elements(["4,8"], bend) == {"bend": [4, 8]}
    assert study.parse_elements(["bend=2,4,8"], bend) == {"bend": [2, 4, 8]}
    with pytest.raises(OptionError, match="must be positive"):
        study.parse_elements(["bend=0,4"], bend)


def test_values_on_common_times_match_or_interpolate():
    lv = study.Level("x", {}, 1.0, times=np.array([0.0, 0.1, 0.2]),
                     values={"q": np.array([0.0, 1.0, 4.0]).reshape(3, 1, 1)})
    got = study._on_times(lv, "q", np.array([0.1 + 1e-13, 0.15, 0.2]), step=0.1)
    np.testing.assert_allclose(got.ravel(), [1.0, 2.5, 4.0])


def test_errors_are_the_differences_of_independent_runs():
    # the study's bookkeeping (temporary files, the named-node selection, the max norm)
    # against runs made here in memory, read from their final states: equal to round-off
    deck = "inputs/cantilever_tip_load.yaml"
    fixed = {"analysis.steps": "4"}
    res = study.run_study(deck, elements=["cantilever=5,10,20"], fixed=fixed,
                          quantities=["node:tip.position", "node:*.position"])
    finals = {}
    for n in (5, 10, 20):
        d = api.load_deck(deck, overrides=fixed | {"beams.cantilever.elements": str(n)})
        m = api.build_model(d)
        r = api.solve(m, d)
        finals[n] = r.state.x[[m.node_index["root"], m.node_index["tip"]]]
    for lv, n in zip(res.levels, (5, 10, 20), strict=True):
        tip = np.linalg.norm(finals[n][1] - finals[20][1])
        assert lv.error["node:tip.position"] == pytest.approx(tip, rel=1e-9, abs=1e-12)
        both = np.linalg.norm(finals[n] - finals[20], axis=1).max()
        assert lv.error["node:*.position"] == pytest.approx(both, rel=1e-9, abs=1e-12)
    assert res.levels[0].steps == 4
