"""Servers started with limits, a token or TLS: the matching exceptions and connection options."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from explorer_client import (
    ExplorerClient,
    ExplorerEnv,
    ExplorerVectorEnv,
    LocalServer,
    ResourceExhausted,
    Unauthenticated,
)

from .conftest import CALL_TIMEOUT


@pytest.fixture(scope="module")
def small_server() -> Iterator[LocalServer]:
    with LocalServer(args=["--max-batch", "4", "--max-episodes", "6"]) as srv:
        yield srv


def test_batch_beyond_the_cap_is_resource_exhausted(small_server: LocalServer) -> None:
    with ExplorerClient(small_server.address, timeout=CALL_TIMEOUT) as client:
        assert client.server_info().limits.max_batch == 4
        ids = [client.create("D0")[0].episode_id for _ in range(5)]
        with pytest.raises(ResourceExhausted) as err:
            client.step_batch(ids, np.zeros((5, 2)))
        assert "4" in err.value.message
        # All or nothing: no episode was stepped.
        assert all(client.observe(eid).info.step == 0 for eid in ids)


def test_episodes_beyond_the_cap_are_resource_exhausted(small_server: LocalServer) -> None:
    with ExplorerClient(small_server.address, timeout=CALL_TIMEOUT) as client:
        for _ in range(6):
            client.create("D0")
        with pytest.raises(ResourceExhausted) as err:
            client.create("D0")
        assert err.value.message
    # Leaving the block closed all six: there is room again.
    with ExplorerClient(small_server.address, timeout=CALL_TIMEOUT) as client:
        client.create("D0")


def test_vector_env_larger_than_max_batch_is_refused_before_creating(small_server: LocalServer) -> None:
    with pytest.raises(ValueError, match="max_batch"):
        ExplorerVectorEnv(5, address=small_server.address, timeout=CALL_TIMEOUT)


def test_token_is_required_and_sent() -> None:
    with LocalServer(token="s3cret-token") as srv:
        with ExplorerClient(srv.address, timeout=CALL_TIMEOUT) as anonymous:
            with pytest.raises(Unauthenticated) as err:
                anonymous.create("D0")
            assert err.value.message
            assert anonymous.health()  # grpc.health.v1 is exempt
        with ExplorerClient(srv.address, token="wrong", timeout=CALL_TIMEOUT) as wrong:
            with pytest.raises(Unauthenticated):
                wrong.server_info()
        with ExplorerClient(srv.address, token="s3cret-token", timeout=CALL_TIMEOUT) as good:
            assert "auth" in good.server_info().capabilities
            eid = good.create("D0", seed=1)[0].episode_id
            assert good.step(eid, [0.0, 0.0]).info.step == 1
        env = ExplorerEnv("D0", address=srv.address, token="s3cret-token", timeout=CALL_TIMEOUT)
        env.reset(seed=0)
        env.step(np.zeros(2, np.float32))
        env.close()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command to make a certificate")
def test_tls(tmp_path: Path) -> None:
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out", str(cert),
         "-days", "1", "-subj", "/CN=localhost", "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost"],
        check=True, capture_output=True, timeout=60,
    )
    with LocalServer(tls_cert=cert, tls_key=key) as srv:
        with ExplorerClient(srv.address, root_certificates=cert, timeout=CALL_TIMEOUT) as client:
            assert client.tls
            assert "tls" in client.server_info().capabilities
            eid = client.create("D0", seed=2)[0].episode_id
            assert client.step(eid, [0.5, 0.5]).info.step == 1
            # The environments' hot paths (their StreamSteps streams) go over the same TLS channel.
            with ExplorerEnv("D0", client=client) as env:
                env.reset(seed=1)
                assert env.step(np.zeros(2, np.float32))[4]["step"] == 1
                assert env._step_stream.is_open
            vec = ExplorerVectorEnv(3, "D0", client=client)
            try:
                vec.reset(seed=1)
                assert list(vec.step(np.zeros((3, 2), np.float32))[4]["step"]) == [1, 1, 1]
                assert vec._step_batch_stream.is_open
            finally:
                vec.close()
        # A plaintext client cannot talk to it.
        plain = ExplorerClient(srv.address, connect_timeout=None, timeout=2.0)
        with pytest.raises(Exception):
            plain.server_info()
        plain.close(timeout=0.5)
