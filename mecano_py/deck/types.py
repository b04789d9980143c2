"""Typed, validated deck: what the YAML says, checked, with nothing computed from it.

The parser (:mod:`mecano_py.deck.parse`) fills these; :mod:`mecano_py.model` turns them into
arrays. Units are the user's; every vector is in the global frame unless a field says
otherwise.
"""

from __future__ import annotations

from dataclasses import field
from typing import TYPE_CHECKING, Literal

from mecano_py._fastclass import dataclass

if TYPE_CHECKING:
    from mecano_py.functions import TimeFunction

Vector3 = tuple[float, float, float]

DOF_NAMES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class Material:
    name: str
    E: float              # Young's modulus
    G: float              # shear modulus (from nu when not given: E / (2 (1 + nu)))
    nu: float
    density: float        # mass per unit volume (0 = massless)


@dataclass(frozen=True)
class Section:
    """Resultant properties of a cross-section, in the section's material axes 1 (beam axis), 2, 3.

    ``shape`` records where they came from ("rectangle", "circle", "tube" or "resultants")
    and ``geometry`` the derived values (A, I2, I3, J, As2, As3) when they came from a shape.
    """

    name: str
    EA: float
    GA2: float
    GA3: float
    GJ: float
    EI2: float
    EI3: float
    mass: float = 0.0     # mass per unit length
    J2: float = 0.0       # rotational inertia per unit length about axis 2 (rho I2)
    J3: float = 0.0       # ... about axis 3 (rho I3); about axis 1: J2 + J3
    shape: str = "resultants"
    geometry: dict[str, float] = field(default_factory=dict)

    @property
    def stiffness(self) -> tuple[float, float, float, float, float, float]:
        """(EA, GA2, GA3, GJ, EI2, EI3): conjugate to (Gamma_1..3, K_1..3)."""
        return (self.EA, self.GA2, self.GA3, self.GJ, self.EI2, self.EI3)


@dataclass(frozen=True)
class NodeDef:
    name: str
    x: Vector3
    line: int | None = None


@dataclass(frozen=True)
class BeamDef:
    name: str
    section: str          # name of a Section
    start: str            # node name (`from` in the deck)
    end: str              # node name (`to` in the deck)
    elements: int = 1
    arc_center: Vector3 | None = None   # nodes placed on the circular arc about this point
    orientation: Vector3 = (0.0, 0.0, 1.0)   # made normal to the beam axis -> section axis 2
    formulation: Literal["objective", "paper"] = "objective"
    line: int | None = None


@dataclass(frozen=True)
class SupportDef:
    node: str
    dofs: tuple[str, ...]  # subset of DOF_NAMES; "clamp" = all six
    line: int | None = None


@dataclass(frozen=True)
class NodalLoad:
    """Force or moment at a node, times ``function(t)``.

    frame "global": fixed direction (dead load); "body": follows the node's rotation
    (follower load, components in the node's body frame).
    """

    node: str
    kind: Literal["force", "moment"]
    vector: Vector3
    frame: Literal["global", "body"] = "global"
    function: str | None = None     # name of a deck function; None = the default ramp f(t) = t
    line: int | None = None


@dataclass(frozen=True)
class DistributedLoad:
    """Uniform force per unit length on every element of a beam, global frame, dead."""

    beam: str
    vector: Vector3
    function: str | None = None
    line: int | None = None


@dataclass(frozen=True)
class GravityLoad:
    """Acceleration of gravity, global frame; acts on every mass (beams with density)."""

    vector: Vector3
    function: str | None = None     # None: constant 1 (gravity is not ramped unless asked)
    line: int | None = None


@dataclass(frozen=True)
class RigidBodyDef:
    """A rigid body carried by node ``node`` (its reference node).

    ``inertia`` is the full 3 x 3 tensor about the centre of mass, in the node's body frame
    (= the global axes at t = 0); the deck may give principal moments with ``axes`` (the
    principal axes as a rotation matrix or quaternion), the parser turns them into the
    tensor. ``center_of_mass`` is the offset of the centre of mass from the node, body frame.
    """

    name: str
    node: str
    mass: float
    inertia: tuple[tuple[float, float, float], ...]       # 3 x 3, symmetric, positive
    center_of_mass: Vector3 = (0.0, 0.0, 0.0)
    attached: tuple[str, ...] = ()   # nodes that move rigidly with the body (eliminated)
    line: int | None = None


@dataclass(frozen=True)
class PointMassDef:
    """Mass (and optional rotary inertia, principal moments along the body axes) at a node."""

    name: str
    node: str
    mass: float
    inertia: Vector3 = (0.0, 0.0, 0.0)
    line: int | None = None


@dataclass(frozen=True)
class InitialDef:
    """Initial velocity (global frame) and angular velocity of a node.

    ``frame`` says in which frame ``angular_velocity`` is given: "global" (spatial) or
    "body" (material, the node's body frame; at t = 0 the two coincide unless a static
    pre-load has turned the node).
    """

    node: str
    velocity: Vector3 = (0.0, 0.0, 0.0)
    angular_velocity: Vector3 = (0.0, 0.0, 0.0)
    frame: Literal["global", "body"] = "global"
    line: int | None = None


@dataclass(frozen=True)
class SpringDef:
    """A spring/damper between two nodes, or a node and the ground (``"ground"`` in ``nodes``).

    type "axial": along the line between the ends; ``stiffness`` = (k,), ``damping`` = (c,)
    (0 if not given), ``rest_length`` None = the initial distance, or ``table`` (deflection
    l - l0, force) points instead of ``stiffness``. type "bushing": 6 dofs in a frame attached
    to the first end (node or ground); ``stiffness``, ``damping`` = 3 translational then 3
    rotational values along ``axes`` (3 x 3, columns = the bushing axes in the first end's
    body frame = global at t = 0; None = identity). ``ground``: the fixed point of a ground
    spring (None: the node's initial position; required for an axial ground spring).
    """

    name: str
    type: Literal["axial", "bushing"]
    nodes: tuple[str, str]
    stiffness: tuple[float, ...]
    damping: tuple[float, ...]
    rest_length: float | None = None
    table: tuple[tuple[float, float], ...] | None = None
    ground: Vector3 | None = None
    axes: tuple[tuple[float, float, float], ...] | None = None
    line: int | None = None


@dataclass(frozen=True)
class JointDef:
    """A joint between two nodes, or a node and the ground (``"ground"`` in ``nodes``).

    type: rigid | spherical | hinge | cylindrical | prismatic | universal. ``axis`` (unit
    after parsing): the hinge / cylinder / slide axis, or the universal joint's axis on the
    first end; ``axis_b``: the universal joint's axis on the second end (normal to ``axis``).
    ``point``: where the joint is, global at t = 0 (None: the second node's position, or
    the first's when the second is the ground). The joint frame: e1 = axis, e2, e3 normal
    (e2 = axis_b for a universal joint); with no axis the global axes.
    """

    name: str
    type: Literal["rigid", "spherical", "hinge", "cylindrical", "prismatic", "universal"]
    nodes: tuple[str, str]
    axis: Vector3 | None = None
    axis_b: Vector3 | None = None
    point: Vector3 | None = None
    line: int | None = None


@dataclass(frozen=True)
class MotionDef:
    """An imposed motion: amplitude times function(t) (default function: the ramp f = t).

    kind "displacement": node ``node`` moves by ``vector`` f(t) along the direction of
    ``vector`` (only that component is imposed; add one motion per direction);
    "angle": the hinge (or cylindrical) joint ``joint`` turns by ``amplitude`` f(t) rad;
    "travel": the prismatic (or cylindrical) joint ``joint`` slides by ``amplitude`` f(t);
    "equal": nodes ``node`` and ``other`` keep equal displacements along the global direction
    ``vector`` (the paper's equal vertical positions of several nodes);
    "rotation": node ``node`` turns about the global axis of ``vector`` by |vector| f(t) rad
    (its whole rotation is imposed: R(t) = exp(hat(vector) f(t)) R(0)).
    """

    kind: Literal["displacement", "angle", "travel", "equal", "rotation"]
    node: str | None = None
    other: str | None = None
    joint: str | None = None
    vector: Vector3 | None = None
    amplitude: float = 0.0
    function: str | None = None
    line: int | None = None


@dataclass(frozen=True)
class IntegratorDef:
    """Time integrator on SO(3) (docs/theory.md).

    scheme "newmark": beta, gamma (default 1/4, 1/2: trapezoidal, no damping);
    "damped-newmark": the paper's beta = (1 + alpha)^2 / 4, gamma = 1/2 + alpha (first order);
    "hht": alpha_f = alpha with the same beta, gamma (second order);
    "generalized-alpha": from rho_inf in [0, 1] (Chung & Hulbert; Lie-group form of
    Bruls, Cardona & Arnold 2012).

    ``rotations``: the frame of the angular velocities and accelerations that the scheme's
    relations interpolate: "material" (body frame, the paper's section 7) or "spatial"
    (global frame, with the commutator term that makes the rotation increment exact to
    third order; far more accurate for fast-spinning bodies, docs/theory.md).
    """

    scheme: Literal["newmark", "damped-newmark", "hht", "generalized-alpha"] = (
        "generalized-alpha")
    alpha: float = 0.05
    rho_inf: float = 0.9
    beta: float | None = None
    gamma: float | None = None
    rotations: Literal["material", "spatial"] = "material"
    # how the fixed steps are computed: "compiled" (numba, small rigid-body models:
    # solvers/compiled.py), "interpreted", or "auto" (the compiled step where it applies)
    kernel: Literal["auto", "interpreted", "compiled"] = "auto"


@dataclass(frozen=True)
class AccuracyDef:
    """Error-controlled time steps (docs/deck.md, docs/theory.md): the local error, times
    (T / h)^accumulation, is kept below atol + rtol L (L the model size; rotations: that
    over L, in rad). Step bounds in s; None = from the analysis (initial: ``step``; min: 1e-10 end;
    max: end)."""

    rtol: float
    atol: float = 0.0
    initial_step: float | None = None
    min_step: float | None = None
    max_step: float | None = None
    estimate: str = "position"          # local error from positions or from accelerations
    accumulation: float | None = None   # kappa of E = (T / h)^kappa |e|; None = solver default
    horizon: float | str = "auto"       # T of E: auto (run, or 1 / omega_min if held), run, s
    propagation: float | str = "none"   # growth 1 + (end - t) / tau: none, linear (tau = T), s
    start: str = "guess"                # first step: guess (`step`) or jerk (from vdot')
    target: str = "local"               # what rtol bounds: local (E <= 1 per step) or global
    #                                     (the run's largest global error estimate: a second
    #                                     pass at the rtol the first one advises)


@dataclass(frozen=True)
class AnalysisDef:
    type: Literal["static", "dynamic"] = "static"
    steps: int = 1                   # equal increments over [0, end]
    times: tuple[float, ...] | None = None   # explicit increment ends; overrides steps
    end: float = 1.0                 # final time (= load factor for the default ramp)
    tolerance: float = 1.0e-8        # relative residual tolerance (see docs/theory.md)
    max_iterations: int = 25         # Newton iterations per increment before a cut
    max_cuts: int = 10               # successive halvings of one increment before giving up
    line_search: bool = True         # energy line search (kept full steps when they do well)
    retraction: Literal["se3", "additive"] = "se3"   # how Newton corrections move nodes
    predictor: bool = False          # secant extrapolation of the previous increment
    chord_fit: bool = True           # statics: beam nodes re-positioned after each correction
    max_rotation_step: float = 0.25  # rad: larger Newton corrections are scaled down
    # dynamics only
    step: float | None = None        # time step h (dynamic: required; steps = end / h)
    integrator: IntegratorDef = IntegratorDef()
    beam_mass: Literal["lumped", "consistent"] = "lumped"
    output_every: int = 1            # store every k-th step (the last one always)
    preload_steps: int = 0           # > 0: start from static equilibrium under the t = 0 loads
    accuracy: AccuracyDef | None = None   # error-controlled steps (then `step` is the first)
    global_error: bool = False       # carry an estimate of the global error (fixed steps)
    # Newton knobs (also under `newton:`): reuse the factorised iteration matrix while the
    # residual contracts by at least `contraction` per iteration
    jacobian: Literal["full", "reuse"] = "full"
    contraction: float = 0.5


@dataclass(frozen=True)
class OutputDef:
    file: str | None = None          # relative to the deck's folder; None = deck name with .h5


@dataclass
class Deck:
    """A whole validated deck. ``path`` is None for decks given as text."""

    title: str
    materials: dict[str, Material]
    sections: dict[str, Section]
    nodes: dict[str, NodeDef]
    beams: dict[str, BeamDef]
    supports: dict[str, SupportDef]
    functions: dict[str, TimeFunction]
    loads: list[NodalLoad | DistributedLoad | GravityLoad]
    analysis: AnalysisDef
    output: OutputDef
    joints: dict[str, JointDef] = field(default_factory=dict)
    motions: list[MotionDef] = field(default_factory=list)
    rigid_bodies: dict[str, RigidBodyDef] = field(default_factory=dict)
    masses: dict[str, PointMassDef] = field(default_factory=dict)
    initial: dict[str, InitialDef] = field(default_factory=dict)
    springs: dict[str, SpringDef] = field(default_factory=dict)
    text: str = ""
    path: str | None = None
    version: int = 1
    overrides: dict[str, str] = field(default_factory=dict)   # --set key -> YAML text
