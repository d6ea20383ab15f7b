"""Python client and Gymnasium environments for the Explorer simulation server.

- :class:`ExplorerClient` — a typed gRPC client (create, reset, step, step_batch, stream,
  snapshot, restore, close) whose failures are :mod:`explorer_client.errors` exceptions.
- :class:`ExplorerEnv` — one episode as a ``gymnasium.Env`` (ids ``Explorer-D0-v1`` …
  ``Explorer-D3-v1``, registered on import).
- :class:`ExplorerVectorEnv` — N episodes as a ``gymnasium.vector.VectorEnv`` over StepBatch.
- :class:`LocalServer` — start a local ``explorer-server`` for notebooks and tests.
- :func:`pin_process` — run this process (and a local server) on chosen CPUs
  (:mod:`explorer_client.affinity`: when lockstep stepping gains from it).
"""

from __future__ import annotations

from . import errors
from .affinity import pin_process
from .client import ADDRESS_ENV, CONNECT_TIMEOUT_ENV, DEFAULT_ADDRESS, DEFAULT_CONNECT_TIMEOUT, ExplorerClient, StepStream
from .env import ExplorerEnv
from .errors import (
    DeadlineExceeded,
    EnvClosed,
    EpisodeNotFound,
    ExplorerError,
    FailedPrecondition,
    InvalidArgument,
    PermissionDenied,
    ResourceExhausted,
    ServerError,
    Unauthenticated,
    Unavailable,
    Unimplemented,
)
from .local_server import LocalServer, ServerBinaryNotFound, ServerStartError, find_server_binary
from .registration import ENV_IDS, register_envs
from .types import (
    AutoReset,
    BatchItemResult,
    EpisodeDescription,
    Frame,
    Level,
    Observation,
    Outcome,
    ResetResult,
    RuleSet,
    ServerInfo,
    Snapshot,
    StepInfo,
    StepResult,
)
from .vector_env import ExplorerVectorEnv

__version__ = "0.1.0"

register_envs()

__all__ = [
    "ADDRESS_ENV",
    "CONNECT_TIMEOUT_ENV",
    "DEFAULT_CONNECT_TIMEOUT",
    "DEFAULT_ADDRESS",
    "ENV_IDS",
    "AutoReset",
    "BatchItemResult",
    "DeadlineExceeded",
    "EnvClosed",
    "EpisodeDescription",
    "EpisodeNotFound",
    "ExplorerClient",
    "ExplorerEnv",
    "ExplorerError",
    "ExplorerVectorEnv",
    "Frame",
    "FailedPrecondition",
    "InvalidArgument",
    "Level",
    "LocalServer",
    "Observation",
    "Outcome",
    "PermissionDenied",
    "ResetResult",
    "ResourceExhausted",
    "RuleSet",
    "ServerBinaryNotFound",
    "ServerError",
    "ServerInfo",
    "ServerStartError",
    "Snapshot",
    "StepInfo",
    "StepResult",
    "StepStream",
    "Unauthenticated",
    "Unavailable",
    "Unimplemented",
    "errors",
    "find_server_binary",
    "pin_process",
    "register_envs",
]
