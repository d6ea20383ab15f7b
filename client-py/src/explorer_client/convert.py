"""Conversions between generated protobuf messages and :mod:`explorer_client.types`.

Kept in one module so the rest of the package meets protobuf only at this edge.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ._proto import explorer_pb2 as pb
from .types import (
    BatchItemResult,
    CollisionSampling,
    EpisodeDescription,
    EpisodeSummary,
    LevelInfo,
    Level,
    Limits,
    MapPoint,
    Observation,
    Outcome,
    ResetResult,
    RewardTerms,
    RuleSet,
    ServerInfo,
    StepInfo,
    StepResult,
    TensorSpec,
    Track,
    Truth,
)

_PARAMETER_FIELDS: tuple[str, ...] = tuple(f.name for f in pb.Parameters.DESCRIPTOR.fields)


def _v3(v: pb.Vec3) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _d3(d: pb.MapDisplacement) -> tuple[float, float, float]:
    return (d.dx, d.dy, d.dh)


def observation(msg: pb.Observation) -> Observation:
    track = None
    if msg.HasField("track"):
        t = msg.track
        track = Track(displacement=_d3(t.displacement), relative_velocity=_v3(t.relative_velocity), zeta=t.zeta)
    p = msg.position
    return Observation(
        vector=np.array(msg.vector, dtype=np.float64),
        position=MapPoint(p.x, p.y, p.h),
        velocity=_v3(msg.velocity),
        target_tracked=msg.target_tracked,
        track=track,
    )


def truth(msg: pb.Truth) -> Truth:
    return Truth(
        displacement=_d3(msg.displacement),
        line_of_sight=_v3(msg.line_of_sight),
        distance=msg.distance,
        behaviour_angle=msg.behaviour_angle if msg.HasField("behaviour_angle") else None,
    )


def step_info(msg: pb.StepInfo) -> StepInfo:
    rt = msg.reward_terms
    return StepInfo(
        step=msg.step,
        outcome=Outcome(msg.outcome),
        detected=msg.detected,
        detection_steps=msg.detection_steps,
        collided=msg.collided,
        reward_terms=RewardTerms(rt.boundary, rt.tracking, rt.sacrifice),
        rule_set=RuleSet(msg.rule_set),
        collision_sampling=CollisionSampling(msg.collision_sampling),
        seed=msg.seed,
        truth=truth(msg.truth) if msg.HasField("truth") else None,
    )


def step_result(msg: pb.StepResult) -> StepResult:
    return StepResult(
        observation=observation(msg.observation),
        reward=msg.reward,
        terminated=msg.terminated,
        truncated=msg.truncated,
        outcome=Outcome(msg.outcome),
        info=step_info(msg.info),
    )


def reset_result(msg: pb.ResetResult) -> ResetResult:
    return ResetResult(observation=observation(msg.observation), info=step_info(msg.info))


def observe_response(msg: pb.ObserveResponse) -> ResetResult:
    return ResetResult(observation=observation(msg.observation), info=step_info(msg.info))


def tensor_spec(msg: pb.TensorSpec) -> TensorSpec:
    return TensorSpec(
        name=msg.name,
        shape=tuple(msg.shape),
        minimum=np.array(msg.min, dtype=np.float64),
        maximum=np.array(msg.max, dtype=np.float64),
        element_names=tuple(msg.element_names),
        description=msg.description,
    )


def parameters_to_dict(msg: pb.Parameters) -> dict[str, Any]:
    """The present fields of ``msg`` by name; enums as their Python enum."""
    out: dict[str, Any] = {}
    for name in _PARAMETER_FIELDS:
        if msg.HasField(name):
            value = getattr(msg, name)
            out[name] = CollisionSampling(value) if name == "collision_sampling" else value
    return out


def parameters_from_mapping(values: Mapping[str, Any]) -> pb.Parameters:
    """A ``Parameters`` message from ``{"tau": 0.5, ...}``; unknown names are an error."""
    msg = pb.Parameters()
    for name, value in values.items():
        if name not in _PARAMETER_FIELDS:
            raise ValueError(f"unknown parameter {name!r}; known: {', '.join(_PARAMETER_FIELDS)}")
        if name == "collision_sampling" and isinstance(value, str):
            value = CollisionSampling[value.upper()]
        setattr(msg, name, int(value) if isinstance(value, CollisionSampling) else value)
    return msg


def episode_description(msg: pb.EpisodeDescription) -> EpisodeDescription:
    return EpisodeDescription(
        episode_id=msg.episode_id,
        observation_spec=tensor_spec(msg.observation_spec),
        action_spec=tensor_spec(msg.action_spec),
        spec_hash=msg.spec_hash,
        parameters=parameters_to_dict(msg.parameters),
        rule_set=RuleSet(msg.rule_set),
        privileged_info=msg.privileged_info,
    )


def batch_item(msg: pb.StepBatchItemResult) -> BatchItemResult:
    return BatchItemResult(
        episode_id=msg.episode_id,
        result=step_result(msg.result) if msg.HasField("result") else None,
        reset=reset_result(msg.reset) if msg.HasField("reset") else None,
    )


def server_info(msg: pb.GetServerInfoResponse) -> ServerInfo:
    lim = msg.limits
    return ServerInfo(
        protocol_version=msg.protocol_version,
        build_version=msg.build_version,
        capabilities=frozenset(msg.capabilities),
        levels=tuple(LevelInfo(Level(lv.level), lv.name, lv.tau, lv.step_limit) for lv in msg.levels),
        rule_sets=tuple(rs.name for rs in msg.rule_sets),
        default_parameters=parameters_to_dict(msg.default_parameters),
        limits=Limits(lim.max_episodes, lim.max_batch, lim.idle_timeout_seconds, lim.max_message_bytes),
        observation_spec=tensor_spec(msg.observation_spec),
        action_spec=tensor_spec(msg.action_spec),
        spec_hash=msg.spec_hash,
    )


def episode_summary(msg: pb.EpisodeSummary) -> EpisodeSummary:
    return EpisodeSummary(
        episode_id=msg.episode_id,
        step=msg.step,
        outcome=Outcome(msg.outcome),
        rule_set=RuleSet(msg.rule_set),
        tau=msg.tau,
        step_limit=msg.step_limit,
        privileged_info=msg.privileged_info,
        idle_seconds=msg.idle_seconds,
        total_steps=msg.total_steps,
    )


