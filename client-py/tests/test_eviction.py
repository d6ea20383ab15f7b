"""Episodes the server evicted after its --idle-timeout: reset replaces them (with a warning,
and the same result as a fresh reset with the same seed); step raises EpisodeNotFound."""

from __future__ import annotations

import time
from typing import Iterator

import numpy as np
import pytest

from explorer_client import EpisodeNotFound, ExplorerClient, ExplorerEnv, ExplorerVectorEnv, LocalServer

from .conftest import CALL_TIMEOUT


@pytest.fixture(scope="module")
def evicting() -> Iterator[LocalServer]:
    with LocalServer(args=["--idle-timeout", "1"]) as srv:
        yield srv


def _wait_evicted(address: str, ids: list[str], seconds: float = 15.0) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as watcher:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            live = {e.episode_id for e in watcher.list_episodes()}
            if not live & set(ids):
                return
            time.sleep(0.2)
    raise AssertionError(f"{ids} were not evicted within {seconds} s")


def test_an_evicted_env_is_replaced_by_reset(evicting: LocalServer) -> None:
    with ExplorerEnv("D0", address=evicting.address, timeout=CALL_TIMEOUT) as env:
        first, _ = env.reset(seed=5)
        stepped = env.step(np.array([0.3, -0.2], np.float32))[0]
        old = env.episode_id
        assert old is not None
        _wait_evicted(evicting.address, [old])
        with pytest.raises(EpisodeNotFound, match=old):  # the state is gone: no silent restart
            env.step(np.zeros(2, np.float32))
        with pytest.warns(RuntimeWarning, match="no longer had 1 episode"):
            obs, info = env.reset(seed=5)
        assert env.episode_id != old and info["episode_id"] == env.episode_id
        assert obs.tobytes() == first.tobytes() and info["seed"] == 5
        assert env.step(np.array([0.3, -0.2], np.float32))[0].tobytes() == stepped.tobytes()
        assert env.client.owned_episodes == {env.episode_id}


def test_an_evicted_vector_env_is_replaced_by_reset(evicting: LocalServer) -> None:
    actions = np.random.default_rng(4).uniform(-1, 1, size=(3, 2)).astype(np.float32)
    envs = ExplorerVectorEnv(3, "D0", address=evicting.address, timeout=CALL_TIMEOUT)
    try:
        first, _ = envs.reset(seed=7)
        stepped = envs.step(actions)
        old = list(envs.episode_ids)
        _wait_evicted(evicting.address, old)
        with pytest.warns(RuntimeWarning, match="no longer had 3 episode"):
            obs, infos = envs.reset(seed=7)
        assert set(envs.episode_ids).isdisjoint(old) and list(infos["episode_id"]) == envs.episode_ids
        assert obs.tobytes() == first.tobytes()
        again = envs.step(actions)
        for a, b in zip(stepped[:4], again[:4]):
            np.testing.assert_array_equal(a, b)
        assert list(again[4]["episode_id"]) == envs.episode_ids
        assert envs.client.owned_episodes == set(envs.episode_ids)
    finally:
        envs.close()


def test_only_the_gone_sub_envs_are_replaced(address: str) -> None:
    # A closed episode is gone just like an evicted one; the others keep theirs, reset once.
    envs = ExplorerVectorEnv(3, "D0", address=address, timeout=CALL_TIMEOUT)
    try:
        first, _ = envs.reset(seed=9)
        kept = [envs.episode_ids[0], envs.episode_ids[2]]
        envs.client.close_episode(envs.episode_ids[1])
        with pytest.warns(RuntimeWarning, match="no longer had 1 episode"):
            obs, infos = envs.reset(seed=9)
        assert [envs.episode_ids[0], envs.episode_ids[2]] == kept and envs.episode_ids[1] not in kept
        assert obs.tobytes() == first.tobytes()
        assert envs.step(np.zeros((3, 2), np.float32))[0].shape == (3, 9)
    finally:
        envs.close()
