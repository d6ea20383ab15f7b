"""Observation layouts of the Gymnasium environments and the info they report.

Two layouts:

``"vector"`` (default)
    Eq. 20's normalized 9-vector exactly as the server sends it, ``Box(9)`` with the bounds of
    the server's observation spec.
``"rich"``
    14 values: the 9-vector, then ``target_tracked`` (1.0 or 0.0), own velocity / V_max
    (3 values, OXYZ), and the track's ζ (0.0 without a track). The flag and ζ make the
    no-track convention of the 9-vector explicit (docs/model.md Sec. 7: nothing may be inferred from
    its zeros), and own velocity is otherwise only recoverable while no track exists.

The Box bounds are the server's spec widened by :data:`BOUND_TOLERANCE`: the server derives the
altitude from the 3-D position (h = |p| − R_e), so an altitude clipped to 8.0 km can come back
as 8.000000000001 and its normalized value as 1 + 1e-13. The values are passed on untouched;
the tolerance keeps ``observation_space.contains(obs)`` true for them.

These functions read the generated protobuf messages straight into NumPy (the hot path of
``step``), so the environments never build the typed dataclasses of
:mod:`explorer_client.types`.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from ._proto import explorer_pb2 as pb
from .types import CollisionSampling, Outcome, RuleSet, TensorSpec

__all__ = [
    "ObservationMode",
    "RICH_NAMES",
    "observation_space",
    "observation_array",
    "info_dict",
    "OUTCOME_LABELS",
    "RULE_SET_LABELS",
    "SAMPLING_LABELS",
]

ObservationMode = Literal["vector", "rich"]
VECTOR_LEN = 9
RICH_LEN = 14
RICH_NAMES: tuple[str, ...] = ("target_tracked", "own_vx_norm", "own_vy_norm", "own_vz_norm", "zeta")
"""Names of the rich layout's elements 9..13 (0..8 are the server's vector element names)."""

BOUND_TOLERANCE = 1e-9
"""Widening of every finite bound (the rounding of derived quantities is ~1e-12)."""

# The info's labels of the wire numbers ("" for an episode that runs, "paper", "swept", ...).
OUTCOME_LABELS: dict[int, str] = {int(o): o.label for o in Outcome}
RULE_SET_LABELS: dict[int, str] = {int(r): r.label for r in RuleSet}
SAMPLING_LABELS: dict[int, str] = {int(c): c.label for c in CollisionSampling}


def observation_space(
    spec: TensorSpec, mode: ObservationMode, dtype: type[np.floating[Any]] = np.float32
) -> spaces.Box:
    """The Box of ``mode``, from the server's observation spec (whose bounds are authoritative
    for the 9-vector)."""
    if spec.shape != (VECTOR_LEN,):
        raise ValueError(f"the server's observation spec has shape {spec.shape}; this client knows ({VECTOR_LEN},)")
    low, high = spec.minimum, spec.maximum
    if mode == "rich":
        # |own velocity| ≤ V_max componentwise; ζ ∈ [0, 1] (prediction steps raise it towards 1).
        low = np.concatenate([low, [0.0, -1.0, -1.0, -1.0, 0.0]])
        high = np.concatenate([high, [1.0, 1.0, 1.0, 1.0, 1.0]])
    elif mode != "vector":
        raise ValueError(f"unknown observation mode {mode!r}: expected 'vector' or 'rich'")
    low = np.where(np.isfinite(low), low - BOUND_TOLERANCE, low)
    high = np.where(np.isfinite(high), high + BOUND_TOLERANCE, high)
    return spaces.Box(low=low.astype(dtype), high=high.astype(dtype), dtype=dtype)


def observation_array(msg: Any, mode: ObservationMode, v_max: float, dtype: np.dtype[Any]) -> npt.NDArray[Any]:
    """``msg`` (a generated ``Observation``) in ``mode``'s layout."""
    v = msg.vector
    vec = np.fromiter(v, dtype=np.float64, count=len(v))
    if vec.shape != (VECTOR_LEN,):
        raise ValueError(f"the observation vector has {vec.shape[0]} values, not {VECTOR_LEN}")
    if mode == "vector":
        return vec.astype(dtype)
    vel = msg.velocity
    tracked = msg.target_tracked
    extra = (1.0 if tracked else 0.0, vel.x / v_max, vel.y / v_max, vel.z / v_max, msg.track.zeta if tracked else 0.0)
    return np.concatenate([vec, extra]).astype(dtype)


def info_dict(episode_id: str, obs: pb.Observation, info: pb.StepInfo) -> dict[str, Any]:
    """The Gymnasium info of a step or a reset: flat scalars (so that vector environments can
    stack them), plus the privileged truth when the episode has it.

    ``info["seed"]`` is a ``numpy.uint64`` (the server's seed, 0 … 2**64 - 1, exactly): it
    compares equal to the int, ``int(info["seed"])`` gives the Python int, ``reset(seed=...)``
    takes it back, and Gymnasium's ``SyncVectorEnv``/``AsyncVectorEnv`` stack it into a uint64
    array, as :class:`~explorer_client.vector_env.ExplorerVectorEnv` does."""
    rt = info.reward_terms
    out: dict[str, Any] = {
        "episode_id": episode_id,
        "step": info.step,
        "outcome": OUTCOME_LABELS[info.outcome],
        "detected": info.detected,
        "detection_steps": info.detection_steps,
        "collided": info.collided,
        "target_tracked": obs.target_tracked,
        "reward_boundary": rt.boundary,
        "reward_tracking": rt.tracking,
        "reward_sacrifice": rt.sacrifice,
        # The server's u64 seed as a numpy.uint64: exact, and Gymnasium's vector envs stack it
        # into a uint64 array (a Python int ≥ 2**63 overflows the int64 array they would make).
        "seed": np.uint64(info.seed),
        "rule_set": RULE_SET_LABELS[info.rule_set],
        "collision_sampling": SAMPLING_LABELS[info.collision_sampling],
    }
    if info.HasField("truth"):
        t = info.truth
        out["true_displacement"] = np.array((t.displacement.dx, t.displacement.dy, t.displacement.dh))
        out["true_distance"] = t.distance
        out["behaviour_angle"] = t.behaviour_angle if t.HasField("behaviour_angle") else float("nan")
    return out
