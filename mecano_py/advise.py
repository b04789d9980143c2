"""Model advice: where a model spends its unknowns, and members a cheaper model would do.

``mecano check --advise DECK`` prints :func:`format_advice` of :func:`advise`. The checks
(docs/study.md states each criterion and its tolerance):

- ``rigid-beam``: a beam whose deformation under the deck's loads is at most ``rtol``: as a
  cantilever of its length carrying at its tip every force of the deck (and for dynamics
  an inertia estimate) and the moment of those forces over the model's size, plus (dynamics)
  the tip force that would store all the initial kinetic energy in its bending, its tip
  deflection over its length and its end rotation are both <= rtol; or a beam in series
  with springs whose compliance is <= rtol times the stiffest spring's. Decks with imposed
  motions skip the load estimate (a drive's inertia loads are not known without solving).
- ``fine-mesh``: a straight beam of a static deck, with no distributed load or weight on it,
  in a small-deflection regime (the same estimate <= LINEAR_REGIME), meshed with more
  elements than N = ceil(1 / (2 sqrt(rtol))), the count whose error on a tip-loaded
  cantilever, 1 / (4 N^2) of the deflection, is rtol; or, given a study of an element
  ladder, more elements than the coarsest level whose estimated error is <= rtol.
- ``unused-node``: a deck node referenced by nothing but a rigid body's ``attached`` list;
  ``unused-section``: a section no beam uses.
- ``free-floating``: a connected part (beams, springs, joints, attachments) with no support,
  ground joint, ground spring or imposed motion.
- ``load-on-fixed-dof``: a nodal load with components on supported dofs (they go straight
  into the reaction and deform nothing).
- ``spinning-body``: in a dynamic deck with the material rate relations, a node whose
  inertia about it is axisymmetric (two principal moments within SYMMETRY_RTOL) and whose
  initial angular velocity is dominated (SPIN_DOMINANCE) by a spin about the symmetry axis
  that turns the body by more than SPIN_PER_STEP rad per step: the body-frame nutation
  then limits the step, and ``integrator: {rotations: spatial}`` avoids it (docs/theory.md).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mecano_py.deck.types import DOF_NAMES, DistributedLoad, GravityLoad, NodalLoad
from mecano_py.errors import OptionError

DEFAULT_RTOL = 1e-3      # relative deformation / discretisation error a cheaper model may add
LINEAR_REGIME = 1e-2     # deflection / length below which the response is treated as linear
TIME_SAMPLES = 201       # samples of each time function over [0, end] for its largest value
SYMMETRY_RTOL = 0.02     # two principal moments this close make a body axisymmetric
SPIN_DOMINANCE = 5.0     # spin rate over transverse rate above which a body "spins"
SPIN_PER_STEP = 0.05     # rad of spin per time step above which the frame matters


@dataclass(frozen=True)
class Share:
    """Unknowns of one group: ``kind`` beam | body | nodes | joint | motions."""

    kind: str
    name: str
    nodes: int
    dofs: int          # unknown dofs (free, not attached), or multipliers for constraints
    share: float       # dofs / total unknowns


@dataclass(frozen=True)
class Finding:
    kind: str          # rigid-beam | fine-mesh | unused-node | unused-section | ...
    entity: str        # deck path, e.g. beams.arm
    message: str


@dataclass
class Advice:
    deck: str
    rtol: float
    shares: list[Share]
    total: int
    findings: list[Finding] = field(default_factory=list)


# ----------------------------------------------------------------------------------------------
# where the dofs go
# ----------------------------------------------------------------------------------------------

def dof_shares(deck, model) -> tuple[list[Share], int]:
    """Unknowns per beam (its inner nodes), rigid body, the other deck nodes, each joint.

    A node's unknowns are its dofs that are neither supported nor eliminated by an
    attachment; a joint's are its Lagrange multipliers (one per constraint equation).
    """
    free = (~model.eliminated).sum(axis=1)
    groups: list[tuple[str, str, list[int]]] = []
    owned = np.zeros(model.n_nodes, dtype=bool)
    for name, node in model.rigid_bodies:
        groups.append(("body", name, [node]))
        owned[node] = True
    for b in model.beams:
        inner = list(b.node_indices[1:-1])
        groups.append(("beam", b.name, inner))
        owned[inner] = True
    declared = [model.node_index[n] for n in deck.nodes if not owned[model.node_index[n]]]
    if declared:
        groups.append(("nodes", "deck nodes", declared))
    rows: list[tuple[str, str, int]] = []
    if model.joints is not None:
        count = np.bincount(model.constraint_rows[:, 0], minlength=len(model.joint_names))
        motions = 0
        for j, name in enumerate(model.joint_names):
            if name.startswith("motions["):
                motions += int(count[j])
            else:
                rows.append(("joint", name, int(count[j])))
        if motions:
            rows.append(("motions", "imposed motions", motions))
    sizes = [(k, n, len(nodes), int(free[nodes].sum())) for k, n, nodes in groups]
    sizes += [(k, n, 0, c) for k, n, c in rows]
    total = sum(s[3] for s in sizes)
    return [Share(k, n, nn, d, d / total if total else 0.0) for k, n, nn, d in sizes], total


# ----------------------------------------------------------------------------------------------
# load and stiffness estimates
# ----------------------------------------------------------------------------------------------

def _peak(deck, name: str | None, default_ramp: bool) -> float:
    """Largest |f(t)| over the analysis, f the named deck function (or the default)."""
    a = deck.analysis
    end = a.times[-1] if a.times else a.end
    if name is None:
        return abs(end) if default_ramp else 1.0
    t = np.linspace(0.0, end, TIME_SAMPLES)
    return float(np.max(np.abs(np.broadcast_to(deck.functions[name].value(t), t.shape))))


def load_scale(deck, model) -> tuple[float, float]:
    """(F, M): the sum of every force magnitude the deck applies, weights and (dynamics) an
    inertia estimate included, and of every moment, each at its largest over the analysis.

    Inertia (dynamics): each mass times (|omega_0|^2 size + |v_0|^2 / size), with the
    largest initial angular and linear speeds of the deck; imposed motions are not counted.
    """
    force = moment = 0.0
    for load in deck.loads:
        if isinstance(load, NodalLoad):
            v = float(np.linalg.norm(load.vector)) * _peak(deck, load.function, True)
            if load.kind == "moment":
                moment += v
            else:
                force += v
        elif isinstance(load, DistributedLoad):
            length = sum(model.element_length[b.first_element:b.first_element + b.element_count]
                         .sum() for b in model.beams if b.name == load.beam)
            force += float(np.linalg.norm(load.vector)) * length * _peak(deck, load.function,
                                                                         True)
    mass = float(model.weight.mass.sum()) if model.weight.size else 0.0
    for g in deck.loads:
        if isinstance(g, GravityLoad):
            force += mass * float(np.linalg.norm(g.vector)) * _peak(deck, g.function, False)
    if deck.analysis.type == "dynamic" and deck.initial:
        size = model.length_scale
        w = max(float(np.linalg.norm(i.angular_velocity)) for i in deck.initial.values())
        v = max(float(np.linalg.norm(i.velocity)) for i in deck.initial.values())
        force += mass * (w * w * size + v * v / size)
    return force, moment


def initial_kinetic_bound(deck, model) -> float:
    """An upper bound of the initial kinetic energy of a dynamic deck (J): the whole mass at
    the largest initial linear speed plus the largest angular speed times the model's size;
    0 without initial velocities (or in statics)."""
    if deck.analysis.type != "dynamic" or not deck.initial:
        return 0.0
    mass = float(model.weight.mass.sum()) if model.weight.size else 0.0
    w = max(float(np.linalg.norm(i.angular_velocity)) for i in deck.initial.values())
    v = max(float(np.linalg.norm(i.velocity)) for i in deck.initial.values())
    return 0.5 * mass * (v * v + (w * model.length_scale) ** 2)


def beam_deformation(section, length: float, force: float, moment: float) -> float:
    """max(tip deflection / L, end rotation) of a cantilever of length L, tip force F and
    moment M, with the section's smallest bending, shear and axial stiffnesses:
    d = F L^3 / (3 EI) + M L^2 / (2 EI) + F L / GA + F L / EA; theta = F L^2 / (2 EI)
    + M L / EI + M L / GJ."""
    ei = min(section.EI2, section.EI3)
    ga = min(section.GA2, section.GA3)
    ea, gj = section.EA, section.GJ
    lgt = length
    deflection = (force * lgt**3 / (3 * ei) + moment * lgt**2 / (2 * ei) + force * lgt / ga
                  + force * lgt / ea)
    rotation = force * lgt**2 / (2 * ei) + moment * lgt / ei + moment * lgt / gj
    return max(deflection / lgt, rotation)


def needed_elements(rtol: float) -> int:
    """Smallest N with 1 / (4 N^2) <= rtol (tip-loaded cantilever, two-node one-point
    elements: the relative tip-deflection error is 1 / (4 N^2), measured for N = 1 ... 16)."""
    return max(1, math.ceil(0.5 / math.sqrt(rtol)))


def _spring_stiffness(spring) -> float:
    """Largest translational stiffness of a spring (a table's steepest segment)."""
    if spring.table is not None:
        t = np.array(spring.table, dtype=float)
        return float(np.max(np.abs(np.diff(t[:, 1]) / np.diff(t[:, 0]))))
    k = spring.stiffness[:1] if spring.type == "axial" else spring.stiffness[:3]
    return float(max(k)) if len(k) else 0.0


# ----------------------------------------------------------------------------------------------
# the checks
# ----------------------------------------------------------------------------------------------

def _beam_checks(deck, model, rtol: float, study: dict | None) -> list[Finding]:
    out: list[Finding] = []
    force, moment = load_scale(deck, model)
    moment += force * model.length_scale
    kinetic = initial_kinetic_bound(deck, model)
    distributed = {ld.beam for ld in deck.loads if isinstance(ld, DistributedLoad)}
    gravity = any(isinstance(ld, GravityLoad) for ld in deck.loads)
    static = deck.analysis.type == "static"
    n_needed = needed_elements(rtol)
    study_counts = _study_counts(study, rtol) if study else {}
    for b in model.beams:
        bdef = deck.beams[b.name]
        sec = deck.sections[bdef.section]
        length = float(model.element_length[b.first_element:b.first_element
                                             + b.element_count].sum())
        # a beam started vibrating (initial velocities that are no rigid motion) carries
        # inertia loads ~ m v omega, not m v^2 / size: bound them by the energy, all of the
        # initial kinetic energy T stored in its cantilever bending, F = sqrt(2 T 3 EI / L^3)
        f_vib = math.sqrt(2 * kinetic * 3 * min(sec.EI2, sec.EI3) / length**3)
        d = beam_deformation(sec, length, force + f_vib, moment)
        where = f"beams.{b.name}"
        if d <= rtol and not deck.motions:     # drives load a beam by unknown inertia
            out.append(Finding("rigid-beam", where, (
                f"deforms by at most {d:.2g} of its length under all the deck's loads "
                f"(cantilever estimate, F = {force + f_vib:.3g}, M = {moment:.3g}): a rigid body "
                f"(rigid_bodies with attached nodes) would do within {rtol:g}")))
        else:
            k_bend = 3 * min(sec.EI2, sec.EI3) / length**3
            ends = {deck.beams[b.name].start, deck.beams[b.name].end}
            springs = [s for s in deck.springs.values() if ends & set(s.nodes)]
            k_spring = max((_spring_stiffness(s) for s in springs), default=0.0)
            if k_spring > 0 and k_spring <= rtol * min(k_bend, sec.EA / length):
                names = ", ".join(s.name for s in springs)
                out.append(Finding("rigid-beam", where, (
                    f"is {min(k_bend, sec.EA / length) / k_spring:.3g} times stiffer than "
                    f"the springs it carries ({names}): they take the deformation; a rigid "
                    f"body would change the response by less than {rtol:g}")))
        if b.name in study_counts:
            n_ok, err, quantity = study_counts[b.name]
            if bdef.elements > n_ok:
                out.append(Finding("fine-mesh", where, (
                    f"{bdef.elements} elements; the study reaches a relative error "
                    f"{err:.2g} <= {rtol:g} in {quantity} with {n_ok}")))
            continue
        straight = bdef.arc_center is None
        loaded = b.name in distributed or (gravity and sec.mass > 0)
        if (static and straight and not loaded and d <= LINEAR_REGIME
                and bdef.elements > n_needed):
            out.append(Finding("fine-mesh", where, (
                f"{bdef.elements} elements on a straight beam with end loads only, deflecting "
                f"by at most {d:.2g} of its length (linear regime): {n_needed} elements give "
                f"a relative error 1/(4 N^2) <= {rtol:g}")))
    return out


def _study_counts(study: dict, rtol: float) -> dict[str, tuple[int, float, str]]:
    """{beam: (elements, relative error, quantity)} of the coarsest element level of the
    study whose estimated errors, over |finest|, are all <= rtol."""
    levels = [lv for lv in study.get("levels", []) if lv.get("status") == "completed"]
    rich = study.get("richardson", {})
    out: dict[str, tuple[int, float, str]] = {}
    for lv in levels:          # coarsest first
        worst, worst_q = 0.0, ""
        for q, e in lv.get("estimated_error", {}).items():
            scale = (rich.get(q) or {}).get("reference_norm") or 0.0
            rel = math.inf if e is None else e / scale if scale > 0 else e
            if rel >= worst:
                worst, worst_q = rel, q
        if worst > rtol:
            continue
        for key, value in lv.get("overrides", {}).items():
            parts = key.split(".")
            if parts[0] == "beams" and parts[-1] == "elements" and len(parts) >= 3:
                out.setdefault(".".join(parts[1:-1]), (int(value), worst, worst_q))
    return out


def _unused(deck) -> list[Finding]:
    used: set[str] = set()
    for b in deck.beams.values():
        used |= {b.start, b.end}
    for s in deck.springs.values():
        used |= set(s.nodes)
    for j in deck.joints.values():
        used |= set(j.nodes)
    for m in deck.motions:
        used |= {m.node, m.other}
    for rb in deck.rigid_bodies.values():
        used.add(rb.node)
    used |= {m.node for m in deck.masses.values()}
    used |= {ld.node for ld in deck.loads if isinstance(ld, NodalLoad)}
    used |= set(deck.supports) | set(deck.initial)
    out = []
    for name in deck.nodes:
        if name not in used:
            body = next((rb.name for rb in deck.rigid_bodies.values() if name in rb.attached),
                        None)
            how = f"only attached to rigid body `{body}`" if body else "referenced by nothing"
            out.append(Finding("unused-node", f"nodes.{name}", (
                f"{how}: no beam, spring, joint, load or motion uses it; remove it")))
    sections = {b.section for b in deck.beams.values()}
    for name in deck.sections:
        if name not in sections:
            out.append(Finding("unused-section", f"sections.{name}", "no beam uses it"))
    return out


def _free_parts(deck, model) -> list[Finding]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = model.n_nodes
    pairs = [model.element_nodes]
    grounded = model.fixed.any(axis=1).copy()
    for group in (model.springs, model.joints):
        if group is not None:
            nodes = group.nodes
            both = (nodes >= 0).all(axis=1)
            pairs.append(nodes[both])
            grounded[nodes[~both].max(axis=1)] = True
    if model.attached_node.size:
        pairs.append(np.column_stack([model.attached_node, model.attached_body]))
    edges = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    count, label = connected_components(graph, directed=False)
    out = []
    static = deck.analysis.type == "static"
    for c in range(count):
        members = np.flatnonzero(label == c)
        if grounded[members].any():
            continue
        names = [model.node_names[i] for i in members if model.node_names[i] in deck.nodes]
        shown = ", ".join(f"`{x}`" for x in names[:6]) + (" ..." if len(names) > 6 else "")
        what = ("the static stiffness is singular: support it or connect it" if static else
                "it flies freely (intended for a free flight; otherwise support it)")
        out.append(Finding("free-floating", f"nodes.{names[0]}" if names else "nodes", (
            f"the part with nodes {shown} ({members.size} in all) has no support, ground "
            f"joint, ground spring or imposed motion: {what}")))
    return out


def _loads_on_fixed(deck, model) -> list[Finding]:
    out = []
    for i, load in enumerate(deck.loads):
        if not isinstance(load, NodalLoad):
            continue
        fixed = model.fixed[model.node_index[load.node]]
        base = 3 if load.kind == "moment" else 0
        part = fixed[base:base + 3]
        if load.frame == "body" and not fixed[3:].all() and not part.all():
            continue        # a follower load turns with the node: only all-fixed is certain
        comps = [k for k in range(3) if load.vector[k] != 0 and part[k]]
        if not comps:
            continue
        dofs = ", ".join(DOF_NAMES[base + k] for k in comps)
        whole = all(load.vector[k] == 0 or part[k] for k in range(3))
        what = "the whole load" if whole else "those components"
        out.append(Finding("load-on-fixed-dof", f"loads.{i}", (
            f"{load.kind} on node `{load.node}` acts on its supported dofs {dofs}: {what} "
            "go straight into the reaction and deform nothing")))
    return out


def _spinning_bodies(deck, model) -> list[Finding]:
    a = deck.analysis
    if a.type != "dynamic" or getattr(a.integrator, "rotations", "material") != "material":
        return []
    ni = model.inertia
    out = []
    for row, node in enumerate(ni.node):
        name = model.node_names[node]
        init = deck.initial.get(name)
        if init is None or not any(init.angular_velocity):
            continue
        moments, axes = np.linalg.eigh(ni.inertia[row])
        for k in range(3):
            others = [i for i in range(3) if i != k]
            j1, j2 = moments[others]
            if abs(j1 - j2) > SYMMETRY_RTOL * max(j1, j2):
                continue
            omega = np.asarray(init.angular_velocity, float)   # = body frame at t = 0
            spin = float(abs(omega @ axes[:, k]))
            transverse = float(np.linalg.norm(omega - (omega @ axes[:, k]) * axes[:, k]))
            if spin * a.step <= SPIN_PER_STEP or spin < SPIN_DOMINANCE * transverse:
                continue
            nutation = abs(moments[k] / j1 - 1.0) * spin
            bodies = [rb.name for rb in deck.rigid_bodies.values() if rb.node == name]
            what = f"rigid body `{bodies[0]}`" if bodies else f"node `{name}`"
            out.append(Finding("spinning-body", f"initial.{name}", (
                f"{what} spins at {spin:.3g} rad/s about its symmetry axis ({spin * a.step:.2g}"
                f" rad per step): with the material rate relations the step must resolve its "
                f"body-frame nutation at {nutation:.3g} rad/s; `integrator: {{rotations: "
                f"spatial}}` follows the slow motion of the axis instead, typically 20-75 "
                f"times more accurate at the same step (docs/theory.md)")))
            break
    return out


def advise(deck, model, *, rtol: float = DEFAULT_RTOL, study: dict | None = None) -> Advice:
    """Dof shares and findings for ``deck`` (built into ``model``); ``study`` is the JSON of
    ``mecano study -o`` (an element ladder) to judge meshes by. OptionError for bad rtol."""
    if not 0 < rtol < 1:
        raise OptionError(f"advice tolerance {rtol:g}: expected a number in (0, 1)")
    shares, total = dof_shares(deck, model)
    findings = (_beam_checks(deck, model, rtol, study) + _unused(deck)
                + _free_parts(deck, model) + _loads_on_fixed(deck, model)
                + _spinning_bodies(deck, model))
    return Advice(deck=str(deck.path or "<deck>"), rtol=rtol, shares=shares, total=total,
                  findings=findings)


def load_study(path: str | Path, deck=None) -> dict:
    """The JSON file ``mecano study -o study.json`` wrote; OptionError if it is not one, or,
    given the ``deck`` to advise, if it is not an element ladder of that deck's beams."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise OptionError(f"--study {path}: file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise OptionError(f"--study {path}: not a study JSON file ({exc})") from None
    if not isinstance(data, dict) or "levels" not in data or "richardson" not in data:
        raise OptionError(f"--study {path}: not a study JSON file (no levels)")
    if deck is not None:
        named = {".".join(key.split(".")[1:-1])
                 for lv in data["levels"] if isinstance(lv, dict)
                 for key in (lv.get("overrides") or {})
                 if key.startswith("beams.") and key.endswith(".elements")}
        if not named:
            raise OptionError(f"--study {path}: a `{data.get('ladder', '?')}` ladder of "
                              f"{data.get('deck', '?')}; --advise needs an element ladder "
                              "(mecano study DECK --elements N1,N2,... -o FILE.json)")
        missing = sorted(named - set(deck.beams))
        if missing:
            raise OptionError(f"--study {path}: a study of {data.get('deck', '?')}, whose "
                              f"beam(s) {', '.join(missing)} this deck does not have")
    return data


def format_advice(advice: Advice) -> str:
    lines = ["  where the unknowns go (free dofs of nodes; multipliers of joints):",
             f"    {'group':<28} {'nodes':>6} {'dofs':>7} {'share':>7}"]
    for s in advice.shares:
        label = f"{s.kind} {s.name}" if s.kind not in ("nodes", "motions") else s.name
        nodes = str(s.nodes) if s.kind not in ("joint", "motions") else "-"
        lines.append(f"    {label:<28} {nodes:>6} {s.dofs:>7} {100 * s.share:>6.1f}%")
    lines.append(f"    {'total':<28} {'':>6} {advice.total:>7} {100.0:>6.1f}%")
    if advice.findings:
        lines.append(f"  advice (tolerance {advice.rtol:g}, docs/study.md):")
        for f in advice.findings:
            lines.append(f"    {f.kind}: {f.entity} {f.message}")
    else:
        lines.append(f"  advice (tolerance {advice.rtol:g}): none; no member a cheaper model "
                     "would represent, no unused node, no free part, no load on a fixed dof")
    return "\n".join(lines)
