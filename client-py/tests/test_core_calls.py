"""The hot paths on grpcio's core channel (``explorer_client._core_calls``): used with the
installed grpcio, the same answers and the same errors as the public path, the token sent,
a fallback that takes over when grpcio's internals differ, and the lockstep stream's
deadlines and reopening."""

from __future__ import annotations

import dataclasses
import socket
import time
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
    ExplorerVectorEnv,
    FailedPrecondition,
    LocalServer,
    Unauthenticated,
)
from explorer_client._core_calls import CORE_CALLS_ENV, CoreUnary, LockstepStream
from explorer_client._wire import StepEncoder

from .conftest import CALL_TIMEOUT


def _make(cls: Any, monkeypatch: pytest.MonkeyPatch, core: bool, *args: Any, **kwargs: Any) -> Any:
    """``cls(*args, **kwargs)`` with the core path on or off for the callables it makes."""
    with monkeypatch.context() as m:
        m.setenv(CORE_CALLS_ENV, "1" if core else "0")
        return cls(*args, **kwargs)


def test_the_installed_grpcio_takes_the_core_path(address: str, monkeypatch: pytest.MonkeyPatch) -> None:
    with _make(ExplorerEnv, monkeypatch, True, "D0", address=address, timeout=CALL_TIMEOUT) as env:
        assert env._step_raw.on_core
        env.reset(seed=3)
        env.step(np.zeros(2, np.float32))
        assert env._step_raw.on_core  # no fallback happened
    with _make(ExplorerEnv, monkeypatch, False, "D0", address=address, timeout=CALL_TIMEOUT) as env:
        assert not env._step_raw.on_core


def _episode(env: ExplorerEnv, seed: int, actions: np.ndarray) -> list[tuple[Any, ...]]:
    def same(info: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in info.items() if k != "episode_id"}  # two episodes, two ids

    obs, info = env.reset(seed=seed)
    out: list[tuple[Any, ...]] = [(obs.tobytes(), same(info))]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs.tobytes(), reward, terminated, truncated, same(info)))
        if terminated or truncated:
            break
    return out


def test_both_paths_give_the_same_episode(address: str, monkeypatch: pytest.MonkeyPatch) -> None:
    actions = np.random.default_rng(5).uniform(-1, 1, size=(400, 2)).astype(np.float32)
    runs = []
    for core in (True, False):
        with _make(ExplorerEnv, monkeypatch, core, "D0", address=address, timeout=CALL_TIMEOUT) as env:
            assert env._step_raw.on_core is core
            runs.append(_episode(env, 11, actions))
    core_run, public_run = runs
    assert len(core_run) > 50
    assert core_run == public_run


def test_both_paths_give_the_same_vector_steps(address: str, monkeypatch: pytest.MonkeyPatch) -> None:
    actions = np.random.default_rng(6).uniform(-1, 1, size=(30, 4, 2)).astype(np.float32)
    runs = []
    for core in (True, False):
        env = _make(ExplorerVectorEnv, monkeypatch, core, 4, "D0", address=address, timeout=CALL_TIMEOUT)
        try:
            assert env._step_batch_raw.on_core is core
            obs, _ = env.reset(seed=21)
            steps = [obs]
            for a in actions:
                obs, rewards, terminated, truncated, infos = env.step(a)
                steps.extend([obs, rewards, terminated, truncated, infos["step"], infos["outcome"]])
            runs.append(steps)
        finally:
            env.close()
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


def test_the_typed_client_is_on_the_core_path_and_answers_alike(address: str, monkeypatch: pytest.MonkeyPatch) -> None:
    actions = np.random.default_rng(7).uniform(-1, 1, size=(60, 2))
    runs = []
    for core in (True, False):
        with _make(ExplorerClient, monkeypatch, core, address, timeout=CALL_TIMEOUT) as client:
            assert client._rpc.Step.raw.on_core is core and client._rpc.StepBatch.raw.on_core is core
            eids = [client.create("D0", seed=9 + k)[0].episode_id for k in range(2)]
            run: list[Any] = [client.reset(eids[0], seed=5), client.observe(eids[0])]
            for a in actions:
                step = client.step(eids[0], a)
                run.append(step)
                if step.done:
                    client.reset(eids[0])
            items = client.step_batch(eids, actions[:2])
            run.extend((item.result, item.reset) for item in items)
            snapshot = client.snapshot(eids[1])
            restored = client.restore(snapshot)[0]
            run.append(client.step(restored.episode_id, actions[0]))
            runs.append([_without_ids(x) for x in run])
    assert len(runs[0]) > 60
    assert runs[0] == runs[1]


def _without_ids(value: Any) -> Any:
    """``value`` (results of the typed client) as nested tuples without ``episode_id``s (two
    clients, two sets of episodes), so that runs compare with ``==``."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return tuple((f.name, _without_ids(getattr(value, f.name))) for f in dataclasses.fields(value) if f.name != "episode_id")
    if isinstance(value, np.ndarray):
        return tuple(value.tolist())
    if isinstance(value, tuple):
        return tuple(_without_ids(v) for v in value)
    return value


@pytest.mark.parametrize("path", ["stream", "core", "public"])
def test_errors_are_the_servers_on_every_path(address: str, monkeypatch: pytest.MonkeyPatch, path: str) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        eid = client.create(None, custom_timing=(1.0, 1))[0].episode_id
        core = path != "public"
        call: Any = _make(client._lockstep if path == "stream" else client._raw_unary, monkeypatch, core, "Step")
        assert call.on_core is core
        request = StepEncoder(eid).encode(0.0, 0.0)
        client._call("Step", call, request, CALL_TIMEOUT)  # the one step of its limit
        with pytest.raises(FailedPrecondition) as ended:
            client._call("Step", call, request, CALL_TIMEOUT)
        assert "ended" in ended.value.message and ended.value.method == "Step"
        client.close_episode(eid)
        with pytest.raises(EpisodeNotFound) as gone:
            client._call("Step", call, request, CALL_TIMEOUT)
        assert eid in gone.value.message
        if path != "stream":  # (the stream's deadline: test_a_late_stream_reply_is_deadline_exceeded)
            with pytest.raises(DeadlineExceeded):  # a deadline already past: never sent
                client._call("Step", call, request, -1.0)
        if path == "stream":
            call.close()


@pytest.mark.parametrize("core", [True, False])
def test_the_token_goes_with_core_calls(monkeypatch: pytest.MonkeyPatch, core: bool) -> None:
    with LocalServer(token="core-token") as srv:
        with _make(ExplorerEnv, monkeypatch, core, "D0", address=srv.address, token="core-token", timeout=CALL_TIMEOUT) as env:
            assert env._step_raw.on_core is core
            env.reset(seed=0)
            assert env.step(np.zeros(2, np.float32))[4]["step"] == 1
        with ExplorerClient(srv.address, token="core-token", timeout=CALL_TIMEOUT) as good:
            eid = good.create("D0")[0].episode_id
        with ExplorerClient(srv.address, token="wrong", timeout=CALL_TIMEOUT) as wrong:
            call = _make(wrong._raw_unary, monkeypatch, core, "Step")
            with pytest.raises(Unauthenticated):
                wrong._call("Step", call, StepEncoder(eid).encode(0.0, 0.0), CALL_TIMEOUT)


def test_a_core_channel_unlike_grpcio_186_falls_back_to_the_public_path(
    address: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    with ExplorerEnv("D0", address=address, timeout=CALL_TIMEOUT) as env:
        assert env._step_raw.on_core

        def other_signature(self: Any, *args: Any) -> Any:
            raise TypeError("segregated_call() takes exactly 8 positional arguments (9 given)")

        monkeypatch.setattr(CoreUnary, "_start", other_signature)
        monkeypatch.setattr(LockstepStream, "_open", other_signature)
        env.reset(seed=2)
        _, _, _, _, info = env.step(np.zeros(2, np.float32))
        assert info["step"] == 1
        assert not env._step_raw.on_core and not env._step_raw._fallback.on_core
        assert env.step(np.zeros(2, np.float32))[4]["step"] == 2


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
                client._call("Step", stream, StepEncoder("ep-1").encode(0.0, 0.0), 0.3)
            assert 0.3 <= time.monotonic() - start < 5.0
            assert "0.3 s" in late.value.message
            stream.close()


def test_a_stream_the_server_ended_is_reopened(address: str) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        eid = client.create(None, custom_timing=(1.0, 100))[0].episode_id
        stream = client._lockstep("Step")
        request = StepEncoder(eid).encode(0.0, 0.0)
        assert client._call("Step", stream, request, CALL_TIMEOUT)
        first = stream._call
        # A request over the server's message limit ends the stream with its status.
        with pytest.raises(ExplorerError) as ended:
            client._call("Step", stream, b"\x00" * (65 << 20), CALL_TIMEOUT)
        assert ended.value.code in (grpc.StatusCode.RESOURCE_EXHAUSTED, grpc.StatusCode.UNAVAILABLE)
        assert stream._call is None
        reply = client._call("Step", stream, request, CALL_TIMEOUT)  # a new stream
        assert stream._call is not None and stream._call is not first
        assert client.observe(eid).info.step == 2 and reply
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


def test_an_unclosed_stream_does_not_outlive_its_env(address: str) -> None:
    import gc
    import threading
    import weakref

    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        eid = client.create("D0")[0].episode_id
        stream = client._lockstep("Step")
        client._call("Step", stream, StepEncoder(eid).encode(0.0, 0.0), CALL_TIMEOUT)
        watchdog = stream._watchdog
        assert watchdog is not None and watchdog.is_alive()
        ref = weakref.ref(stream)
        del stream
        gc.collect()
        assert ref() is None
        watchdog.join(timeout=2.0)
        assert not watchdog.is_alive()
        assert all(t is not watchdog for t in threading.enumerate())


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
