"""Gymnasium ids of the Explorer environments: ``Explorer-D0-v1`` … ``Explorer-D3-v1``.

Importing :mod:`explorer_client` registers them (Gymnasium ≥ 1.0 loads no plugins by itself);
``gym.make("explorer_client:Explorer-D0-v1")`` imports the package on the fly. Each id sets
``level``; ``gym.make_vec`` uses :class:`~explorer_client.vector_env.ExplorerVectorEnv` (one
StepBatch per step) unless another ``vectorization_mode`` is asked for.

``spec.max_episode_steps`` is the level's step limit (:data:`STEP_LIMITS`: D0 400, D1 800,
D2 2000, D3 4000), so ``gym.make`` adds Gymnasium's ``TimeLimit`` there; the server truncates
at the same step itself, so the two agree. With ``custom_timing`` or a ``step_limit`` override,
pass ``max_episode_steps=`` to ``gym.make`` too (``-1``: no ``TimeLimit``).
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ENV_IDS", "STEP_LIMITS", "register_envs"]

ENV_IDS: tuple[str, ...] = tuple(f"Explorer-D{k}-v1" for k in range(4))
STEP_LIMITS: tuple[int, ...] = (400, 800, 2000, 4000)
"""The server's step limit of each level (what GetServerInfo lists), the ids' ``max_episode_steps``."""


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
            max_episode_steps=STEP_LIMITS[k],
            disable_env_checker=False,
        )
