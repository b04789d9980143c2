"""Deck -> Model: node table, dof numbering, element groups as arrays, loads as arrays.

The model is immutable once built; the solvers advance a separate state. Every node has
six dofs: three translations (global frame) and three material spins (node body frame,
which is the global frame at t = 0), in that order.
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import field
from itertools import chain
from typing import TYPE_CHECKING

import numpy as np

from mecano_py._fastclass import dataclass
from mecano_py.collector import paused
from mecano_py.deck.types import DOF_NAMES, Deck, DistributedLoad, GravityLoad, NodalLoad
from mecano_py.elements.beam import FORMULATIONS, BeamGroup
from mecano_py.elements.inertia import NodalInertia, combine, rigid_body_inertia
from mecano_py.errors import ModelError
from mecano_py.functions import DEFAULT_RAMP, ConstantFunction, TimeFunction
from mecano_py.rotations import cross

if TYPE_CHECKING:   # imported where used: a model without joints or springs never loads them
    from mecano_py.constraints.joints import JointGroup
    from mecano_py.elements.springs import SpringGroup


@dataclass(frozen=True)
class NodalLoads:
    """Point loads, one row each: force or moment, dead (global) or follower (body frame)."""

    node: np.ndarray          # (k,) node index
    vector: np.ndarray        # (k, 3) amplitude, global or body components
    is_moment: np.ndarray     # (k,) bool
    is_follower: np.ndarray   # (k,) bool
    function: np.ndarray      # (k,) index into Model.functions

    @property
    def size(self) -> int:
        return int(self.node.shape[0])


@dataclass(frozen=True)
class BeamInfo:
    name: str
    first_element: int
    element_count: int
    node_indices: tuple[int, ...]   # from `from` to `to`, generated nodes in between


@dataclass(frozen=True)
class Model:
    title: str
    node_names: tuple[str, ...]
    x0: np.ndarray                      # (n, 3) reference positions
    fixed: np.ndarray                   # (n, 6) bool: dof removed by a support
    groups: tuple[tuple[BeamGroup, np.ndarray], ...]   # group, global element indices
    element_nodes: np.ndarray           # (m, 2)
    element_beam: np.ndarray            # (m,) index into beams
    element_length: np.ndarray          # (m,)
    element_stiffness: np.ndarray       # (m, 6)
    beams: tuple[BeamInfo, ...]
    loads: NodalLoads
    functions: tuple[TimeFunction, ...]
    length_scale: float                 # size of the model, scales moments and rotations in norms
    node_index: dict[str, int] = field(repr=False, default_factory=dict)
    # inertia (dynamics) and gravity (both analyses); see mecano_py/elements/inertia.py
    inertia: NodalInertia = field(default_factory=NodalInertia.empty)   # in the mass matrix
    weight: NodalInertia = field(default_factory=NodalInertia.empty)    # carries gravity
    gravity: tuple[tuple[np.ndarray, int], ...] = ()    # (vector, function index)
    element_mass: np.ndarray | None = None   # (m, 12, 12) consistent translational beam mass
    initial_velocity: np.ndarray | None = None   # (n, 6): v global, angular velocity as given
    initial_spatial: np.ndarray | None = None    # (n,) bool: angular velocity given globally
    rigid_bodies: tuple[tuple[str, int], ...] = ()    # (name, node index)
    springs: SpringGroup | None = None        # springs, dampers and bushings
    spring_names: tuple[str, ...] = ()
    # nodes attached to rigid bodies, eliminated: x_a = x_b + R_b p, R_a = R_b
    attached_node: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    attached_body: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    attached_offset: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # joints and imposed motions (mecano_py/constraints/joints.py)
    joints: JointGroup | None = None
    joint_names: tuple[str, ...] = ()          # hidden joints of node motions: `motions[i]`
    joint_kinds: tuple[str, ...] = ()
    drive_amplitude: np.ndarray | None = None  # (k, 7): rows 0..5 and the hinge angle
    drive_function: np.ndarray | None = None   # (k, 7) int, -1: not driven
    turn_vector: np.ndarray | None = None      # (k, 3) rotation motions: axis * amplitude
    turn_function: np.ndarray | None = None    # (k,) int, -1: the ground does not turn

    @property
    def constraint_rows(self) -> np.ndarray:
        """(c, 2) (joint, row) of every equation; row 6 is a driven hinge angle."""
        if self.joints is None:
            return np.zeros((0, 2), dtype=np.int64)
        act = np.zeros((self.joints.size, 7), dtype=bool)
        act[:, :6] = self.joints.active
        act |= self.drive_function >= 0
        return np.argwhere(act)

    @property
    def n_constraints(self) -> int:
        return int(self.constraint_rows.shape[0])

    @property
    def eliminated(self) -> np.ndarray:
        """(n, 6) bool: dofs that are not unknowns (supported, or of an attached node)."""
        out = self.fixed.copy()
        out[self.attached_node] = True
        return out

    @property
    def node_map(self) -> np.ndarray | None:
        """(n,) the node whose dofs carry each node (the body's node for attached ones)."""
        if self.attached_node.size == 0:
            return None
        out = np.arange(self.n_nodes)
        out[self.attached_node] = self.attached_body
        return out

    @property
    def block_nodes(self) -> np.ndarray:
        """(m + k + j, 2) nodes of every two-node block: beam elements, springs, joints.

        Then joints. A ground end is mapped to the other node: the kernels' blocks for the
        ground are zero, so they add nothing there.
        """
        parts = [self.element_nodes]
        for group in (self.springs, self.joints):
            if group is not None:
                sn = group.nodes
                parts.append(np.where(sn < 0, sn[:, ::-1], sn))
        return np.concatenate(parts) if len(parts) > 1 else self.element_nodes

    @property
    def n_nodes(self) -> int:
        return len(self.node_names)

    @property
    def n_elements(self) -> int:
        return int(self.element_nodes.shape[0])

    @property
    def n_dofs(self) -> int:
        return 6 * self.n_nodes

    @property
    def n_free(self) -> int:
        return int((~self.fixed).sum())

    @property
    def supported_nodes(self) -> np.ndarray:
        return np.flatnonzero(self.fixed.any(axis=1))

    def summary(self) -> dict[str, int]:
        return {"nodes": self.n_nodes, "beams": len(self.beams), "elements": self.n_elements,
                "supports": int(self.supported_nodes.size), "loads": self.loads.size,
                "dofs": self.n_dofs, "free dofs": self.n_free}


def _frames(axes: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Section triads (k, 3, 3), columns e1 along each axis, e2 from ``orientation``, e3 = e1 x e2.

    Also returns the indices of the axes that ``orientation`` is parallel to.
    """
    e1 = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    o = orientation - (e1 @ orientation)[:, None] * e1
    no = np.linalg.norm(o, axis=1)
    parallel = no <= 1e-6 * np.linalg.norm(orientation)
    e2 = o / np.where(parallel, 1.0, no)[:, None]
    return np.stack([e1, e2, cross(e1, e2)], axis=-1), np.flatnonzero(parallel)


def _beam_points(a: np.ndarray, b: np.ndarray, n: int, center: np.ndarray | None) -> np.ndarray:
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


def build_model(deck: Deck) -> Model:
    """Nodes (declared, then generated beam nodes), beam elements, supports and loads as arrays.

    Raises ModelError, prefixed with the deck's file, for a deck that parses but cannot
    make a model (an orientation parallel to an arc element, no support, a loose node).
    """
    # a large deck's build makes ~2 tracked objects per beam (BeamInfo, its node tuple) and
    # no cycles: a full collection over the deck's objects would cost more than the build
    try:
        with paused():
            return _build(deck)
    except ModelError as exc:
        raise ModelError(f"{deck.path or '<deck>'}: {exc}") from None


@dataclass(frozen=True)
class _Elements:
    """The beams' elements as arrays (element order: beam by beam, from `from` to `to`)."""

    names: list[str]            # generated node names `beam.j`, in node order
    x_inner: np.ndarray         # (g, 3) their reference positions
    nodes: np.ndarray           # (m, 2) int64
    beam: np.ndarray            # (m,) int64 index into the deck's beams
    length: np.ndarray          # (m,)
    frames: np.ndarray          # (m, 3, 3) section triads, columns e1 (axis), e2, e3
    stiffness: np.ndarray       # (m, 6)
    formulation: np.ndarray     # (m,) int64 index into FORMULATIONS
    section: np.ndarray         # (m,) int64 index into ``sections``
    sections: list[str]         # names of the sections the beams use
    infos: list[BeamInfo]


def _beam_elements(deck: Deck, x: np.ndarray, index: dict[str, int], size: float) -> _Elements:
    """Elements of all beams at once: straight beams as arrays, arcs one by one.

    The arithmetic is that of the per-beam construction (``_beam_points``, ``_frames`` on
    each beam's elements), operation for operation, so the arrays are the same to the bit:
    points j (1 / k) along b - a with the last at s = 1, the projection of the orientation
    by one (k, 3) @ (3,) product per beam (made as a stack of them, beams grouped by k).
    Raises ModelError for the first beam (deck order) with a zero-length element or an
    orientation parallel to an element.
    """
    defs = list(deck.beams.values())
    bnames = list(deck.beams)
    nb = len(defs)
    if nb == 0:
        z = np.zeros(0, dtype=np.int64)
        return _Elements(names=[], x_inner=np.zeros((0, 3)), nodes=np.zeros((0, 2), np.int64),
                         beam=z, length=np.zeros(0), frames=np.zeros((0, 3, 3)),
                         stiffness=np.zeros((0, 6)), formulation=z, section=z, sections=[],
                         infos=[])
    sec_index: dict[str, int] = {}
    orient_index: dict[tuple, int] = {}
    # one list per column (no tuple per beam: fewer objects for the garbage collector)
    a_l = [index[d.start] for d in defs]
    b_l = [index[d.end] for d in defs]
    k_l = [d.elements for d in defs]
    b_a = np.array(a_l, dtype=np.int64)
    b_b = np.array(b_l, dtype=np.int64)
    counts = np.array(k_l, dtype=np.int64)
    b_sec = np.array([sec_index.setdefault(d.section, len(sec_index)) for d in defs],
                     dtype=np.int64)
    b_orient = np.array([orient_index.setdefault(tuple(d.orientation), len(orient_index))
                         for d in defs], dtype=np.int64)
    b_form = np.array([FORMULATIONS.index(d.formulation) for d in defs], dtype=np.int64)
    arcs = [i for i, d in enumerate(defs) if d.arc_center is not None]
    m = int(counts.sum())
    first = np.cumsum(counts) - counts                       # first element of each beam
    n_decl = x.shape[0]
    inner_first = np.cumsum(counts - 1) - (counts - 1)       # first generated node, from 0
    beam = np.repeat(np.arange(nb, dtype=np.int64), counts)
    j = np.arange(m, dtype=np.int64) - first[beam]           # element number in its beam
    k_e = counts[beam]
    last = j == k_e - 1
    xa_e = x[b_a[beam]]

    # nodes: `from`, then generated nodes n_decl + inner_first + 0 .. k - 2, then `to`
    g0 = n_decl + inner_first[beam] + j                      # node after element j
    e_nodes = np.empty((m, 2), dtype=np.int64)
    e_nodes[:, 0] = np.where(j == 0, b_a[beam], g0 - 1)
    e_nodes[:, 1] = np.where(last, b_b[beam], g0)

    # straight beams: s_j = j (1 / k) (np.linspace), the last point s = 1, p = a + s (b - a)
    d = (x[b_b] - x[b_a])[beam]
    step = 1.0 / k_e
    s0 = j * step
    s1 = np.where(last, 1.0, (j + 1) * step)
    p0 = xa_e + s0[:, None] * d
    chord = (xa_e + s1[:, None] * d) - p0
    n_inner = int((counts - 1).sum())
    x_inner = np.empty((n_inner, 3))
    inner = j > 0                                            # element starts at a generated node
    x_inner[(inner_first[beam] + j - 1)[inner]] = p0[inner]
    for bi in arcs:                                          # arcs: their own points
        k = int(counts[bi])
        pts = _beam_points(x[b_a[bi]], x[b_b[bi]], k,
                           np.array(defs[bi].arc_center, dtype=float))
        x_inner[inner_first[bi]:inner_first[bi] + k - 1] = pts[1:-1]
        chord[first[bi]:first[bi] + k] = np.diff(pts, axis=0)

    length = np.linalg.norm(chord, axis=1)
    short = length <= 1e-12 * size
    # each beam's own orientation (keys equal as numbers may differ in the sign of a zero)
    orient = np.fromiter(chain.from_iterable(d.orientation for d in defs), dtype=float,
                         count=3 * nb).reshape(nb, 3)
    onorm = np.array([np.linalg.norm(np.array(o, dtype=float)) for o in orient_index])
    # zero-length elements (an error below) would warn of 0 / 0 in their frames
    quiet = np.errstate(divide="ignore", invalid="ignore") if short.any() else nullcontext()
    with quiet:
        frames, parallel = _frames_grouped(chord, orient[beam], onorm[b_orient][beam],
                                           counts, first)
    bad_short = np.flatnonzero(short)
    bad_par = np.flatnonzero(parallel)
    if bad_short.size or bad_par.size:
        bs = int(beam[bad_short[0]]) if bad_short.size else nb
        bp = int(beam[bad_par[0]]) if bad_par.size else nb
        if bs <= bp:
            raise ModelError(f"beam `{bnames[bs]}`: element {int(j[bad_short[0]]) + 1} has zero "
                             "length")
        raise ModelError(f"beam `{bnames[bp]}`: orientation {list(defs[bp].orientation)} is "
                         f"parallel to element {int(j[bad_par[0]]) + 1}; choose a vector "
                         "normal to the beam")

    names: list[str] = []
    infos: list[BeamInfo] = []
    for bname, a, b, k, f, g in zip(bnames, a_l, b_l, k_l, first.tolist(),
                                    (n_decl + inner_first).tolist(), strict=True):
        if k == 1:
            infos.append(BeamInfo(bname, f, 1, (a, b)))
            continue
        names.extend(map((bname + ".").__add__, map(str, range(1, k))))
        infos.append(BeamInfo(bname, f, k, (a, *range(g, g + k - 1), b)))
    secs = list(sec_index)
    stiff = np.array([deck.sections[s].stiffness for s in secs], dtype=float).reshape(-1, 6)
    return _Elements(names=names, x_inner=x_inner, nodes=e_nodes, beam=beam, length=length,
                     frames=frames, stiffness=stiff[b_sec[beam]], formulation=b_form[beam],
                     section=b_sec[beam], sections=secs, infos=infos)


def _frames_grouped(axes: np.ndarray, orientation: np.ndarray, onorm: np.ndarray,
                    counts: np.ndarray, first: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``_frames`` of every beam's elements at once, each element with its beam's orientation.

    ``orientation`` (m, 3) and ``onorm`` (m,) per element, ``counts`` and ``first`` per beam.
    The projection e1 . o is the per-beam (k, 3) @ (3,) product of ``_frames``, made as one
    stacked (b, k, 3) @ (b, 3, 1) product for the b beams of k elements (numpy runs the same
    kernel for each of them: the same bits); the rest is elementwise. Returns the triads and
    a (m,) bool mask of the elements the orientation is parallel to.
    """
    e1 = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    if counts.size and counts.min() == counts.max():        # one stack (e.g. a truss)
        k = int(counts[0])
        o_b = orientation[first]
        proj = (e1.reshape(-1, k, 3) @ o_b[:, :, None]).ravel()
    else:
        proj = np.empty(axes.shape[0])
        order = np.argsort(counts, kind="stable")
        bounds = np.flatnonzero(np.diff(counts[order])) + 1
        for grp in np.split(order, bounds) if order.size else ():
            k = int(counts[grp[0]])
            el = (first[grp][:, None] + np.arange(k)).ravel()
            o_b = orientation[first[grp]]                       # (b, 3) one per beam
            proj[el] = (e1[el].reshape(-1, k, 3) @ o_b[:, :, None]).ravel()
    o = orientation - proj[:, None] * e1
    no = np.linalg.norm(o, axis=1)
    parallel = no <= 1e-6 * onorm
    e2 = o / np.where(parallel, 1.0, no)[:, None]
    return np.stack([e1, e2, cross(e1, e2)], axis=-1), parallel


def _build(deck: Deck) -> Model:
    names = list(deck.nodes)
    index = {k: i for i, k in enumerate(names)}
    x_decl = np.fromiter(chain.from_iterable(nd.x for nd in deck.nodes.values()), dtype=float,
                         count=3 * len(names)).reshape(-1, 3)
    size = _model_size(x_decl)

    el = _beam_elements(deck, x_decl, index, size)
    start = len(names)
    names.extend(el.names)
    index.update(zip(el.names, range(start, start + len(el.names)), strict=True))
    beams = el.infos

    n = len(names)
    x0 = np.concatenate([x_decl, el.x_inner]).reshape(n, 3)
    e_nodes = el.nodes
    e_len = el.length
    e_stiff = el.stiffness
    frames = el.frames
    offsets = np.repeat(frames[:, None], 2, axis=1)     # node body frame = global at t = 0
    groups = []
    for f_i, form in enumerate(FORMULATIONS):
        sel = np.flatnonzero(el.formulation == f_i)
        if sel.size:
            groups.append((BeamGroup(e_nodes[sel], e_len[sel], offsets[sel], e_stiff[sel],
                                     np.zeros((sel.size, 6)), form), sel))

    def stacked(parts: list[np.ndarray], shape: tuple[int, ...], dtype=float) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(shape, dtype=dtype)

    fixed = np.zeros((n, 6), dtype=bool)
    for sname, sdef in deck.supports.items():
        for dof in sdef.dofs:
            fixed[index[sname], DOF_NAMES.index(dof)] = True

    beam_index = {b.name: i for i, b in enumerate(beams)}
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
            bi = beam_index.get(load.beam)
            per_length = {} if bi is None else {bi: np.array(load.vector, dtype=float)}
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
    inertia, weight, element_mass = _inertia(deck, index, el, e_nodes, e_len, frames)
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
                 element_beam=el.beam, element_length=e_len,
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


def _joint_frame(axis, axis_b) -> np.ndarray:
    """Joint frame, columns e1 = axis, e2 (= axis_b if given), e3 = e1 x e2."""
    if axis is None:
        return np.eye(3)
    e1 = np.asarray(axis, dtype=float)
    e1 = e1 / np.linalg.norm(e1)
    if axis_b is not None:
        e2 = np.asarray(axis_b, dtype=float)
        e2 = e2 - (e2 @ e1) * e1
    else:   # any normal: the global axis least aligned with e1
        trial = np.eye(3)[int(np.argmin(np.abs(e1)))]
        e2 = trial - (trial @ e1) * e1
    e2 = e2 / np.linalg.norm(e2)
    return np.column_stack([e1, e2, np.cross(e1, e2)])


def _joints(deck: Deck, index: dict[str, int], x0: np.ndarray, fn_index: dict[str, int]):
    """JointGroup of the deck's joints and of the motions of nodes, with the drivers."""
    if not deck.joints and not deck.motions:
        return None, (), (), None, None, None, None
    from mecano_py.constraints.joints import GROUND, KINDS, JointGroup

    rows = []          # (a, b, frame, point, lock_u, rot_mode, name, kind)
    for j in deck.joints.values():
        a, b = (GROUND if n == "ground" else index[n] for n in j.nodes)
        if j.point is not None:
            point = np.array(j.point, dtype=float)
        else:
            point = x0[b] if b != GROUND else x0[a]
        lock, mode = KINDS[j.type]
        rows.append((a, b, _joint_frame(j.axis, j.axis_b), point, lock, mode, j.name, j.type))
    names = [r[6] for r in rows]
    drives = []        # (joint index, row, amplitude, function index)
    turns = []         # (joint index, rotation vector, function index) of rotation motions
    for i, mo in enumerate(deck.motions):
        f = 0 if mo.function is None else fn_index[mo.function]
        if mo.kind == "equal":
            a, b = index[mo.node], index[mo.other]
            rows.append((a, b, _joint_frame(mo.vector, None), x0[b], (True, False, False), 0,
                         f"motions[{i}]", "equal"))
            continue
        if mo.kind == "rotation":
            node = index[mo.node]
            rows.append((GROUND, node, np.eye(3), x0[node], (False, False, False), 2,
                         f"motions[{i}]", "rotation"))
            turns.append((len(rows) - 1, np.array(mo.vector, dtype=float), f))
            continue
        if mo.kind == "displacement":
            v = np.array(mo.vector, dtype=float)
            node = index[mo.node]
            rows.append((GROUND, node, _joint_frame(v, None), x0[node], (False, False, False),
                         0, f"motions[{i}]", "displacement"))
            drives.append((len(rows) - 1, 0, float(np.linalg.norm(v)), f))
        else:
            j = names.index(mo.joint)
            drives.append((j, 6 if mo.kind == "angle" else 0, mo.amplitude, f))
    k = len(rows)
    nodes = np.array([[r[0], r[1]] for r in rows], dtype=np.int64)
    frames = np.array([r[2] for r in rows])
    points = np.array([r[3] for r in rows])
    xa = np.where((nodes[:, 0] == GROUND)[:, None], 0.0, x0[np.maximum(nodes[:, 0], 0)])
    xb = np.where((nodes[:, 1] == GROUND)[:, None], 0.0, x0[np.maximum(nodes[:, 1], 0)])
    equal = np.array([r[7] == "equal" for r in rows])
    offset_a = np.where(equal[:, None], 0.0, points - xa)     # equal: the nodes themselves
    offset_b = np.where(equal[:, None], 0.0, points - xb)
    phi0 = np.zeros((k, 6))
    phi0[:, 0] = np.where(equal, np.einsum("ki,ki->k", frames[:, :, 0], xb - xa), 0.0)
    group = JointGroup(nodes=nodes, frame_a=frames, frame_b=frames.copy(),
                       offset_a=offset_a, offset_b=offset_b,
                       lock_u=np.array([r[4] for r in rows], dtype=bool).reshape(k, 3),
                       rot_mode=np.array([r[5] for r in rows], dtype=np.int64),
                       global_frame=equal if equal.any() else None,
                       phi0=phi0 if equal.any() else None)
    amp = np.zeros((k, 7))
    fun = np.full((k, 7), -1, dtype=np.int64)
    for j, row, a, f in drives:
        if fun[j, row] >= 0:
            raise ModelError(f"joint `{rows[j][6]}` is driven twice in the same direction")
        amp[j, row], fun[j, row] = a, f
    turn_vector = np.zeros((k, 3))
    turn_function = np.full(k, -1, dtype=np.int64)
    for j, v, f in turns:
        turn_vector[j], turn_function[j] = v, f
    return (group, tuple(r[6] for r in rows), tuple(r[7] for r in rows), amp, fun,
            turn_vector, turn_function)


def _attachments(deck: Deck, index: dict[str, int], x0: np.ndarray, fixed: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attached nodes, their body's node and their offset p (body frame = global at t = 0).

    They are eliminated, not constrained: their dofs follow from the body's node, so a body
    with many attachment points costs 6 unknowns and no multipliers (and no penalty that
    would spoil conditioning).
    """
    nodes, bodies, offsets = [], [], []
    owner: dict[str, str] = {}
    body_nodes = {b.node: b.name for b in deck.rigid_bodies.values()}
    for body in deck.rigid_bodies.values():
        for name in body.attached:
            if name in owner:
                raise ModelError(f"node `{name}` is attached to both `{owner[name]}` and "
                                 f"`{body.name}`; a node moves with one body")
            if name in body_nodes:
                raise ModelError(f"node `{name}` carries rigid body `{body_nodes[name]}` and is "
                                 f"attached to `{body.name}`: merge the bodies, or connect "
                                 "them with a joint")
            if fixed[index[name]].any():
                raise ModelError(f"node `{name}` is attached to `{body.name}` and supported: "
                                 f"support the body's node `{body.node}` instead")
            if name in deck.initial:
                raise ModelError(f"node `{name}` is attached to `{body.name}`: its motion "
                                 f"follows the body's; give initial conditions to `{body.node}`")
            owner[name] = body.name
            nodes.append(index[name])
            bodies.append(index[body.node])
            offsets.append(x0[index[name]] - x0[index[body.node]])
    return (np.array(nodes, dtype=np.int64), np.array(bodies, dtype=np.int64),
            np.array(offsets, dtype=float).reshape(-1, 3))


def _springs(deck: Deck, index: dict[str, int], x0: np.ndarray) -> SpringGroup | None:
    """The deck's springs as one group (axial and bushing rows side by side)."""
    if not deck.springs:
        return None
    from mecano_py.elements.springs import AXIAL, BUSHING, GROUND, make_group, table_array

    defs = list(deck.springs.values())
    k = len(defs)
    nodes = np.array([[GROUND if name == "ground" else index[name] for name in d.nodes]
                      for d in defs], dtype=np.int64)
    kind = np.array([AXIAL if d.type == "axial" else BUSHING for d in defs])
    stiffness = np.zeros((k, 6))
    damping = np.zeros((k, 6))
    for i, d in enumerate(defs):
        stiffness[i, :len(d.stiffness)] = d.stiffness
        damping[i, :len(d.damping)] = d.damping
    rest = np.array([np.nan if d.rest_length is None else d.rest_length for d in defs])
    ground = np.array([[np.nan] * 3 if d.ground is None else d.ground for d in defs], dtype=float)
    offset = np.array([np.eye(3) if d.axes is None else np.array(d.axes, dtype=float)
                       for d in defs])
    tables = [None if d.table is None else np.array(d.table, dtype=float) for d in defs]
    table = table_array(tables) if any(t is not None for t in tables) else None
    return make_group(nodes, kind, x0, stiffness=stiffness, damping=damping, rest_length=rest,
                      offset=offset, ground=ground, table=table)


def _inertia(deck: Deck, index: dict[str, int], el: _Elements, e_nodes: np.ndarray,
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
    # by section: the elements' 3 x 3 products one by one (stacked), as per beam: same bits
    if len(el.sections) <= 1:
        parts = [(0, slice(None))] if el.sections else []
    else:
        order = np.argsort(el.section, kind="stable")
        bounds = np.flatnonzero(np.diff(el.section[order])) + 1
        parts = [(int(el.section[p[0]]), p) for p in np.split(order, bounds) if p.size]
    for s_i, sel in parts:
        sec = deck.sections[el.sections[s_i]]
        m_el[sel] = sec.mass * e_len[sel]
        j_sec = np.diag([sec.J2 + sec.J3, sec.J2, sec.J3])
        j_el[sel] = frames[sel] @ j_sec @ np.swapaxes(frames[sel], 1, 2) * e_len[sel, None, None]
    consistent = deck.analysis.beam_mass == "consistent"
    beam_rows = (e_nodes.ravel(), np.repeat(0.5 * m_el, 2), np.zeros((2 * m_el.size, 3)),
                 np.repeat(0.5 * j_el, 2, axis=0))

    # the rows of both tables (they differ in the beams' masses only)
    node = np.concatenate([np.concatenate(rows_node) if rows_node else [], beam_rows[0]])
    first = np.concatenate([np.concatenate(rows_s) if rows_s else np.zeros((0, 3)),
                            beam_rows[2]])
    rot = np.concatenate([np.concatenate(rows_j) if rows_j else np.zeros((0, 3, 3)),
                          beam_rows[3]])
    turns = np.abs(rot).reshape(-1, 9).max(axis=1) > 0

    def table(with_beam_mass: bool) -> NodalInertia:
        mass = np.concatenate([np.concatenate(rows_m) if rows_m else [],
                               beam_rows[1] if with_beam_mass else 0.0 * beam_rows[1]])
        keep = (mass > 0) | turns
        return _combine(node[keep].astype(np.int64), mass[keep], first[keep], rot[keep])

    inertia = table(with_beam_mass=not consistent)
    if consistent:
        weight = table(with_beam_mass=True)
    else:       # the same table: a copy of it (the two share no array, as when made twice)
        weight = NodalInertia(inertia.node.copy(), inertia.mass.copy(),
                              inertia.first_moment.copy(), inertia.inertia.copy())
    element_mass = None
    if consistent and np.any(m_el > 0):
        element_mass = np.zeros((m_el.size, 12, 12))
        eye = np.eye(3) * (m_el / 6.0)[:, None, None]
        element_mass[:, 0:3, 0:3] = 2 * eye
        element_mass[:, 6:9, 6:9] = 2 * eye
        element_mass[:, 0:3, 6:9] = eye
        element_mass[:, 6:9, 0:3] = eye
    return inertia, weight, element_mass


def _combine(node: np.ndarray, mass: np.ndarray, first_moment: np.ndarray,
             inertia: np.ndarray) -> NodalInertia:
    """``elements.inertia.combine`` (rows summed per node, nodes sorted) by bincounts.

    The same sums to the bit: bincount and np.add.at both add the rows in their order to a
    zero; the unique nodes from a mask instead of a sort (node indices are small and >= 0).
    """
    if node.size < 100:          # few rows: np.add.at costs less than 13 bincounts
        return combine(node, mass, first_moment, inertia)
    present = np.zeros(int(node.max()) + 1, dtype=bool)
    present[node] = True
    uniq = np.flatnonzero(present).astype(np.int64)
    inv = (np.cumsum(present) - 1)[node]
    k = uniq.size
    m = np.bincount(inv, weights=mass, minlength=k)
    s = np.empty((k, 3))
    for c in range(3):
        s[:, c] = np.bincount(inv, weights=first_moment[:, c], minlength=k)
    j = np.empty((k, 9))
    rows = inertia.reshape(-1, 9)
    for c in range(9):
        j[:, c] = np.bincount(inv, weights=rows[:, c], minlength=k)
    return NodalInertia(uniq, m, s, j.reshape(k, 3, 3))


def _model_size(coords: np.ndarray) -> float:
    """Span of the (n, 3) declared node positions (1 for none or a single point)."""
    if len(coords) == 0:
        return 1.0
    pts = np.array(coords)
    span = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    return span if span > 0 else 1.0
