"""The environments' hot path (``explorer_client._lockstep``: Step and StepBatch on a
StreamSteps stream of the env's own, through grpcio's public API): the same answers and the
same errors as the unary calls, the token sent, per-request deadlines, reopening after a break,
and no thread left behind."""

from __future__ import annotations

import gc
import socket
import threading
import time
import weakref
from typing import Any

import grpc
import numpy as np
import pytest

from explorer_client import (
    DeadlineExceeded,
    EpisodeNotFound,
    ExplorerClient,
    ExplorerError,
    ExplorerEnv,
    FailedPrecondition,
    LocalServer,
    Unauthenticated,
)
from explorer_client._proto import explorer_pb2 as pb

from .conftest import CALL_TIMEOUT


def test_an_env_steps_like_the_unary_calls(address: str) -> None:
    # The env's stream and the typed client's unary Step give the same episode, value for value.
    actions = np.random.default_rng(5).uniform(-1, 1, size=(400, 2)).astype(np.float32)
    with ExplorerEnv("D0", address=address, dtype=np.float64, timeout=CALL_TIMEOUT) as env:
        obs, info = env.reset(seed=11)
        with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
            eid = client.create("D0", seed=11)[0].episode_id
            assert obs.tobytes() == client.observe(eid).observation.vector.tobytes()
            for t, a in enumerate(actions):
                obs, reward, terminated, truncated, info = env.step(a)
                unary = client.step(eid, a)
                assert obs.tobytes() == unary.observation.vector.tobytes(), t
                assert (reward, terminated, truncated) == (unary.reward, unary.terminated, unary.truncated), t
                assert (info["step"], info["outcome"], info["seed"]) == (unary.info.step, unary.outcome.label, unary.info.seed)
                if terminated or truncated:
                    break
            assert t > 50
        assert env._step_stream.is_open  # every step went over the one stream


@pytest.mark.parametrize("path", ["stream", "unary"])
def test_errors_are_the_servers_on_both_paths(address: str, path: str) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        eid = client.create(None, custom_timing=(1.0, 1))[0].episode_id
        call: Any = client._lockstep("Step") if path == "stream" else client._stub.Step
        request = pb.StepRequest(episode_id=eid, action=[0.0, 0.0])
        client._call("Step", call, request, CALL_TIMEOUT)  # the one step of its limit
        with pytest.raises(FailedPrecondition) as ended:
            client._call("Step", call, request, CALL_TIMEOUT)
        assert "ended" in ended.value.message and ended.value.method == "Step"
        client.close_episode(eid)
        with pytest.raises(EpisodeNotFound) as gone:
            client._call("Step", call, request, CALL_TIMEOUT)
        assert eid in gone.value.message
        if path == "unary":  # (the stream's deadline: test_a_late_stream_reply_is_deadline_exceeded)
            with pytest.raises(DeadlineExceeded):  # a deadline already past: never sent
                client._call("Step", call, request, -1.0)
        else:
            assert call.is_open  # error replies leave the stream open
            call.close()


def test_the_token_goes_with_the_stream() -> None:
    with LocalServer(token="stream-token") as srv:
        with ExplorerEnv("D0", address=srv.address, token="stream-token", timeout=CALL_TIMEOUT) as env:
            env.reset(seed=0)
            assert env.step(np.zeros(2, np.float32))[4]["step"] == 1
        with ExplorerClient(srv.address, token="stream-token", timeout=CALL_TIMEOUT) as good:
            eid = good.create("D0")[0].episode_id
        with ExplorerClient(srv.address, token="wrong", timeout=CALL_TIMEOUT) as wrong:
            stream = wrong._lockstep("Step")
            with pytest.raises(Unauthenticated):
                wrong._call("Step", stream, pb.StepRequest(episode_id=eid, action=[0.0, 0.0]), CALL_TIMEOUT)
            stream.close()


def test_a_late_stream_reply_is_deadline_exceeded() -> None:
    # A TCP listener that never speaks HTTP/2: the stream's first request never gets a reply,
    # and the watchdog ends it at the request's deadline.
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        address = f"127.0.0.1:{listener.getsockname()[1]}"
        with ExplorerClient(address, connect_timeout=None, timeout=CALL_TIMEOUT) as client:
            stream = client._lockstep("Step")
            start = time.monotonic()
            with pytest.raises(DeadlineExceeded) as late:
                client._call("Step", stream, pb.StepRequest(episode_id="ep-1", action=[0.0, 0.0]), 0.3)
            assert 0.3 <= time.monotonic() - start < 5.0
            assert "0.3 s" in late.value.message and late.value.method == "Step"
            assert not stream.is_open
            stream.close()


def test_a_stream_the_server_ended_is_reopened(address: str) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        eid = client.create(None, custom_timing=(1.0, 100))[0].episode_id
        stream = client._lockstep("Step")
        request = pb.StepRequest(episode_id=eid, action=[0.0, 0.0])
        assert client._call("Step", stream, request, CALL_TIMEOUT).result.info.step == 1
        first = stream._responses
        # A request over the server's message limit ends the stream with its status.
        oversized = pb.StepRequest(episode_id="x" * (65 << 20), action=[0.0, 0.0])
        with pytest.raises(ExplorerError) as ended:
            client._call("Step", stream, oversized, CALL_TIMEOUT)
        assert ended.value.code in (grpc.StatusCode.RESOURCE_EXHAUSTED, grpc.StatusCode.UNAVAILABLE)
        assert not stream.is_open
        reply = client._call("Step", stream, request, CALL_TIMEOUT)  # a new stream
        assert stream.is_open and stream._responses is not first
        assert reply.result.info.step == 2 and client.observe(eid).info.step == 2
        stream.close()


def test_retries_are_off_unless_the_options_turn_them_on() -> None:
    from explorer_client.client import _channel_options

    default = dict(_channel_options(()))
    assert default["grpc.enable_retries"] == 0
    assert default["grpc.max_receive_message_length"] == 256 * 1024 * 1024
    given = _channel_options([("grpc.enable_retries", 1), ("grpc.keepalive_time_ms", 10_000)])
    assert dict(given)["grpc.enable_retries"] == 1
    assert dict(given)["grpc.keepalive_time_ms"] == 10_000
    assert [name for name, _ in given].count("grpc.enable_retries") == 1


def _wait_for(condition: Any, seconds: float = 5.0) -> bool:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def test_an_unclosed_stream_does_not_outlive_its_env(address: str) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        eid = client.create("D0")[0].episode_id
        client.step(eid, [0.0, 0.0])  # the channel's own threads are up
        before = set(threading.enumerate())
        stream = client._lockstep("Step")
        client._call("Step", stream, pb.StepRequest(episode_id=eid, action=[0.0, 0.0]), CALL_TIMEOUT)
        watchdog = stream._watchdog
        assert watchdog is not None and watchdog.is_alive()
        assert set(threading.enumerate()) - before  # the watchdog, and grpcio's request reader
        ref = weakref.ref(stream)
        del stream
        gc.collect()
        assert ref() is None
        watchdog.join(timeout=2.0)
        assert not watchdog.is_alive()
        assert _wait_for(lambda: not set(threading.enumerate()) - before), set(threading.enumerate()) - before


def test_a_closed_stream_leaves_no_thread(address: str) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        eid = client.create("D0")[0].episode_id
        client.step(eid, [0.0, 0.0])
        before = set(threading.enumerate())
        for _ in range(3):  # open, step, close: again and again
            with ExplorerEnv("D0", client=client) as env:
                env.reset(seed=1)
                env.step(np.zeros(2, np.float32))
        assert _wait_for(lambda: not set(threading.enumerate()) - before), set(threading.enumerate()) - before


_TRAJECTORY = """
import hashlib, sys
import numpy as np
from explorer_client import ExplorerEnv, ExplorerVectorEnv
digest = hashlib.sha256()
actions = np.random.default_rng(8).uniform(-1, 1, size=(120, 3, 2)).astype(np.float32)
with ExplorerEnv("D0", address=sys.argv[1], timeout=20.0) as env:
    obs, _ = env.reset(seed=13)
    digest.update(obs.tobytes())
    for a in actions[:, 0]:
        obs, reward, terminated, truncated, info = env.step(a)
        digest.update(obs.tobytes() + repr((reward, terminated, truncated, info["step"])).encode())
        if terminated or truncated:
            env.reset()
envs = ExplorerVectorEnv(3, "D0", address=sys.argv[1], timeout=20.0)
try:
    obs, _ = envs.reset(seed=13)
    for a in actions:
        obs, rewards, terminated, truncated, infos = envs.step(a)
        digest.update(obs.tobytes() + rewards.tobytes() + terminated.tobytes() + infos["step"].tobytes())
finally:
    envs.close()
print(digest.hexdigest())
"""


def test_the_envs_work_alike_with_grpcs_legacy_client_io(address: str) -> None:
    # GRPC_EXPERIMENTS=-event_engine_client (a grpcio knob, read at its start: hence the
    # child processes) is what the README suggests for speed; the envs must not change.
    import os
    import subprocess
    import sys

    digests = []
    for experiments in (None, "-event_engine_client"):
        env = {k: v for k, v in os.environ.items() if k != "GRPC_EXPERIMENTS"}
        if experiments:
            env["GRPC_EXPERIMENTS"] = experiments
        out = subprocess.run([sys.executable, "-c", _TRAJECTORY, address], env=env, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        digests.append(out.stdout.strip())
    assert len(digests[0]) == 64 and digests[0] == digests[1]
