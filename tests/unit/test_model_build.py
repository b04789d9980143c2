"""Model building by arrays (mecano_py/model.py) against the per-beam construction it replaced.

``_ref_*`` below is the builder as it was before (one beam at a time: ``_beam_points``,
``_frames``, np.tile, np.full, list appends), copied verbatim; the helpers that did not
change (``_springs``, ``_attachments``, ``_joints``) are shared. The new builder must give
the same Model to the bit (every array's bytes, dtype and shape, every name and tuple, the
node index in the same order) on generated decks with straight and arc beams, mixed
formulations and sections, distributed loads, supports, joints, springs and masses; and the
same ModelError (the first offending beam and element named) for zero-length elements and
orientations parallel to an element.
"""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np
import pytest

from mecano_py.deck import loads_deck
from mecano_py.deck.types import DOF_NAMES, Deck, DistributedLoad, GravityLoad, NodalLoad, NodeDef
from mecano_py.elements.beam import FORMULATIONS, BeamGroup
from mecano_py.elements.inertia import NodalInertia, combine, rigid_body_inertia
from mecano_py.errors import ModelError
from mecano_py.functions import DEFAULT_RAMP, ConstantFunction, TimeFunction
from mecano_py.model import (
    BeamInfo,
    Model,
    NodalLoads,
    _attachments,
    _joints,
    _springs,
    build_model,
)
from mecano_py.rotations import cross

# ---------------------------------------------------------------------------------------------
# reference: the per-beam builder before the array version (verbatim but for the names)
# ---------------------------------------------------------------------------------------------


def _ref_frames(axes: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Section triads (k, 3, 3), columns e1 along each axis, e2 from ``orientation``, e3 = e1 x e2.

    Also returns the indices of the axes that ``orientation`` is parallel to.
    """
    e1 = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    o = orientation - (e1 @ orientation)[:, None] * e1
    no = np.linalg.norm(o, axis=1)
    parallel = no <= 1e-6 * np.linalg.norm(orientation)
    e2 = o / np.where(parallel, 1.0, no)[:, None]
    return np.stack([e1, e2, cross(e1, e2)], axis=-1), np.flatnonzero(parallel)


def _ref_beam_points(a: np.ndarray, b: np.ndarray, n: int, center: np.ndarray | None) -> np.ndarray:
    """n + 1 points from a to b: on the straight line, or on the shorter arc about ``center``."""
    s = np.linspace(0.0, 1.0, n + 1)
    if center is None:
        return a + s[:, None] * (b - a)
    ra, rb = a - center, b - center
    # the deck checks the two radii agree to 1e-4; interpolate between them
    radius = np.linalg.norm(ra) + s * (np.linalg.norm(rb) - np.linalg.norm(ra))
    normal = cross(ra, rb)
    normal /= np.linalg.norm(normal)
    angle = np.arctan2(np.linalg.norm(cross(ra, rb)), ra @ rb)
    u = ra / np.linalg.norm(ra)
    v = cross(normal, u)
    pts = center + radius[:, None] * (np.cos(s * angle)[:, None] * u
                                      + np.sin(s * angle)[:, None] * v)
    pts[0], pts[-1] = a, b
    return pts



def _ref_build_model(deck: Deck) -> Model:
    """Nodes (declared, then generated beam nodes), beam elements, supports and loads as arrays.

    Raises ModelError, prefixed with the deck's file, for a deck that parses but cannot
    make a model (an orientation parallel to an arc element, no support, a loose node).
    """
    try:
        return _ref_build(deck)
    except ModelError as exc:
        raise ModelError(f"{deck.path or '<deck>'}: {exc}") from None


def _ref_build(deck: Deck) -> Model:
    names = list(deck.nodes)
    declared = [np.array(deck.nodes[k].x, dtype=float) for k in names]
    index = {k: i for i, k in enumerate(names)}
    size = _ref_model_size(declared)
    coords: list[np.ndarray] = [np.array(declared, dtype=float).reshape(-1, 3)]

    # per beam, arrays of its elements (generated nodes numbered from `from` to `to`)
    e_nodes_l, e_beam_l, frames_l, e_len_l, e_stiff_l, e_form_l = [], [], [], [], [], []
    beams: list[BeamInfo] = []
    first = 0
    for b_i, (bname, bdef) in enumerate(deck.beams.items()):
        a, b = index[bdef.start], index[bdef.end]
        k = bdef.elements
        center = None if bdef.arc_center is None else np.array(bdef.arc_center, dtype=float)
        pts = _ref_beam_points(declared[a], declared[b], k, center)
        start = len(names)
        inner = [f"{bname}.{j}" for j in range(1, k)]
        names.extend(inner)
        index.update(zip(inner, range(start, start + k - 1), strict=True))
        coords.append(pts[1:-1])
        chain = np.concatenate([[a], np.arange(start, start + k - 1), [b]]).astype(np.int64)
        chord = np.diff(pts, axis=0)
        length = np.linalg.norm(chord, axis=1)
        short = np.flatnonzero(length <= 1e-12 * size)
        if short.size:
            raise ModelError(f"beam `{bname}`: element {short[0] + 1} has zero length")
        frames, parallel = _ref_frames(chord, np.array(bdef.orientation, dtype=float))
        if parallel.size:
            raise ModelError(f"beam `{bname}`: orientation {list(bdef.orientation)} is "
                             f"parallel to element {parallel[0] + 1}; choose a vector normal "
                             "to the beam")
        e_nodes_l.append(np.column_stack([chain[:-1], chain[1:]]))
        e_beam_l.append(np.full(k, b_i, dtype=np.int64))
        frames_l.append(frames)
        e_len_l.append(length)
        e_stiff_l.append(np.tile(deck.sections[bdef.section].stiffness, (k, 1)))
        e_form_l.append(np.full(k, bdef.formulation))
        beams.append(BeamInfo(bname, first, k, tuple(chain.tolist())))
        first += k

    def stacked(parts: list[np.ndarray], shape: tuple[int, ...], dtype=float) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(shape, dtype=dtype)

    n = len(names)
    x0 = np.concatenate(coords).reshape(n, 3)
    e_nodes = stacked(e_nodes_l, (0, 2), np.int64)
    e_len = stacked(e_len_l, (0,))
    e_stiff = stacked(e_stiff_l, (0, 6))
    frames = stacked(frames_l, (0, 3, 3))
    offsets = np.repeat(frames[:, None], 2, axis=1)     # node body frame = global at t = 0
    forms = stacked(e_form_l, (0,), str)
    groups = []
    for form in FORMULATIONS:
        sel = np.flatnonzero(forms == form)
        if sel.size:
            groups.append((BeamGroup(e_nodes[sel], e_len[sel], offsets[sel], e_stiff[sel],
                                     np.zeros((sel.size, 6)), form), sel))

    fixed = np.zeros((n, 6), dtype=bool)
    for sname, sdef in deck.supports.items():
        for dof in sdef.dofs:
            fixed[index[sname], DOF_NAMES.index(dof)] = True

    # function 0: f = t (loads naming none), 1: f = 1 (gravity naming none)
    functions: list[TimeFunction] = [DEFAULT_RAMP, ConstantFunction(1.0, name="unit")]
    fn_index = {name: len(functions) + i for i, name in enumerate(deck.functions)}
    functions.extend(deck.functions.values())
    # load rows as arrays: node, vector (k, 3), is_moment, is_follower, function
    parts: list[tuple[np.ndarray, np.ndarray, bool, bool, int]] = []
    for load in deck.loads:
        if isinstance(load, NodalLoad):
            f = 0 if load.function is None else fn_index[load.function]
            parts.append((np.array([index[load.node]]), np.array([load.vector], dtype=float),
                          load.kind == "moment", load.frame == "body", f))
            continue
        if isinstance(load, DistributedLoad):
            f = 0 if load.function is None else fn_index[load.function]
            per_length = {bi: np.array(load.vector, dtype=float)
                          for bi, b in enumerate(beams) if b.name == load.beam}
        else:   # gravity acts through the masses (below), not as loads
            continue
        for bi, q in per_length.items():
            sel = slice(beams[bi].first_element, beams[bi].first_element + beams[bi].element_count)
            # uniform load on a 2-node element: half of q L to each node (consistent)
            half = 0.5 * e_len[sel][:, None] * q                      # (k, 3)
            parts.append((e_nodes[sel].ravel(), np.repeat(half, 2, axis=0), False, False, f))
    count = [p[0].size for p in parts]
    loads = NodalLoads(
        node=stacked([p[0] for p in parts], (0,), np.int64).astype(np.int64),
        vector=stacked([p[1] for p in parts], (0, 3)),
        is_moment=np.repeat([p[2] for p in parts], count).astype(bool),
        is_follower=np.repeat([p[3] for p in parts], count).astype(bool),
        function=np.repeat([p[4] for p in parts], count).astype(np.int64),
    )
    inertia, weight, element_mass = _ref_inertia(deck, index, beams, e_nodes, e_len, frames)
    gravity = tuple((np.array(g.vector, dtype=float), 1 if g.function is None
                     else fn_index[g.function])
                    for g in deck.loads if isinstance(g, GravityLoad))
    velocity = np.zeros((n, 6))
    spatial = np.zeros(n, dtype=bool)
    for node, ini in deck.initial.items():
        velocity[index[node], :3] = ini.velocity
        velocity[index[node], 3:] = ini.angular_velocity
        spatial[index[node]] = ini.frame == "global"
    dynamic = deck.analysis.type == "dynamic"
    grounded = any("ground" in j.nodes for j in deck.joints.values()) or bool(deck.motions)
    if not dynamic and not fixed.any() and not grounded:
        raise ModelError("the model has no support: a static analysis needs at least one "
                         "supported node (e.g. `supports: {root: clamp}`)")
    springs = _springs(deck, index, x0)
    att_node, att_body, att_offset = _attachments(deck, index, x0, fixed)
    joints = _joints(deck, index, x0, fn_index)
    connected = np.zeros(n, dtype=bool)
    connected[att_node] = True
    connected[e_nodes.ravel()] = True
    connected[inertia.node] = True
    if springs is not None:
        connected[springs.nodes[springs.nodes >= 0]] = True
    if joints[0] is not None:
        connected[joints[0].nodes[joints[0].nodes >= 0]] = True
    unused = np.flatnonzero(~connected)
    if unused.size:
        raise ModelError("nodes connected to no element: "
                         + ", ".join(f"`{names[i]}`" for i in unused[:10]))
    return Model(title=deck.title, node_names=tuple(names), x0=x0, fixed=fixed,
                 groups=tuple(groups), element_nodes=e_nodes,
                 element_beam=stacked(e_beam_l, (0,), np.int64), element_length=e_len,
                 element_stiffness=e_stiff, beams=tuple(beams), loads=loads,
                 functions=tuple(functions), length_scale=size, node_index=index,
                 inertia=inertia, weight=weight, gravity=gravity,
                 element_mass=element_mass if dynamic else None,
                 initial_velocity=velocity, initial_spatial=spatial,
                 rigid_bodies=tuple((b.name, index[b.node]) for b in deck.rigid_bodies.values()),
                 springs=springs, spring_names=tuple(deck.springs),
                 attached_node=att_node, attached_body=att_body, attached_offset=att_offset,
                 joints=joints[0], joint_names=joints[1], joint_kinds=joints[2],
                 drive_amplitude=joints[3], drive_function=joints[4],
                 turn_vector=joints[5], turn_function=joints[6])



def _ref_inertia(deck: Deck, index: dict[str, int], beams: list[BeamInfo], e_nodes: np.ndarray,
             e_len: np.ndarray, frames: np.ndarray
             ) -> tuple[NodalInertia, NodalInertia, np.ndarray | None]:
    """Nodal inertia of rigid bodies, point masses and beams; consistent beam mass blocks.

    Beams: half of each element's mass and rotary inertia rho diag(J2 + J3, J2, J3) L / 2
    (section frame, turned to the node frame) go to each end node ("lumped"); with
    ``beam_mass: consistent`` the translational part is the consistent 2-node matrix
    rho A L / 6 [[2, 1], [1, 2]] instead, the rotary part stays lumped. ``weight`` always
    holds the lumped translational mass: the weight of a uniform beam is q L / 2 per node
    either way.
    """
    rows_node, rows_m, rows_s, rows_j = [], [], [], []
    for body in deck.rigid_bodies.values():
        s_, j_o = rigid_body_inertia(body.mass, np.array(body.inertia, dtype=float),
                                     np.array(body.center_of_mass, dtype=float))
        rows_node.append([index[body.node]])
        rows_m.append([body.mass])
        rows_s.append(s_[None])
        rows_j.append(j_o[None])
    for pm in deck.masses.values():
        rows_node.append([index[pm.node]])
        rows_m.append([pm.mass])
        rows_s.append(np.zeros((1, 3)))
        rows_j.append(np.diag(pm.inertia)[None])
    m_el = np.zeros(e_len.shape[0])
    j_el = np.zeros((e_len.shape[0], 3, 3))
    for b in beams:
        sec = deck.sections[deck.beams[b.name].section]
        sel = slice(b.first_element, b.first_element + b.element_count)
        m_el[sel] = sec.mass * e_len[sel]
        j_sec = np.diag([sec.J2 + sec.J3, sec.J2, sec.J3])
        j_el[sel] = frames[sel] @ j_sec @ np.swapaxes(frames[sel], 1, 2) * e_len[sel, None, None]
    consistent = deck.analysis.beam_mass == "consistent"
    beam_rows = (e_nodes.ravel(), np.repeat(0.5 * m_el, 2), np.zeros((2 * m_el.size, 3)),
                 np.repeat(0.5 * j_el, 2, axis=0))

    def table(with_beam_mass: bool) -> NodalInertia:
        node = np.concatenate([np.concatenate(rows_node) if rows_node else [], beam_rows[0]])
        mass = np.concatenate([np.concatenate(rows_m) if rows_m else [],
                               beam_rows[1] if with_beam_mass else 0.0 * beam_rows[1]])
        first = np.concatenate([np.concatenate(rows_s) if rows_s else np.zeros((0, 3)),
                                beam_rows[2]])
        rot = np.concatenate([np.concatenate(rows_j) if rows_j else np.zeros((0, 3, 3)),
                              beam_rows[3]])
        keep = (mass > 0) | (np.abs(rot).reshape(-1, 9).max(axis=1) > 0)
        return combine(node[keep].astype(np.int64), mass[keep], first[keep], rot[keep])

    inertia = table(with_beam_mass=not consistent)
    weight = table(with_beam_mass=True)
    element_mass = None
    if consistent and np.any(m_el > 0):
        element_mass = np.zeros((m_el.size, 12, 12))
        eye = np.eye(3) * (m_el / 6.0)[:, None, None]
        element_mass[:, 0:3, 0:3] = 2 * eye
        element_mass[:, 6:9, 6:9] = 2 * eye
        element_mass[:, 0:3, 6:9] = eye
        element_mass[:, 6:9, 0:3] = eye
    return inertia, weight, element_mass



def _ref_model_size(coords: list[np.ndarray]) -> float:
    if not coords:
        return 1.0
    pts = np.array(coords)
    span = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    return span if span > 0 else 1.0

# ---------------------------------------------------------------------------------------------
# comparison and decks
# ---------------------------------------------------------------------------------------------


def assert_same(a, b, path: str = "model") -> None:
    """a and b equal to the bit: arrays by bytes, dtype and shape; floats by their bits."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), path
        assert a.dtype == b.dtype and a.shape == b.shape, (path, a.dtype, b.dtype, a.shape,
                                                           b.shape)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), path
        assert a.tobytes() == b.tobytes(), f"{path}: equal values, different bits (signed 0?)"
    elif dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, dict):
        assert type(a) is type(b) and list(a) == list(b), f"{path}: keys or their order"
        for k in a:
            assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, float):
        assert isinstance(b, float) and struct.pack("<d", a) == struct.pack("<d", b), path
    elif a is not b and type(a).__module__.startswith("mecano_py") and hasattr(a, "__dict__"):
        assert type(a) is type(b), path          # e.g. a time function: by its attributes
        assert_same(vars(a), vars(b), f"{path}.__dict__")
    else:
        assert type(a) is type(b) and (a is b or a == b), (path, a, b)


def vec(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def generated_deck(seed: int, *, n_straight: int = 40, dynamic: bool = False,
                   consistent: bool = False, max_elements: int = 6) -> str:
    """A deck of straight beams (a chain through every node plus random chords, random
    element counts, orientations and formulations), arcs in tilted planes, two sections
    (one massless), supports, nodal and distributed loads, gravity, a point mass, a rigid
    body, a spring and joints on declared and generated nodes."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-3.0, 3.0, size=(n_straight + 1, 3))
    nodes = {f"p{i}": p for i, p in enumerate(pts)}
    beams = []
    pairs = [(i, i + 1) for i in range(n_straight)]
    pairs += [tuple(rng.choice(n_straight + 1, 2, replace=False)) for _ in range(n_straight // 2)]
    for k, (i, j) in enumerate(pairs):
        axis = pts[j] - pts[i]
        while True:                 # an orientation well away from the axis
            o = rng.normal(size=3)
            if np.linalg.norm(np.cross(o, axis)) > 0.3 * np.linalg.norm(o) * np.linalg.norm(axis):
                break
        n_el = int(rng.integers(1, max_elements + 1)) if rng.random() < 0.6 else 1
        spec = {"section": "heavy" if k % 3 else "light", "from": f"p{i}", "to": f"p{j}",
                "elements": n_el}
        r = rng.random()
        if r < 0.25:
            spec["orientation"] = vec(o)
        elif r < 0.35 and abs(axis[2]) < 0.9 * np.linalg.norm(axis):
            spec["orientation"] = "[-0.0, 0.0, 1.0]" if k % 2 else "[0.0, -0.0, 1.0]"
        elif r < 0.6 and abs(axis[2]) < 0.9 * np.linalg.norm(axis):
            spec["orientation"] = "[0, 0, 1]"
        elif abs(axis[2]) > 0.9 * np.linalg.norm(axis) or r < 0.8:
            spec["orientation"] = vec(o)
        if rng.random() < 0.4:
            spec["formulation"] = "paper"
        beams.append((f"s{k}", spec))
    # arcs: quarter-ish circles in tilted planes, their own end nodes
    for a in range(4):
        c = rng.uniform(-2, 2, size=3)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        radius = rng.uniform(0.5, 2.0)
        t0, t1 = rng.uniform(0, 1), rng.uniform(1.2, 2.8)
        nodes[f"a{a}s"] = c + radius * (math.cos(t0) * q[:, 0] + math.sin(t0) * q[:, 1])
        nodes[f"a{a}e"] = c + radius * (math.cos(t1) * q[:, 0] + math.sin(t1) * q[:, 1])
        spec = {"section": "heavy", "from": f"a{a}s", "to": f"a{a}e",
                "elements": int(rng.integers(1, 9)), "arc": f"{{center: {vec(c)}}}",
                "orientation": vec(q[:, 2] + 0.3 * q[:, 0] * (a % 2))}
        if a % 2:
            spec["formulation"] = "paper"
        # interleave the arcs with the straight beams (deck order is element order)
        beams.insert(int(rng.integers(0, len(beams))), (f"arc{a}", spec))
    nodes["a0s"] = nodes["a0s"]
    # join every arc to the chain (the joints below tie some of them too)
    for a in range(4):
        beams.append((f"link{a}", {"section": "light", "from": f"a{a}e", "to": f"p{3 * a}",
                                   "elements": 2}))
    out = ["mecano: 1", f"title: generated {seed}", "materials:",
           "  alu: {E: 70.0e9, nu: 0.33, density: 2700}", "  foam: {E: 1.0e6, nu: 0.3}",
           "sections:",
           "  heavy: {material: alu, tube: {outer_diameter: 0.05, thickness: 0.002}}",
           "  light: {material: foam, rectangle: {width: 0.02, height: 0.01}}", "nodes:"]
    out += [f"  {name}: {vec(p)}" for name, p in nodes.items()]
    out.append("beams:")
    for name, spec in beams:
        out.append(f"  {name}: {{" + ", ".join(f"{k}: {v}" for k, v in spec.items()) + "}")
    out += ["supports:", "  p0: clamp", f"  p{n_straight}: [x, y, rz]"]
    multi = [name for name, spec in beams if spec["elements"] > 1 and "arc" not in spec]
    out += ["functions:", "  slow: {expression: \"t * t\"}", "loads:",
            f"  - {{node: p{n_straight // 2}, force: {vec(rng.normal(size=3))}}}",
            f"  - {{node: p{n_straight // 3}, moment: {vec(rng.normal(size=3))}, frame: body,"
            " function: slow}",
            "  - {gravity: [0, 0, -9.81]}"]
    for name, _ in beams[::5]:
        out.append(f"  - {{beam: {name}, distributed_force: {vec(rng.normal(size=3))}}}")
    out.append(f"  - {{beam: {multi[0]}, distributed_force: [0, 1, 0], function: slow}}")
    out += ["masses:", f"  tipmass: {{node: p{n_straight - 1}, mass: 2.0, inertia: [0, 0, 0.01]}}",
            "rigid_bodies:", "  hub: {node: p5, mass: 3.0, inertia: [0.1, 0.2, 0.3]}",
            "springs:", "  sp: {nodes: [p1, p7], stiffness: 1000.0}",
            "joints:",
            f"  j1: {{type: hinge, nodes: [a1e, {multi[1]}.1], axis: [0, 0, 1]}}",
            "  j2: {type: spherical, nodes: [ground, a2s]}"]
    if dynamic:
        out.append("initial:\n  p3: {velocity: [0, 0, 1.5], angular_velocity: [0.1, 0, 0]}")
        out.append("analysis: {type: dynamic, end: 0.01, step: 0.001"
                   + (", beam_mass: consistent}" if consistent else "}"))
    else:
        out.append("analysis: {type: static, steps: 1}")
    return "\n".join(out) + "\n"


def compare(deck: Deck) -> Model:
    new = build_model(deck)
    assert_same(new, _ref_build_model(deck))
    return new


@pytest.mark.parametrize("seed", range(6))
def test_generated_decks_identical(seed: int) -> None:
    deck = loads_deck(generated_deck(seed, dynamic=seed % 2 == 1, consistent=seed % 4 == 3))
    model = compare(deck)
    assert model.n_elements > len(deck.beams)           # the decks have multi-element beams
    assert {g.formulation for g, _ in model.groups} == set(FORMULATIONS)
    assert any(bd.arc_center is not None for bd in deck.beams.values())


def test_many_beams_of_many_counts() -> None:
    """300 beams, element counts 1 ... 30 (many stacks of the grouped product)."""
    deck = loads_deck(generated_deck(11, n_straight=300, max_elements=30))
    compare(deck)


def test_counts_where_k_times_1_over_k_is_not_1() -> None:
    """49 (1 / 49) < 1: the last point of a straight beam is a + 1.0 (b - a), as linspace's."""
    counts = (49, 98, 103, 107, 161)
    lines = ["mecano: 1", "title: counts", "materials:", "  alu: {E: 70.0e9, nu: 0.33}",
             "sections:", "  t: {material: alu, tube: {outer_diameter: 0.05, thickness: 0.002}}",
             "nodes:", "  o: [0, 0, 0]"]
    rng = np.random.default_rng(7)
    lines += [f"  e{i}: {vec(rng.uniform(-3, 3, 3))}" for i in range(len(counts))]
    lines.append("beams:")
    lines += [f"  b{i}: {{section: t, from: o, to: e{i}, elements: {k}, orientation: "
              f"{vec(rng.normal(size=3))}}}" for i, k in enumerate(counts)]
    lines += ["supports:", "  o: clamp", "analysis: {type: static, steps: 1}"]
    compare(loads_deck("\n".join(lines) + "\n"))


def test_one_element_truss() -> None:
    """Only one-element members (no generated nodes), every member's own orientation."""
    s = 12
    lines = ["mecano: 1", "title: truss", "materials:", "  alu: {E: 70.0e9, nu: 0.33}",
             "sections:", "  t: {material: alu, tube: {outer_diameter: 0.05, thickness: 0.002}}",
             "nodes:"]
    lines += [f"  n{i}_{j}: [{i}.0, {j}.0, {0.1 * ((i * j) % 3)}]" for j in range(s)
              for i in range(s)]
    lines.append("beams:")
    k = 0
    for j in range(s):
        for i in range(s - 1):
            # signed zeros: -0.0 - 0.0 e1 stays -0.0 in e2 (x members have e1 = (1, 0, 0))
            orient = ("[0, 0.1, 1]", "[-0.0, 0.0, 1.0]", "[0.0, -0.0, 1.0]", "[0, 0, 1]")[k % 4]
            lines.append(f"  m{k}: {{section: t, from: n{i}_{j}, to: n{i + 1}_{j}, "
                         f"orientation: {orient}}}")
            lines.append(f"  d{k}: {{section: t, from: n{j}_{i}, to: n{j}_{i + 1}}}")
            k += 1
    lines += ["supports:", "  n0_0: clamp", "loads:", "  - {node: n3_3, force: [0, 0, 1]}",
              "  - {beam: m7, distributed_force: [0, 0, -2]}",
              "analysis: {type: static, steps: 1}"]
    compare(loads_deck("\n".join(lines) + "\n"))


@pytest.mark.parametrize("name", ["bend45", "deployable_truss", "four_bar", "slider_crank",
                                  "spin_up", "free_flying_beam", "rollup",
                                  "cantilever_tip_load", "heavy_top_joint", "spinning_body"])
def test_input_decks_identical(name: str) -> None:
    from pathlib import Path

    from mecano_py.deck import load_deck
    path = Path(__file__).resolve().parents[2] / "inputs" / f"{name}.yaml"
    compare(load_deck(path))


def test_no_beams() -> None:
    text = ("mecano: 1\ntitle: top\nnodes:\n  pivot: [0, 0, 0]\nrigid_bodies:\n"
            "  top: {node: pivot, mass: 1.0, inertia: [1, 1, 1]}\n"
            "analysis: {type: dynamic, end: 0.01, step: 0.001}\n")
    model = compare(loads_deck(text))
    assert model.n_elements == 0 and model.element_nodes.shape == (0, 2)


# --- errors: a Deck the parser would refuse, made by hand ---


def with_beam(deck: Deck, name: str, **changes) -> Deck:
    beams = dict(deck.beams)
    beams[name] = dataclasses.replace(beams[name], **changes)
    return dataclasses.replace(deck, beams=beams)


def with_node(deck: Deck, name: str, x) -> Deck:
    nodes = dict(deck.nodes)
    nodes[name] = NodeDef(name, tuple(float(v) for v in x))
    return dataclasses.replace(deck, nodes=nodes)


def same_error(deck: Deck) -> str:
    with pytest.raises(ModelError) as new:
        build_model(deck)
    with pytest.raises(ModelError) as ref:
        _ref_build_model(deck)
    assert str(new.value) == str(ref.value)
    return str(new.value)


def test_errors_name_the_first_beam() -> None:
    deck = loads_deck(generated_deck(3))
    names = list(deck.beams)
    straight = [n for n in names if deck.beams[n].arc_center is None]
    # s4 runs from p4 to p5: p5 moved onto p4 makes s4 (and s5, from p5) zero-length
    bad = with_node(deck, "p5", deck.nodes["p4"].x)
    first = min(names.index(n) for n in names
                if {deck.beams[n].start, deck.beams[n].end} <= {"p4", "p5"})
    msg = same_error(bad)
    assert f"beam `{names[first]}`: element 1 has zero length" in msg
    # an orientation along a later beam's axis: the zero length still comes first
    late = straight[-1]
    bd = deck.beams[late]
    axis = np.subtract(deck.nodes[bd.end].x, deck.nodes[bd.start].x)
    assert "zero length" in same_error(with_beam(bad, late, orientation=tuple(axis)))
    # ... and along an earlier beam's axis: the parallel one is named
    early = straight[0]
    bd = deck.beams[early]
    axis = np.subtract(deck.nodes[bd.end].x, deck.nodes[bd.start].x)
    msg = same_error(with_beam(bad, early, orientation=tuple(-2.0 * axis)))
    assert f"beam `{early}`: orientation" in msg and "parallel to element 1" in msg
    # the same beam with both: zero length first (as the per-beam loop checks it first)
    zb = names[first]
    bd = deck.beams[zb]
    msg = same_error(with_beam(bad, zb, orientation=(1.0, 0.0, 0.0)))
    assert f"beam `{zb}`: element 1 has zero length" in msg
    assert msg.startswith("<deck>: ")


def test_parallel_to_an_inner_arc_element() -> None:
    """An arc's orientation along its element 3: that element is named."""
    deck = loads_deck(generated_deck(5))
    arc = next(n for n, b in deck.beams.items() if b.arc_center is not None and b.elements >= 4)
    bd = deck.beams[arc]
    pts = _ref_beam_points(np.array(deck.nodes[bd.start].x), np.array(deck.nodes[bd.end].x),
                           bd.elements, np.array(bd.arc_center))
    chord = pts[3] - pts[2]
    msg = same_error(with_beam(deck, arc, orientation=tuple(chord)))
    assert f"beam `{arc}`" in msg and "parallel to element 3" in msg


def test_straight_beam_of_many_zero_elements() -> None:
    """Elements below 1e-12 of the model size: element 1 of the first such beam."""
    deck = loads_deck(generated_deck(2))
    name = next(n for n, b in deck.beams.items() if b.arc_center is None and b.elements > 1)
    bd = deck.beams[name]
    tiny = tuple(np.array(deck.nodes[bd.start].x) + 1e-13)
    msg = same_error(with_node(deck, bd.end, tiny))
    assert "has zero length" in msg
