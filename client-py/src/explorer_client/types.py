"""Typed Python views of the explorer.v1 messages that a client reads.

The client converts every reply into these frozen dataclasses so that user code never touches
generated protobuf classes. Enumerations are Python ``enum``s whose values are the wire numbers;
vectors are NumPy ``float64`` arrays, so values stay bit-identical to the server's model.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import numpy.typing as npt

from ._proto import explorer_pb2 as pb

__all__ = [
    "Outcome",
    "RuleSet",
    "Level",
    "CollisionSampling",
    "AutoReset",
    "MapPoint",
    "Track",
    "Observation",
    "RewardTerms",
    "Truth",
    "StepInfo",
    "StepResult",
    "ResetResult",
    "TensorSpec",
    "EpisodeDescription",
    "BatchItemResult",
    "LevelInfo",
    "Limits",
    "ServerInfo",
    "EpisodeSummary",
    "Snapshot",
    "Parameters",
    "Frame",
]

Float64Array = npt.NDArray[np.float64]


class Outcome(enum.IntEnum):
    """How an episode ended (SPEC.md Sec. 9); ``NONE`` while it runs."""

    NONE = pb.OUTCOME_UNSPECIFIED
    DESTROYED = pb.OUTCOME_DESTROYED
    LOCATED = pb.OUTCOME_LOCATED
    TIMEOUT = pb.OUTCOME_TIMEOUT

    @property
    def label(self) -> str:
        """``""``, ``"destroyed"``, ``"located"`` or ``"timeout"``."""
        return "" if self is Outcome.NONE else self.name.lower()


class RuleSet(enum.IntEnum):
    """The named rule sets of SPEC.md Sec. 13."""

    DEFAULT = pb.RULE_SET_UNSPECIFIED
    PAPER = pb.RULE_SET_PAPER
    PHYSICAL = pb.RULE_SET_PHYSICAL

    @classmethod
    def parse(cls, value: "RuleSet | str | int") -> "RuleSet":
        """``"paper"``, ``"physical"``, a member or its number."""
        if isinstance(value, str):
            try:
                return cls[value.upper()]
            except KeyError:
                raise ValueError(f"unknown rule set {value!r}: expected 'paper' or 'physical'") from None
        return cls(value)


class Level(enum.IntEnum):
    """Difficulty levels of Sec. VI-C."""

    DEFAULT = pb.LEVEL_UNSPECIFIED
    D0 = pb.LEVEL_D0
    D1 = pb.LEVEL_D1
    D2 = pb.LEVEL_D2
    D3 = pb.LEVEL_D3

    @classmethod
    def parse(cls, value: "Level | str | int") -> "Level":
        """``"D0"`` … ``"D3"``, a member or its number."""
        if isinstance(value, str):
            try:
                return cls[value.upper()]
            except KeyError:
                raise ValueError(f"unknown level {value!r}: expected 'D0', 'D1', 'D2' or 'D3'") from None
        return cls(value)


class CollisionSampling(enum.IntEnum):
    """How collisions are sampled during a cycle (SPEC.md Sec. 6)."""

    UNSPECIFIED = pb.COLLISION_SAMPLING_UNSPECIFIED
    DISCRETE = pb.COLLISION_SAMPLING_DISCRETE
    SWEPT = pb.COLLISION_SAMPLING_SWEPT


class AutoReset(enum.IntEnum):
    """What StepBatch does with episodes that end (see the proto's ``AutoReset``)."""

    OFF = pb.AUTO_RESET_OFF
    SAME_STEP = pb.AUTO_RESET_SAME_STEP
    NEXT_STEP = pb.AUTO_RESET_NEXT_STEP

    @classmethod
    def parse(cls, value: "AutoReset | str | int") -> "AutoReset":
        """``"off"``, ``"same_step"``, ``"next_step"``, a member or its number."""
        if isinstance(value, str):
            try:
                return cls[value.upper().replace("-", "_")]
            except KeyError:
                raise ValueError(f"unknown autoreset {value!r}: expected 'off', 'same_step' or 'next_step'") from None
        return cls(value)


@dataclass(frozen=True, slots=True)
class MapPoint:
    """A point in map coordinates, km."""

    x: float
    y: float
    h: float


@dataclass(frozen=True, slots=True)
class Track:
    """The attacker's radar track as it sees it: estimates with measurement noise."""

    displacement: tuple[float, float, float]
    """Estimated target − own (dx, dy, dh), km."""
    relative_velocity: tuple[float, float, float]
    """Estimated target velocity − own velocity, km/s (OXYZ)."""
    zeta: float
    """The track's quality factor ζ."""


@dataclass(frozen=True, slots=True)
class Observation:
    """What the attacker observes (SPEC.md Sec. 7)."""

    vector: Float64Array
    """The normalized 9-vector of Eq. 20 (float64)."""
    position: MapPoint
    velocity: tuple[float, float, float]
    """Own velocity, km/s (OXYZ)."""
    target_tracked: bool
    track: Track | None
    """Present if and only if ``target_tracked``."""


@dataclass(frozen=True, slots=True)
class RewardTerms:
    """esR, trR and saR of a step (Eq. 21–23)."""

    boundary: float
    tracking: float
    sacrifice: float


@dataclass(frozen=True, slots=True)
class Truth:
    """Privileged truth (episodes created with ``privileged_info`` only)."""

    displacement: tuple[float, float, float]
    line_of_sight: tuple[float, float, float]
    distance: float
    behaviour_angle: float | None
    """q/π ∈ [0, 1]; ``None`` before the first step."""


@dataclass(frozen=True, slots=True)
class StepInfo:
    """What a step or a reset reports beside the observation."""

    step: int
    outcome: Outcome
    detected: bool
    detection_steps: int
    collided: bool
    reward_terms: RewardTerms
    rule_set: RuleSet
    collision_sampling: CollisionSampling
    seed: int
    truth: Truth | None


@dataclass(frozen=True, slots=True)
class StepResult:
    """One transition (Gymnasium's step tuple plus the outcome)."""

    observation: Observation
    reward: float
    terminated: bool
    truncated: bool
    outcome: Outcome
    info: StepInfo

    @property
    def done(self) -> bool:
        """The episode ended (terminated or truncated)."""
        return self.terminated or self.truncated


@dataclass(frozen=True, slots=True)
class ResetResult:
    """The first observation of an episode, with its info."""

    observation: Observation
    info: StepInfo


@dataclass(frozen=True, slots=True)
class TensorSpec:
    """Shape, bounds and element names of the observation or the action."""

    name: str
    shape: tuple[int, ...]
    minimum: Float64Array
    maximum: Float64Array
    element_names: tuple[str, ...]
    description: str


Parameters = Mapping[str, Any]
"""Resolved episode parameters, by the proto's field names (``tau``, ``step_limit``, ...)."""


@dataclass(frozen=True, slots=True)
class EpisodeDescription:
    """What describes a live episode."""

    episode_id: str
    observation_spec: TensorSpec
    action_spec: TensorSpec
    spec_hash: str
    parameters: Parameters
    rule_set: RuleSet
    privileged_info: bool


@dataclass(frozen=True, slots=True)
class BatchItemResult:
    """One item of a StepBatch reply.

    ``result`` is the transition of the item's action; it is ``None`` only when next-step
    autoreset reset the episode instead of stepping it. ``reset`` is present when the episode
    was reset in this call.
    """

    episode_id: str
    result: StepResult | None
    reset: ResetResult | None


@dataclass(frozen=True, slots=True)
class LevelInfo:
    """A level: name, τ (s) and step limit."""

    level: Level
    name: str
    tau: float
    step_limit: int


@dataclass(frozen=True, slots=True)
class Limits:
    """The server's limits."""

    max_episodes: int
    max_batch: int
    idle_timeout_seconds: float
    max_message_bytes: int


@dataclass(frozen=True, slots=True)
class ServerInfo:
    """What the server speaks and offers."""

    protocol_version: str
    build_version: str
    capabilities: frozenset[str]
    levels: tuple[LevelInfo, ...]
    rule_sets: tuple[str, ...]
    default_parameters: Parameters
    limits: Limits
    observation_spec: TensorSpec
    action_spec: TensorSpec
    spec_hash: str


@dataclass(frozen=True, slots=True)
class EpisodeSummary:
    """A summary of one held episode (ListEpisodes)."""

    episode_id: str
    step: int
    outcome: Outcome
    rule_set: RuleSet
    tau: float
    step_limit: int
    privileged_info: bool
    idle_seconds: float
    total_steps: int


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Opaque complete state of an episode, for :meth:`ExplorerClient.restore`."""

    data: bytes = field(repr=False)
    step: int


@dataclass(frozen=True, slots=True)
class Frame:
    """A rendered frame of an episode, as the server sends it (Render)."""

    png: bytes = field(repr=False)
    """The frame, an 8-bit RGBA PNG."""
    width: int
    height: int
    step: int
    """The step of the episode the frame shows."""

    def to_rgb(self) -> npt.NDArray[np.uint8]:
        """The frame as an (height, width, 3) uint8 array (needs Pillow: the ``render`` extra)."""
        try:
            from PIL import Image
        except ImportError as e:
            raise ImportError("decoding frames needs Pillow: pip install 'explorer-client[render]'") from e
        import io

        with Image.open(io.BytesIO(self.png)) as image:
            rgb = np.asarray(image.convert("RGB"), dtype=np.uint8)
        if rgb.shape != (self.height, self.width, 3):
            raise ValueError(f"the PNG is {rgb.shape[1]}x{rgb.shape[0]}, the reply says {self.width}x{self.height}")
        return rgb
