"""ExplorerClient against the real server: every RPC, errors as exceptions, deadlines, owned
episodes."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from explorer_client import (
    AutoReset,
    DeadlineExceeded,
    EpisodeNotFound,
    ExplorerClient,
    ExplorerError,
    FailedPrecondition,
    InvalidArgument,
    Level,
    Outcome,
    RuleSet,
    Unavailable,
)
from explorer_client.types import CollisionSampling

from .conftest import CALL_TIMEOUT


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 2))


def test_server_info_describes_the_protocol(client: ExplorerClient) -> None:
    info = client.server_info()
    assert info.protocol_version == "explorer.v1"
    assert {"step_batch", "stream_steps", "snapshot", "restore", "auto_reset_next_step"} <= info.capabilities
    assert [lv.name for lv in info.levels] == ["D0", "D1", "D2", "D3"]
    assert [(lv.tau, lv.step_limit) for lv in info.levels] == [(1.0, 400), (0.5, 800), (0.2, 2000), (0.1, 4000)]
    assert info.rule_sets[0] == "paper"
    assert info.observation_spec.shape == (9,)
    assert info.action_spec.shape == (2,)
    assert list(info.action_spec.minimum) == [-1.0, -1.0]
    assert info.limits.max_batch >= 64
    assert client.health() is True


def test_create_reports_parameters_and_first_observation(client: ExplorerClient) -> None:
    desc, first = client.create("D2", rule_set="physical", seed=11, privileged_info=True)
    assert desc.episode_id
    assert desc.parameters["tau"] == 0.2
    assert desc.parameters["step_limit"] == 2000
    assert desc.rule_set is RuleSet.PHYSICAL
    assert desc.parameters["collision_sampling"] is CollisionSampling.SWEPT
    assert first.info.step == 0
    assert first.info.seed == 11
    assert first.info.truth is not None and first.info.truth.distance > 0
    assert first.observation.vector.shape == (9,)
    assert first.observation.target_tracked == (first.observation.track is not None)
    assert desc.episode_id in client.owned_episodes


def test_step_reset_observe_roundtrip(client: ExplorerClient) -> None:
    desc, first = client.create(Level.D0, seed=3)
    eid = desc.episode_id
    r = client.step(eid, [0.25, -0.5])
    assert r.info.step == 1
    assert r.outcome is Outcome.NONE and not r.done
    assert math.isclose(
        r.reward, r.info.reward_terms.boundary + r.info.reward_terms.tracking + r.info.reward_terms.sacrifice
    )
    seen = client.observe(eid)
    assert seen.info.step == 1
    np.testing.assert_array_equal(seen.observation.vector, r.observation.vector)
    again = client.reset(eid, seed=3)
    np.testing.assert_array_equal(again.observation.vector, first.observation.vector)
    assert again.info.step == 0


def test_same_seed_same_trajectory_bit_for_bit(client: ExplorerClient) -> None:
    acts = _actions(30, seed=1)
    runs = []
    for _ in range(2):
        desc, first = client.create("D1", seed=2024)
        traj = [first.observation.vector]
        rewards = []
        for a in acts:
            r = client.step(desc.episode_id, a)
            traj.append(r.observation.vector)
            rewards.append(r.reward)
        runs.append((np.array(traj), np.array(rewards)))
    assert runs[0][0].tobytes() == runs[1][0].tobytes()
    assert runs[0][1].tobytes() == runs[1][1].tobytes()
    desc, first = client.create("D1", seed=2025)
    assert first.observation.vector.tobytes() != runs[0][0][0].tobytes()


def test_snapshot_restore_forks_bit_identically(client: ExplorerClient) -> None:
    desc, _ = client.create("D0", seed=5)
    eid = desc.episode_id
    for a in _actions(5, seed=2):
        client.step(eid, a)
    snap = client.snapshot(eid)
    assert snap.step == 5 and len(snap.data) > 0
    fork, current = client.restore(snap)
    assert fork.episode_id != eid
    assert current.info.step == 5
    assert fork.episode_id in client.owned_episodes
    for a in _actions(10, seed=3):
        x = client.step(eid, a)
        y = client.step(fork.episode_id, a)
        assert x.observation.vector.tobytes() == y.observation.vector.tobytes()
        assert x.reward == y.reward


def test_step_batch_equals_single_steps(client: ExplorerClient) -> None:
    ids_a = [client.create("D0", seed=100 + i)[0].episode_id for i in range(4)]
    ids_b = [client.create("D0", seed=100 + i)[0].episode_id for i in range(4)]
    acts = _actions(4, seed=9)
    batch = client.step_batch(ids_a, acts)
    assert [item.episode_id for item in batch] == ids_a
    for item, eid, a in zip(batch, ids_b, acts):
        single = client.step(eid, a)
        assert item.result is not None and item.reset is None
        assert item.result.observation.vector.tobytes() == single.observation.vector.tobytes()
        assert item.result.reward == single.reward


def test_step_batch_same_step_autoreset_returns_final_transition_and_reset(client: ExplorerClient) -> None:
    eid = client.create(custom_timing=(1.0, 2), seed=1)[0].episode_id
    first = client.step_batch([eid], [[0.0, 0.0]], auto_reset=AutoReset.SAME_STEP)[0]
    assert first.reset is None and first.result is not None and not first.result.done
    last = client.step_batch([eid], [[0.0, 0.0]], auto_reset="same_step")[0]
    assert last.result is not None and last.result.truncated and last.result.outcome is Outcome.TIMEOUT
    assert last.reset is not None and last.reset.info.step == 0


def test_stream_pipelines_in_order_and_matches_unary(client: ExplorerClient) -> None:
    a = client.create("D0", seed=77)[0].episode_id
    b = client.create("D0", seed=77)[0].episode_id
    acts = _actions(20, seed=4)
    with client.stream(timeout=CALL_TIMEOUT) as stream:
        tags = [stream.send_step(a, act) for act in acts]
        assert stream.pending == 20
        replies = [stream.recv() for _ in tags]
        assert [tag for tag, _ in replies] == tags
        reset = stream.reset(a, seed=77)
        assert reset.info.step == 0
        with pytest.raises(InvalidArgument):
            stream.step(a, [float("nan"), 0.0])
        # The stream survives an error in one request.
        assert stream.observe(a).info.step == 0
    for (_, streamed), act in zip(replies, acts):
        unary = client.step(b, act)
        assert streamed.observation.vector.tobytes() == unary.observation.vector.tobytes()


def test_unknown_episode_is_episode_not_found(client: ExplorerClient) -> None:
    with pytest.raises(EpisodeNotFound) as err:
        client.step("no-such-episode", [0.0, 0.0])
    assert err.value.message  # the server's own words
    assert err.value.method == "Step"


@pytest.mark.parametrize("action", [[float("nan"), 0.0], [0.0, float("inf")], [0.1, 0.2, 0.3], [0.5]])
def test_bad_action_is_invalid_argument_with_the_servers_message(client: ExplorerClient, action: list[float]) -> None:
    eid = client.create("D0", seed=1)[0].episode_id
    with pytest.raises(InvalidArgument) as err:
        client.step(eid, action)
    assert "action" in err.value.message


def test_bad_parameter_is_invalid_argument_naming_it(client: ExplorerClient) -> None:
    with pytest.raises(InvalidArgument) as err:
        client.create(custom_timing=(0.01, 10))  # below Appendix A's bound
    assert "tau" in err.value.message
    with pytest.raises(ValueError, match="unknown parameter"):
        client.create("D0", overrides={"no_such_parameter": 1.0})


def test_stepping_an_ended_episode_is_failed_precondition(client: ExplorerClient) -> None:
    eid = client.create(custom_timing=(1.0, 1), seed=1)[0].episode_id
    r = client.step(eid, [0.0, 0.0])
    assert r.truncated and r.outcome is Outcome.TIMEOUT
    with pytest.raises(FailedPrecondition) as err:
        client.step(eid, [0.0, 0.0])
    assert err.value.message
    client.reset(eid)
    assert client.step(eid, [0.0, 0.0]).info.step == 1


def test_close_episode_then_not_found(client: ExplorerClient) -> None:
    eid = client.create("D0")[0].episode_id
    client.close_episode(eid)
    assert eid not in client.owned_episodes
    with pytest.raises(EpisodeNotFound):
        client.observe(eid)


def test_context_manager_closes_its_episodes(address: str, client: ExplorerClient) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as other:
        ids = [other.create("D0")[0].episode_id for _ in range(3)]
        held = {e.episode_id for e in client.list_episodes()}
        assert set(ids) <= held
    held = {e.episode_id for e in client.list_episodes()}
    assert not set(ids) & held
    assert other.closed


def test_deadline_exceeded_on_a_server_that_never_answers() -> None:
    # A socket that accepts TCP connections (the kernel's backlog) but never speaks HTTP/2:
    # a hung server. The call must end at its deadline, not hang.
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as mute:
        mute.bind(("127.0.0.1", 0))
        mute.listen(8)
        address = f"127.0.0.1:{mute.getsockname()[1]}"
        client = ExplorerClient(address, connect_timeout=None, timeout=0.5)
        start = time.monotonic()
        with pytest.raises(DeadlineExceeded):
            client.create("D0")
        assert time.monotonic() - start < 5.0
        with pytest.raises(DeadlineExceeded):
            client.server_info(timeout=0.2)
        client.close(timeout=0.2)


def test_stream_deadline_bounds_the_stream(client: ExplorerClient) -> None:
    eid = client.create("D0", seed=1)[0].episode_id
    with client.stream(timeout=0.3) as stream:
        assert stream.step(eid, [0.0, 0.0]).info.step == 1
        time.sleep(0.6)
        with pytest.raises(DeadlineExceeded):
            stream.step(eid, [0.0, 0.0])


def test_unreachable_server_is_unavailable() -> None:
    with pytest.raises(Unavailable):
        ExplorerClient("127.0.0.1:1", connect_timeout=0.5)
    lazy = ExplorerClient("127.0.0.1:1", connect_timeout=None, timeout=2.0)
    with pytest.raises(Unavailable):
        lazy.server_info()
    lazy.close()


def test_exceptions_share_a_base_and_keep_the_code(client: ExplorerClient) -> None:
    with pytest.raises(ExplorerError) as err:
        client.reset("missing")
    assert err.value.code.name == "NOT_FOUND"
    assert "NOT_FOUND" in str(err.value)
