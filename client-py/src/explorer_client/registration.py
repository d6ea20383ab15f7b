"""Gymnasium ids of the Explorer environments: ``Explorer-D0-v1`` … ``Explorer-D3-v1``.

Importing :mod:`explorer_client` registers them (Gymnasium ≥ 1.0 loads no plugins by itself);
``gym.make("explorer_client:Explorer-D0-v1")`` imports the package on the fly. Each id sets
``level``; ``gym.make_vec`` uses :class:`~explorer_client.vector_env.ExplorerVectorEnv` (one
StepBatch per step) unless another ``vectorization_mode`` is asked for. No ``TimeLimit`` is
added: the server truncates at the level's step limit itself.
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ENV_IDS", "register_envs"]

ENV_IDS: tuple[str, ...] = tuple(f"Explorer-D{k}-v1" for k in range(4))


def register_envs() -> None:
    """Register the four ids (idempotent)."""
    for k, env_id in enumerate(ENV_IDS):
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="explorer_client.env:ExplorerEnv",
            vector_entry_point="explorer_client.vector_env:ExplorerVectorEnv",
            kwargs={"level": f"D{k}"},
            disable_env_checker=False,
        )
