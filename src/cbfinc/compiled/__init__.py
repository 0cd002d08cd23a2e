"""The compiled fast path's interface (see :mod:`cbfinc.compiled.specs`)."""

from cbfinc.compiled.specs import (
    CbfQpSpec,
    CloudCbfQpSpec,
    LinkCloudSpec,
    LqrSpec,
    NotCompiled,
    PointNetSpec,
    RolloutSpec,
    SceneClearanceSpec,
    StateMlpSpec,
    ValidatorSpec,
    WorldSpec,
    not_overridden,
    overridden,
    spec_of,
)

__all__ = [
    "CbfQpSpec",
    "CloudCbfQpSpec",
    "LinkCloudSpec",
    "LqrSpec",
    "NotCompiled",
    "PointNetSpec",
    "RolloutSpec",
    "SceneClearanceSpec",
    "StateMlpSpec",
    "ValidatorSpec",
    "WorldSpec",
    "not_overridden",
    "overridden",
    "spec_of",
]
