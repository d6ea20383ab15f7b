"""ExplorerVectorEnv over StepBatch: spaces, seeding, the three autoreset modes."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from explorer_client import ExplorerClient, ExplorerEnv, ExplorerVectorEnv, FailedPrecondition

from .conftest import CALL_TIMEOUT

N = 4


def test_spaces_and_metadata(address: str) -> None:
    envs = ExplorerVectorEnv(N, "D0", address=address, timeout=CALL_TIMEOUT)
    try:
        assert envs.num_envs == N
        assert envs.single_observation_space.shape == (9,)
        assert envs.observation_space.shape == (N, 9)
        assert envs.single_action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        assert envs.action_space.shape == (N, 2)
        assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
        obs, infos = envs.reset(seed=0)
        assert obs.shape == (N, 9) and envs.observation_space.contains(obs)
        assert list(infos["seed"]) == list(range(N)) and infos["_seed"].all()
        obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
        assert obs.shape == (N, 9) and rewards.shape == (N,) and rewards.dtype == np.float64
        assert terminated.dtype == np.bool_ and truncated.dtype == np.bool_
        assert list(infos["step"]) == [1] * N
    finally:
        envs.close()


def test_make_vec_uses_step_batch(address: str) -> None:
    envs = gym.make_vec("Explorer-D2-v1", num_envs=3, address=address, timeout=CALL_TIMEOUT)
    try:
        assert isinstance(envs.unwrapped, ExplorerVectorEnv)
        assert envs.unwrapped.description.parameters["tau"] == 0.2
        envs.reset(seed=1)
        envs.step(np.zeros((3, 2), np.float32))
    finally:
        envs.close()


def test_sub_env_i_matches_a_single_env_seeded_seed_plus_i(address: str) -> None:
    rng = np.random.default_rng(5)
    acts = rng.uniform(-1, 1, size=(25, N, 2))
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        envs = ExplorerVectorEnv(N, "D0", client=client, dtype=np.float64)
        obs, _ = envs.reset(seed=100)
        vec_obs, vec_rew = [obs], []
        for a in acts:
            obs, rew, term, trunc, _ = envs.step(a)
            assert not (term | trunc).any(), "these seeds must not end an episode within 25 steps"
            vec_obs.append(obs)
            vec_rew.append(rew)
        for i in range(N):
            env = ExplorerEnv("D0", client=client, dtype=np.float64)
            o, _ = env.reset(seed=100 + i)
            single_obs, single_rew = [o], []
            for a in acts[:, i]:
                o, r, *_ = env.step(a)
                single_obs.append(o)
                single_rew.append(r)
            assert np.array(vec_obs)[:, i].tobytes() == np.array(single_obs).tobytes()
            assert np.array(vec_rew)[:, i].tobytes() == np.array(single_rew).tobytes()
            env.close()
        envs.close()


def test_same_seed_same_batch_trajectory(address: str) -> None:
    acts = np.random.default_rng(0).uniform(-1, 1, size=(20, N, 2))
    runs = []
    for _ in range(2):
        envs = ExplorerVectorEnv(N, "D1", address=address, timeout=CALL_TIMEOUT)
        try:
            obs, _ = envs.reset(seed=7)
            out, rews = [obs], []
            for a in acts:
                obs, rew, *_ = envs.step(a)
                out.append(obs)
                rews.append(rew)
            runs.append((np.array(out).tobytes(), np.array(rews).tobytes()))
        finally:
            envs.close()
    assert runs[0] == runs[1]


def test_next_step_autoreset(address: str) -> None:
    limit = 3
    envs = ExplorerVectorEnv(N, custom_timing=(1.0, limit), address=address, timeout=CALL_TIMEOUT)
    try:
        envs.reset(seed=0)
        zero = np.zeros((N, 2))
        for k in range(1, limit + 1):
            obs, rew, term, trunc, infos = envs.step(zero)
            ended = term | trunc
            assert not (ended.any() and k < limit), "these seeds must not end an episode early"
        assert trunc.all() and not term.any()
        assert list(infos["step"]) == [limit] * N and set(infos["outcome"]) == {"timeout"}
        assert "final_obs" not in infos  # next-step: the final observation is this step's obs
        final = obs.copy()
        obs, rew, term, trunc, infos = envs.step(np.ones((N, 2)))  # actions ignored: reset
        assert list(infos["step"]) == [0] * N and set(infos["outcome"]) == {""}
        assert (rew == 0).all() and not term.any() and not trunc.any()
        assert not np.array_equal(obs, final)
        obs, rew, term, trunc, infos = envs.step(zero)
        assert list(infos["step"]) == [1] * N
    finally:
        envs.close()


def test_same_step_autoreset_exposes_final_obs(address: str) -> None:
    limit = 2
    envs = ExplorerVectorEnv(
        N, custom_timing=(1.0, limit), autoreset_mode=AutoresetMode.SAME_STEP, address=address, timeout=CALL_TIMEOUT
    )
    try:
        assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
        envs.reset(seed=0)
        zero = np.zeros((N, 2))
        obs, rew, term, trunc, infos = envs.step(zero)
        assert not (term | trunc).any(), "these seeds must not end an episode on its first step"
        assert "final_obs" not in infos
        obs, rew, term, trunc, infos = envs.step(zero)
        assert trunc.all()
        assert infos["_final_obs"].all() and infos["_final_info"].all()
        assert list(infos["final_info"]["step"]) == [limit] * N
        assert set(infos["final_info"]["outcome"]) == {"timeout"}
        assert list(infos["step"]) == [0] * N  # obs and infos are the new episodes'
        for i in range(N):
            assert infos["final_obs"][i].shape == (9,)
            assert not np.array_equal(infos["final_obs"][i], obs[i])
        obs, rew, term, trunc, infos = envs.step(zero)
        assert list(infos["step"]) == [1] * N and "final_obs" not in infos
    finally:
        envs.close()


def test_disabled_autoreset_raises_then_reset_mask(address: str) -> None:
    envs = ExplorerVectorEnv(
        N, custom_timing=(1.0, 1), autoreset_mode=AutoresetMode.DISABLED, address=address, timeout=CALL_TIMEOUT
    )
    try:
        envs.reset(seed=0)
        _, _, term, trunc, _ = envs.step(np.zeros((N, 2)))
        assert (term | trunc).all()
        with pytest.raises(FailedPrecondition):
            envs.step(np.zeros((N, 2)))
        mask = np.array([True] * N)
        _, infos = envs.reset(options={"reset_mask": mask})
        assert list(infos["step"]) == [0] * N
        _, _, _, _, infos = envs.step(np.zeros((N, 2)))
        assert list(infos["step"]) == [1] * N
    finally:
        envs.close()


def test_wrong_action_shape_is_refused(address: str) -> None:
    envs = ExplorerVectorEnv(2, address=address, timeout=CALL_TIMEOUT)
    try:
        envs.reset(seed=0)
        with pytest.raises(ValueError, match="shape"):
            envs.step(np.zeros((3, 2)))
    finally:
        envs.close()


def test_close_releases_every_sub_episode(address: str) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        envs = ExplorerVectorEnv(3, client=client)
        ids = set(envs.episode_ids)
        assert ids <= {e.episode_id for e in client.list_episodes()}
        envs.close()
        assert not ids & {e.episode_id for e in client.list_episodes()}


@pytest.mark.parametrize("observation", ["vector", "rich"])
def test_observations_stay_in_the_space_at_the_region_boundaries(address: str, observation: str) -> None:
    # Sub-envs 0..3 climb, dive and fly straight into the walls; the rest fly at random.
    # Each of D0's 400 steps of 16 episodes must be inside observation_space, in float64 too.
    n = 16
    envs = ExplorerVectorEnv(n, "D0", observation=observation, dtype=np.float64, address=address, timeout=CALL_TIMEOUT)
    try:
        obs, _ = envs.reset(seed=3)
        rng = np.random.default_rng(1)
        fixed = np.array([[0.0, 1.0], [0.0, -1.0], [0.0, 0.0], [1.0, 0.0]])
        space = envs.single_observation_space
        outside = []
        for _ in range(400):
            acts = rng.uniform(-1, 1, size=(n, 2))
            acts[:4] = fixed
            obs, *_ = envs.step(acts)
            outside += [row for row in obs if not space.contains(row)]
        assert not outside, f"{len(outside)} observations outside {space}: {outside[:3]}"
    finally:
        envs.close()


def test_infos_have_the_single_envs_keys_and_values(address: str) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        envs = ExplorerVectorEnv(2, "D0", client=client, privileged_info=True)
        single = ExplorerEnv("D0", client=client, privileged_info=True)
        try:
            _, infos = envs.reset(seed=9)
            _, info = single.reset(seed=9)
            assert {k for k in infos if not k.startswith("_")} == set(info)
            act = np.array([[0.3, -0.2], [0.0, 0.0]])
            _, _, _, _, infos = envs.step(act)
            _, _, _, _, info = single.step(act[0])
            for key, value in info.items():
                if key == "episode_id":
                    assert infos[key][0] == envs.episode_ids[0] and value == single.episode_id
                else:
                    np.testing.assert_array_equal(infos[key][0], value, err_msg=key)
                assert infos["_" + key].all()
        finally:
            single.close()
            envs.close()


def _assert_info_row(infos: dict, i: int, info: dict, at: str) -> None:
    for key, value in info.items():
        if key != "episode_id":
            np.testing.assert_array_equal(infos[key][i], value, err_msg=f"{at}: {key}")


@pytest.mark.parametrize("observation", ["vector", "rich"])
@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_column_replies_match_single_envs_through_autoresets(address: str, observation: str, mode: AutoresetMode) -> None:
    """The vector env reads StepBatch replies in columns; every observation, reward, flag and
    info (final ones included) equals what single envs, which read per-item messages, give
    for the same seeds and actions, across several autoresets."""
    limit, steps, n = 3, 10, 3
    acts = np.random.default_rng(11).uniform(-1, 1, size=(steps, n, 2))
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        envs = ExplorerVectorEnv(
            n, custom_timing=(1.0, limit), autoreset_mode=mode, client=client, observation=observation, dtype=np.float64
        )
        assert envs._use_columns
        assert envs._encoder.packed  # the server offers batch_packed: ids and actions, no items
        singles = [
            ExplorerEnv(custom_timing=(1.0, limit), client=client, observation=observation, dtype=np.float64) for _ in range(n)
        ]
        try:
            obs, _ = envs.reset(seed=50)
            for i, env in enumerate(singles):
                env.reset(seed=50 + i)
            ended = [False] * n
            for t in range(steps):
                obs, rew, term, trunc, infos = envs.step(acts[t])
                for i, env in enumerate(singles):
                    at = f"step {t}, sub-env {i}"
                    if mode is AutoresetMode.NEXT_STEP and ended[i]:
                        o, info = env.reset()
                        r, te, tr = 0.0, False, False
                    else:
                        o, r, te, tr, info = env.step(acts[t, i])
                    ended[i] = te or tr
                    assert (rew[i], term[i], trunc[i]) == (r, te, tr), at
                    if mode is AutoresetMode.SAME_STEP and ended[i]:
                        assert infos["_final_obs"][i], at
                        assert infos["final_obs"][i].tobytes() == o.tobytes(), at
                        _assert_info_row(infos["final_info"], i, info, at + " (final)")
                        o, info = env.reset()
                        ended[i] = False
                    assert obs[i].tobytes() == o.tobytes(), at
                    _assert_info_row(infos, i, info, at)
        finally:
            for env in singles:
                env.close()
            envs.close()


@pytest.mark.parametrize("privileged", [False, True])  # columns, and per-item replies
def test_step_returns_arrays_the_caller_may_modify(address: str, privileged: bool) -> None:
    envs = ExplorerVectorEnv(3, "D0", address=address, privileged_info=privileged, timeout=CALL_TIMEOUT)
    try:
        envs.reset(seed=2)
        obs, rewards, terminated, truncated, infos = envs.step(np.zeros((3, 2), np.float32))
        arrays = {"obs": obs, "rewards": rewards, "terminated": terminated, "truncated": truncated}
        arrays.update({k: v for k, v in infos.items() if isinstance(v, np.ndarray)})
        assert [k for k, v in arrays.items() if not v.flags.writeable] == []
        rewards[0] = 123.0  # the env's own state is not behind it
        assert envs.step(np.zeros((3, 2), np.float32))[1][0] != 123.0
    finally:
        envs.close()


def test_a_server_with_only_the_first_column_layout_gets_per_item_requests(address: str) -> None:
    # "batch_columns" (varint steps and seeds, fields since reserved) is not read any more: the
    # env asks such a server for per-item replies, and the steps are the same.
    import dataclasses

    acts = np.random.default_rng(12).uniform(-1, 1, size=(8, 2, 2))
    runs = []
    for capability in ("batch_columns_v2", "batch_columns"):
        with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
            info = client.server_info()
            assert "batch_columns_v2" in info.capabilities and "batch_columns" not in info.capabilities
            client._server_info = dataclasses.replace(info, capabilities=info.capabilities - {"batch_columns_v2"} | {capability})
            envs = ExplorerVectorEnv(2, "D0", client=client)
            try:
                assert envs._use_columns is (capability == "batch_columns_v2")
                steps = [envs.reset(seed=3)[0]]
                for a in acts:
                    obs, rew, term, trunc, infos = envs.step(a)
                    steps.extend([obs, rew, term, trunc, infos["step"], infos["seed"], infos["detection_steps"]])
                runs.append(steps)
            finally:
                envs.close()
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)
