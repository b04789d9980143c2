"""mecano_py.advise and `mecano check --advise`: dof shares and each finding on a small deck."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mecano_py import advise, api, study

HEAD = """mecano: 1
sections:
  soft: {stiffness: {EA: 1.0e4, GA2: 1.0e4, GA3: 1.0e4, GJ: 1.0, EI2: 1.0, EI3: 1.0}}
"""
STIFF = "{EA: 1.0e12, GA2: 1.0e12, GA3: 1.0e12, GJ: 1.0e9, EI2: 1.0e9, EI3: 1.0e9}"


def _stiff(text: str) -> str:
    return text.replace("{EA: 1.0e4, GA2: 1.0e4, GA3: 1.0e4, GJ: 1.0, EI2: 1.0, EI3: 1.0}", STIFF)

# a cantilever of length 1 (EI = 1) under a tip force 0.5: the deflection estimate is ~1,
# far from rigid and from linear, and 4 elements are not too many: no finding
CLEAN = HEAD + """
nodes: {root: [0, 0, 0], tip: [1, 0, 0]}
beams: {arm: {section: soft, from: root, to: tip, elements: 4}}
supports: {root: clamp}
loads:
  - {node: tip, force: [0, 0.5, 0]}
"""


def _advice(text: str, **kw) -> advise.Advice:
    deck = api.loads_deck(text, source="t.yaml")
    return advise.advise(deck, api.build_model(deck), **kw)


def _kinds(a: advise.Advice) -> list[tuple[str, str]]:
    return [(f.kind, f.entity) for f in a.findings]


def test_clean_deck_has_no_finding_and_its_dofs_add_up():
    a = _advice(CLEAN)
    assert a.findings == []
    shares = {(s.kind, s.name): s for s in a.shares}
    assert shares["beam", "arm"].nodes == 3 and shares["beam", "arm"].dofs == 18
    assert shares["nodes", "deck nodes"].dofs == 6            # the tip; the root is clamped
    assert a.total == 24 == api.build_model(api.loads_deck(CLEAN)).n_free
    assert sum(s.share for s in a.shares) == pytest.approx(1.0)
    assert "advice (tolerance 0.001): none" in advise.format_advice(a)


def test_joint_multipliers_count_as_unknowns():
    deck = api.load_deck("inputs/heavy_top_joint.yaml")
    a = advise.advise(deck, api.build_model(deck))
    got = {(s.kind, s.name): s.dofs for s in a.shares}
    assert got == {("body", "disk"): 6, ("joint", "pivot"): 3}   # spherical: 3 equations
    assert a.total == 9
    assert _kinds(a) == [("spinning-body", "initial.com")]    # see the test below


def test_a_fast_spinning_axisymmetric_body_is_pointed_to_spatial_rates():
    deck = api.load_deck("inputs/heavy_top_joint.yaml")
    a = advise.advise(deck, api.build_model(deck))
    (finding,) = a.findings
    # J_c = diag(m a^2/4, m a^2/2, m a^2/4): nutation (J_s/J_t - 1) * 150 = 150 rad/s
    assert "spins at 150 rad/s" in finding.message and "0.15 rad per step" in finding.message
    assert "nutation at 150 rad/s" in finding.message and "rotations: spatial" in finding.message
    text = Path("inputs/heavy_top_joint.yaml").read_text()
    for changed in (text.replace("rho_inf: 0.9}", "rho_inf: 0.9, rotations: spatial}"),
                    text.replace("step: 0.001", "step: 0.0001"),          # 0.015 rad/step
                    text.replace("angular_velocity: [0, 150,", "angular_velocity: [0, 15,")):
        assert changed != text
        d = api.loads_deck(changed)
        assert advise.advise(d, api.build_model(d)).findings == [], changed


def test_stiff_beam_under_small_loads_is_rigid():
    # EI = 1e9, F = 0.5, L = 1, M = F * size = 0.5: deflection ~ 1e-9 << 1e-3
    a = _advice(_stiff(CLEAN))
    assert _kinds(a) == [("rigid-beam", "beams.arm")]
    assert "rigid body" in a.findings[0].message


def test_beam_much_stiffer_than_its_spring_is_rigid():
    # the cantilever (3 EI / L^3 = 3, EA / L = 1e4) carries a ground spring of k = 1e-3:
    # 3e3 times softer, so the spring takes the deformation (the load alone would not say so)
    text = ("springs: {s: {nodes: [tip, ground], stiffness: 1.0e-3, ground: [1, -1, 0]}}\n"
            + CLEAN)
    a = _advice(text)
    assert _kinds(a) == [("rigid-beam", "beams.arm")]
    assert "springs it carries (s)" in a.findings[0].message
    assert _advice(text, rtol=1e-4).findings == []     # 3e3 < 1 / 1e-4: not at 1e-4


def test_straight_beam_in_the_linear_regime_is_meshed_too_finely():
    # F = 2e-3: estimate ~5e-3 (between rtol and the linear regime); 40 > 16 elements
    text = CLEAN.replace("elements: 4", "elements: 40").replace("0.5, 0", "2.0e-3, 0")
    a = _advice(text)
    assert _kinds(a) == [("fine-mesh", "beams.arm")]
    assert "16 elements" in a.findings[0].message
    assert advise.needed_elements(1e-3) == 16
    # 16 elements: enough, no finding; an arc or a distributed load needs its elements
    assert _advice(text.replace("elements: 40", "elements: 16")).findings == []
    spread = text + "  - {beam: arm, distributed_force: [0, 1.0e-3, 0]}\n"
    assert _advice(spread).findings == []


def test_needed_elements_meets_the_cantilever_error():
    # the rule's premise, measured: a linear tip-loaded cantilever with N two-node elements
    # has a relative tip-deflection error 1 / (4 N^2) (to 1e-3 relative: shear adds 3e-5)
    p, ei, ga = 1e-6, 1.0, 1.0e4
    exact = p / (3 * ei) + p / ga
    for n in (2, 8):
        deck = api.loads_deck(CLEAN.replace("elements: 4", f"elements: {n}")
                              .replace("0.5, 0", f"{p}, 0"))
        model = api.build_model(deck)
        v = api.solve(model, deck).state.x[model.node_index["tip"], 1]
        assert (exact - v) / exact == pytest.approx(1 / (4 * n * n), rel=1e-3)


def test_mesh_judged_by_a_study(tmp_path):
    # bend45 over 4, 8, 16 elements: the estimated tip error over |tip| falls below 1e-3
    # at 16 (measured 5.9e-4 with the Richardson value); a 32-element deck is too fine
    res = study.run_study("inputs/bend45.yaml", elements=["4,8,16"],
                          quantities=["node:tip.position"])
    path = tmp_path / "study.json"
    study.write_json(res, path)
    data = advise.load_study(path)
    deck = api.load_deck("inputs/bend45.yaml", overrides={"beams.bend.elements": "32"})
    a = advise.advise(deck, api.build_model(deck), study=data)
    assert _kinds(a) == [("fine-mesh", "beams.bend")]
    assert "with 16" in a.findings[0].message
    deck8 = api.load_deck("inputs/bend45.yaml")
    assert advise.advise(deck8, api.build_model(deck8), study=data).findings == []


def test_unused_attached_node_and_section():
    text = HEAD + """
nodes: {c: [0, 0, 0], spare: [1, 0, 0]}
rigid_bodies: {b: {node: c, mass: 1, inertia: [1, 1, 1], attached: [spare]}}
supports: {c: clamp}
"""
    a = _advice(text)
    assert sorted(_kinds(a)) == [("unused-node", "nodes.spare"),
                                 ("unused-section", "sections.soft")]
    assert "only attached to rigid body `b`" in a.findings[0].message


def test_free_floating_part_in_statics():
    text = CLEAN + """  - {node: far, force: [0, 0.1, 0]}
""".replace("far", "b")
    text = text.replace("tip: [1, 0, 0]}", "tip: [1, 0, 0], a: [0, 2, 0], b: [1, 2, 0]}")
    text = text.replace("elements: 4}}", "elements: 4}, loose: {section: soft, from: a, "
                                         "to: b, elements: 2}}")
    a = _advice(text)
    assert _kinds(a) == [("free-floating", "nodes.a")]
    assert "singular" in a.findings[0].message and "(3 in all)" in a.findings[0].message


def test_load_on_fixed_dofs():
    text = CLEAN + "  - {node: root, force: [1, 0, 0]}\n  - {node: root, moment: [0, 0, 2]}\n"
    a = _advice(text)
    assert _kinds(a) == [("load-on-fixed-dof", "loads.1"), ("load-on-fixed-dof", "loads.2")]
    assert "dofs x:" in a.findings[0].message and "dofs rz:" in a.findings[1].message


def test_check_advise_command(mecano, tmp_path):
    deck = tmp_path / "d.yaml"
    deck.write_text(_stiff(CLEAN), encoding="utf-8")
    result = mecano("check", "--advise", deck)
    assert result.exit_code == 0, result.stderr
    assert "beam arm" in result.stdout and "rigid-beam: beams.arm" in result.stdout
    assert "where the unknowns go" not in mecano("check", deck).stdout
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"x": 1}), encoding="utf-8")
    for args in (("--advise", "--study", bad), ("--study", bad), ("--advise",
                                                                   "--advise-rtol", "2")):
        r = mecano("check", *args, deck)
        assert r.exit_code == 2 and r.stderr.count("\n") == 1, r.stderr
