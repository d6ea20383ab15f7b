"""Shared fixtures: one real ``explorer-server`` per test session on 127.0.0.1 (a free port),
and clients that close their episodes after each test."""

from __future__ import annotations

from typing import Iterator

import pytest

from explorer_client import ExplorerClient, LocalServer

# Every call in the tests has a deadline of its own; no RPC may wait longer than this.
CALL_TIMEOUT = 20.0


@pytest.fixture(scope="session")
def server() -> Iterator[LocalServer]:
    with LocalServer(startup_timeout=30.0) as srv:
        yield srv


@pytest.fixture
def address(server: LocalServer) -> str:
    return server.address


@pytest.fixture
def client(server: LocalServer) -> Iterator[ExplorerClient]:
    with ExplorerClient(server.address, timeout=CALL_TIMEOUT) as c:
        yield c
