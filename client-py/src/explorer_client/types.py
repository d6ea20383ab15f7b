"""Typed Python views of the explorer.v1 messages that a client reads.

The client converts every reply into these frozen dataclasses so that user code never touches
generated protobuf classes. The enumerations are ``IntEnum``s made from the generated enums of
``explorer_pb2`` at import time (names without the proto's prefix, values the wire numbers);
vectors are NumPy ``float64`` arrays, so values stay bit-identical to the server's model.
"""

from __future__ import annotations

import enum
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Mapping, TypeVar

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


def _add_members(namespace: Any, generated: Any, **aliases: int) -> None:
    """Adds to the class body ``namespace`` (its ``vars()``) a member for each value of a
    generated protobuf enum (an ``EnumTypeWrapper`` of ``explorer_pb2``), named without the
    prefix that protobuf's style gives the values: the enum's name in upper snake case
    (``OUTCOME_LOCATED`` is ``LOCATED``, ``LEVEL_D0`` is ``D0``). ``aliases`` are other
    names for some of the numbers."""
    prefix = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", generated.DESCRIPTOR.name).upper() + "_"
    for name, number in generated.items():
        if not name.startswith(prefix):
            raise RuntimeError(f"explorer.v1 {generated.DESCRIPTOR.name}.{name} lacks the prefix {prefix}")
        namespace[name[len(prefix):]] = int(number)
    for name, number in aliases.items():
        namespace[name] = number


_E = TypeVar("_E")

if TYPE_CHECKING:

    class _ProtoEnumType(enum.EnumMeta):
        # The members are made at import time, from the generated code: tell type checkers
        # that any member name gives a member.
        def __getattr__(cls: type[_E], name: str) -> _E: ...

else:
    _ProtoEnumType = enum.EnumMeta


_P = TypeVar("_P", bound="_ProtoEnum")


class _ProtoEnum(enum.IntEnum, metaclass=_ProtoEnumType):
    """An ``IntEnum`` of one of the protocol's enums: its members are the generated enum's
    values (see :func:`_add_members`), so they are the wire numbers and follow the proto."""

    @classmethod
    def parse(cls: type[_P], value: "_P | str | int") -> _P:
        """A member, its number, or its name in any case (``"same-step"`` for ``SAME_STEP``)."""
        if isinstance(value, str):
            try:
                return cls[value.upper().replace("-", "_")]
            except KeyError:
                names = ", ".join(repr(m.label) for m in cls if m.name != "UNSPECIFIED")
                raise ValueError(f"unknown {cls.__name__} {value!r}: expected one of {names}") from None
        return cls(value)

    @property
    def label(self) -> str:
        """The name in lower case (``"paper"``, ``"swept"``)."""
        return self.name.lower()


class Outcome(_ProtoEnum):
    """How an episode ended (the proto's ``Outcome``): ``UNSPECIFIED`` (alias ``NONE``) while it
    runs, ``DESTROYED``, ``LOCATED``, ``TIMEOUT``."""

    _add_members(vars(), pb.Outcome, NONE=pb.OUTCOME_UNSPECIFIED)

    @property
    def label(self) -> str:
        """``""`` while the episode runs, else ``"destroyed"``, ``"located"`` or ``"timeout"``."""
        return self.name.lower() if self else ""


class RuleSet(_ProtoEnum):
    """The named rule sets (the proto's ``RuleSet``): ``UNSPECIFIED`` (alias ``DEFAULT``: the
    server's default, paper), ``PAPER``, ``PHYSICAL``."""

    _add_members(vars(), pb.RuleSet, DEFAULT=pb.RULE_SET_UNSPECIFIED)


class Level(_ProtoEnum):
    """Difficulty levels of Sec. VI-C (the proto's ``Level``): ``UNSPECIFIED`` (alias
    ``DEFAULT``: the server's default, D0), ``D0`` … ``D3``."""

    _add_members(vars(), pb.Level, DEFAULT=pb.LEVEL_UNSPECIFIED)


class CollisionSampling(_ProtoEnum):
    """How collisions are sampled during a cycle (the proto's ``CollisionSampling``):
    ``UNSPECIFIED``, ``DISCRETE``, ``SWEPT``."""

    _add_members(vars(), pb.CollisionSampling)


class AutoReset(_ProtoEnum):
    """What StepBatch does with episodes that end (the proto's ``AutoReset``): ``OFF``,
    ``SAME_STEP``, ``NEXT_STEP``."""

    _add_members(vars(), pb.AutoReset)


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
    """What the attacker observes (docs/model.md Sec. 7)."""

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
        """The frame as an (height, width, 3) uint8 array. Decoded with Pillow where it is
        installed (the ``render`` extra, faster), else by :mod:`explorer_client._png` (the
        standard library and NumPy): no extra is needed."""
        try:
            from PIL import Image
        except ImportError:
            from ._png import decode_png_rgb

            rgb = decode_png_rgb(self.png)
        else:
            import io

            with Image.open(io.BytesIO(self.png)) as image:
                rgb = np.asarray(image.convert("RGB"), dtype=np.uint8)
        if rgb.shape != (self.height, self.width, 3):
            raise ValueError(f"the PNG is {rgb.shape[1]}x{rgb.shape[0]}, the reply says {self.width}x{self.height}")
        return rgb
