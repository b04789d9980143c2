"""The input deck: YAML text -> validated, typed :class:`Deck` (see docs/deck.md)."""

from __future__ import annotations

from mecano_py.deck.overrides import OverrideError
from mecano_py.deck.parse import load_deck, loads_deck
from mecano_py.deck.types import (
    DOF_NAMES,
    AnalysisDef,
    BeamDef,
    Deck,
    DistributedLoad,
    GravityLoad,
    InitialDef,
    IntegratorDef,
    JointDef,
    Material,
    MotionDef,
    NodalLoad,
    NodeDef,
    OutputDef,
    PointMassDef,
    RigidBodyDef,
    Section,
    SpringDef,
    SupportDef,
)

__all__ = [
    "DOF_NAMES",
    "AnalysisDef",
    "BeamDef",
    "Deck",
    "DistributedLoad",
    "GravityLoad",
    "InitialDef",
    "IntegratorDef",
    "JointDef",
    "Material",
    "MotionDef",
    "NodalLoad",
    "NodeDef",
    "OverrideError",
    "OutputDef",
    "PointMassDef",
    "RigidBodyDef",
    "Section",
    "SpringDef",
    "SupportDef",
    "load_deck",
    "loads_deck",
]
