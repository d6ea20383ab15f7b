"""ExplorerVectorEnv over StepBatch: spaces, seeding, the three autoreset modes."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from explorer_client import ExplorerClient, ExplorerEnv, ExplorerError, ExplorerVectorEnv, FailedPrecondition
from explorer_client._proto import explorer_pb2 as pb
from explorer_client.vector_env import _BatchDecoder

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
        assert envs._packed and not envs._request.items  # the server offers batch_packed: ids and actions, no items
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


@pytest.mark.parametrize(
    ("offered", "columns", "packed"),
    [
        # "batch_columns" (varint steps and seeds, fields since reserved) is not read any more:
        # the env asks such a server for per-item replies.
        ({"batch_columns", "batch_packed"}, False, True),
        # Without "batch_packed" the requests carry one StepBatchItem per sub-env.
        ({"batch_columns_v2"}, True, False),
    ],
)
def test_older_servers_get_the_request_and_reply_forms_they_offer(
    address: str, offered: set[str], columns: bool, packed: bool
) -> None:
    # The same steps, whatever the forms: compared with the current server's (columns, packed).
    import dataclasses

    acts = np.random.default_rng(12).uniform(-1, 1, size=(8, 2, 2))
    runs = []
    for capabilities in (None, offered):
        with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
            info = client.server_info()
            assert {"batch_columns_v2", "batch_packed"} <= info.capabilities and "batch_columns" not in info.capabilities
            if capabilities is not None:
                others = info.capabilities - {"batch_columns_v2", "batch_packed"}
                client._server_info = dataclasses.replace(info, capabilities=others | capabilities)
            envs = ExplorerVectorEnv(2, "D0", client=client)
            try:
                assert envs._use_columns is (capabilities is None or columns)
                assert envs._packed is (capabilities is None or packed)
                assert len(envs._request.items) == (0 if envs._packed else 2)
                steps = [envs.reset(seed=3)[0]]
                for a in acts:
                    obs, rew, term, trunc, infos = envs.step(a)
                    steps.extend([obs, rew, term, trunc, infos["step"], infos["seed"], infos["detection_steps"]])
                runs.append(steps)
            finally:
                envs.close()
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


def test_lean_infos_match_full_infos(address: str) -> None:
    acts = np.random.default_rng(3).uniform(-1, 1, size=(30, 3, 2))
    out = {}
    for level in ("full", "lean"):
        envs = ExplorerVectorEnv(3, custom_timing=(1.0, 10), infos=level, address=address, timeout=CALL_TIMEOUT)
        try:
            obs, infos = envs.reset(seed=4)
            rows = [(obs, infos)]
            for a in acts:
                obs, rew, term, trunc, infos = envs.step(a)
                rows.append((obs, infos, rew, term, trunc))
            out[level] = rows
        finally:
            envs.close()
    for full, lean in zip(out["full"], out["lean"]):
        assert full[0].tobytes() == lean[0].tobytes()
        assert set(lean[1]) == {"step", "outcome", "detection_steps", "_step", "_outcome", "_detection_steps"}
        for key in ("step", "outcome", "detection_steps"):
            np.testing.assert_array_equal(full[1][key], lean[1][key])
        for a, b in zip(full[2:], lean[2:]):
            np.testing.assert_array_equal(a, b)


def _columns(**values: Any) -> pb.BatchColumns:
    """Two rows of BatchColumns, with the given columns replaced."""
    columns: dict[str, Any] = dict(
        rows=2, observations=[0.25 * k for k in range(18)], target_tracked=[False, True],
        velocities=[0.1] * 6, zeta=[0.0, 0.5], rewards=[-1.0, -0.0], terminated=[False, True],
        truncated=[True, False], outcomes=[pb.OUTCOME_TIMEOUT, pb.OUTCOME_LOCATED], steps=[3, 4_000_000_000],
        detected=[True, False], detection_steps=[0, 9], collided=[False, False],
        reward_terms=[0.0] * 6, seeds=[5, 2**64 - 1],
    )
    columns.update(values)
    return pb.BatchColumns(**columns)


def _rich_decoder() -> _BatchDecoder:
    return _BatchDecoder("rich", 0.3, np.dtype(np.float64), False, ["e1", "e2"], "paper", "discrete", "full")


@pytest.mark.parametrize("chunks", [1, 2])
def test_the_column_decoder_reads_every_column(chunks: int) -> None:
    columns = _columns()
    if chunks == 2:
        # A producer may split a packed field into chunks; concatenated messages merge, so
        # this reply has two chunks of every column.
        first = pb.BatchColumns(rows=2, observations=columns.observations[:9], steps=columns.steps[:1], seeds=columns.seeds[:1])
        rest = pb.BatchColumns()
        rest.CopyFrom(columns)
        del rest.observations[:9], rest.steps[:1], rest.seeds[:1]
        columns = pb.BatchColumns.FromString(first.SerializeToString() + rest.SerializeToString())
        assert list(columns.steps) == [3, 4_000_000_000]
    reply = pb.StepBatchResponse.FromString(pb.StepBatchResponse(columns=columns).SerializeToString())
    obs, rewards, terminated, truncated, cols, reset_rows, *_rest, k = _rich_decoder().decode_columns(reply)
    assert k == 2 and reset_rows == []
    np.testing.assert_array_equal(obs[:, :9], np.reshape([0.25 * k for k in range(18)], (2, 9)))
    np.testing.assert_array_equal(obs[:, 9], [0.0, 1.0])  # target_tracked
    np.testing.assert_array_equal(obs[:, 13], [0.0, 0.5])  # zeta
    assert rewards.tolist() == [-1.0, 0.0] and np.signbit(rewards[1])  # a packed column keeps -0.0
    assert terminated.tolist() == [False, True] and truncated.tolist() == [True, False]
    assert cols["step"].tolist() == [3, 4_000_000_000] and cols["step"].dtype == np.int64
    assert cols["outcome"].tolist() == ["timeout", "located"] and cols["detection_steps"].tolist() == [0, 9]
    assert cols["seed"].tolist() == [5, 2**64 - 1] and cols["seed"].dtype == np.uint64
    assert cols["detected"].tolist() == [True, False] and cols["target_tracked"].tolist() == [False, True]
    for array in (obs, rewards, terminated, truncated, *cols.values()):
        assert array.flags.writeable


@pytest.mark.parametrize("column", ["observations", "steps", "terminated", "seeds"])
def test_a_column_of_the_wrong_length_is_an_error(column: str) -> None:
    short = list(getattr(_columns(), column))[:-1]
    reply = pb.StepBatchResponse(columns=_columns(**{column: short}))
    with pytest.raises(ExplorerError, match=column):
        _rich_decoder().decode_columns(reply)
