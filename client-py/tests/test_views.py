"""The raw-bytes views of the hot-path replies read what the generated classes read, and the
decoders fall back to the generated classes when a vector is not one packed chunk."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from explorer_client import ExplorerClient, ExplorerEnv, ExplorerVectorEnv
from explorer_client._proto import explorer_pb2 as pb
from explorer_client._views import StepBatchResponseView, StepResponseView, column_from_bytes
from explorer_client._wire import _key, _len_delimited, _varint
from explorer_client.observation import OUTCOME_LABELS
from explorer_client.vector_env import _BatchDecoder

from .conftest import CALL_TIMEOUT


def _unpacked(values: list[float]) -> bytes:
    return b"".join(_key(1, 1) + struct.pack("<d", x) for x in values)


def _split_packed(values: list[float]) -> bytes:
    a, b = values[:4], values[4:]
    return b"".join(_key(1, 2) + _varint(8 * len(c)) + struct.pack(f"<{len(c)}d", *c) for c in (a, b))


def _batch_reply(vector_bytes: bytes, vec: list[float]) -> bytes:
    """A one-item StepBatchResponse whose observation vector is encoded as given."""
    obs = pb.Observation(position=pb.MapPoint(x=1.0, y=2.0, h=3.0), velocity=pb.Vec3(x=0.1), target_tracked=False)
    result = pb.StepResult(reward=-0.5, truncated=True, outcome=pb.OUTCOME_TIMEOUT,
                           info=pb.StepInfo(step=7, outcome=pb.OUTCOME_TIMEOUT, detection_steps=2, seed=3))
    result_bytes = _len_delimited(1, vector_bytes + obs.SerializeToString()) + result.SerializeToString()
    item = _len_delimited(1, b"e1") + _len_delimited(2, result_bytes)
    data = _len_delimited(1, item)
    parsed = pb.StepBatchResponse.FromString(data)  # the reference parser reads it either way
    assert list(parsed.results[0].result.observation.vector) == vec
    return data


@pytest.mark.parametrize("encode", [_unpacked, _split_packed])
def test_batch_decoder_falls_back_for_other_encodings(encode) -> None:
    vec = [0.1 * k for k in range(9)]
    data = _batch_reply(encode(vec), vec)
    dec = _BatchDecoder("vector", 0.3, np.dtype(np.float64), False, ["e1"], "paper", "discrete", "full")
    obs, rewards, terminated, truncated, cols, *_rest, view, k = dec.decode_step(data)
    assert not view and k == 1
    np.testing.assert_array_equal(obs[0], vec)
    assert rewards[0] == -0.5 and truncated[0] and not terminated[0]
    assert cols["step"][0] == 7 and cols["outcome"][0] == "timeout" and cols["detection_steps"][0] == 2
    packed = _batch_reply(_key(1, 2) + _varint(72) + struct.pack("<9d", *vec), vec)
    obs2, *_rest, view2, _k = dec.decode_step(packed)
    assert view2
    assert obs2.tobytes() == obs.tobytes()


def test_views_read_the_servers_replies_like_the_generated_classes(address: str) -> None:
    with ExplorerClient(address, timeout=CALL_TIMEOUT) as client:
        ids = [client.create("D0", seed=i, privileged_info=True)[0].episode_id for i in range(3)]
        raw_batch = client._raw_unary("StepBatch")
        raw_step = client._raw_unary("Step")
        data = raw_batch(ExplorerClient.step_batch_request(ids, np.full((3, 2), 0.5)).SerializeToString(), timeout=CALL_TIMEOUT)
        real, view = pb.StepBatchResponse.FromString(data), StepBatchResponseView.FromString(data)
        for a, b in zip(real.results, view.results):
            ra, rb = a.result, b.result
            assert np.frombuffer(rb.observation.vector, "<f8").tobytes() == np.array(ra.observation.vector).tobytes()
            assert (ra.reward, ra.info.step, ra.info.seed, ra.info.truth.distance) == (
                rb.reward, rb.info.step, rb.info.seed, rb.info.truth.distance)
        data = raw_step(pb.StepRequest(episode_id=ids[0], action=[0.1, 0.2]).SerializeToString(), timeout=CALL_TIMEOUT)
        real1, view1 = pb.StepResponse.FromString(data), StepResponseView.FromString(data)
        assert np.frombuffer(view1.result.observation.vector, "<f8").tobytes() == np.array(real1.result.observation.vector).tobytes()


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


def test_env_rich_view_matches_observe(address: str) -> None:
    with ExplorerEnv("D0", address=address, observation="rich", dtype=np.float64, timeout=CALL_TIMEOUT) as env:
        env.reset(seed=8)
        obs, *_ = env.step(np.array([0.2, 0.1]))
        seen = env.client.observe(env.episode_id).observation
        np.testing.assert_array_equal(obs[:9], seen.vector)


@pytest.mark.parametrize(
    ("chunk", "dtype", "count", "expected"),
    [
        (struct.pack("<2d", 1.5, -0.0), "<f8", 2, [1.5, -0.0]),
        (struct.pack("<2I", 7, 4_000_000_000), "<u4", 2, [7, 4_000_000_000]),
        (struct.pack("<Q", 2**64 - 1), "<u8", 1, [2**64 - 1]),
        (b"\x00\x01\x01", "?", 3, [False, True, True]),
        (b"\x00\x03\x7f", "u1", 3, [0, 3, 127]),
        (struct.pack("<2d", 1.0, 2.0), "<f8", 3, None),  # too short
        (b"\x00\x01", "?", 3, None),
        (b"\x00\x02", "?", 2, None),  # a true bool, but not the one byte servers write
        (b"\x81\x01", "u1", 2, None),  # one two-byte varint (129), not two values
    ],
)
def test_column_from_bytes(chunk: bytes, dtype: str, count: int, expected: list | None) -> None:
    out = column_from_bytes(chunk, dtype, count)
    if expected is None:
        assert out is None
    else:
        assert out is not None and out.tolist() == expected and out.flags.writeable


def _columns_reply(**overrides: bytes) -> bytes:
    """A StepBatchResponse of two rows in columns, with the given fields' encodings replaced."""
    cols = pb.BatchColumns(
        rows=2, observations=[0.25 * k for k in range(18)], target_tracked=[False, True],
        velocities=[0.1] * 6, zeta=[0.0, 0.5], rewards=[-1.0, 2.0], terminated=[False, True],
        truncated=[True, False], outcomes=[pb.OUTCOME_TIMEOUT, pb.OUTCOME_LOCATED], steps=[3, 300],
        detected=[True, False], detection_steps=[0, 9], collided=[False, False],
        reward_terms=[0.0] * 6, seeds=[5, 2**63],
    )
    data = b""
    for field in pb.BatchColumns.DESCRIPTOR.fields:  # in number order, each replaceable
        one = pb.BatchColumns()
        one.MergeFrom(cols)
        for other in pb.BatchColumns.DESCRIPTOR.fields:
            if other.name != field.name:
                one.ClearField(other.name)
        data += overrides.get(field.name, one.SerializeToString())
    return _len_delimited(2, data)


_TERMINATED = pb.BatchColumns.DESCRIPTOR.fields_by_name["terminated"].number
_STEPS = pb.BatchColumns.DESCRIPTOR.fields_by_name["steps"].number


@pytest.mark.parametrize(
    "override",
    [
        {},
        {"terminated": _key(_TERMINATED, 0) + b"\x00" + _key(_TERMINATED, 0) + b"\x01"},  # unpacked bools
        {"terminated": _key(_TERMINATED, 2) + b"\x02" + b"\x00\x02"},  # a bool written as varint 2
        {"steps": b"".join(_key(_STEPS, 2) + b"\x04" + struct.pack("<I", v) for v in (3, 300))},  # two chunks
    ],
)
def test_column_decoder_reads_every_encoding_like_the_generated_classes(override: dict[str, bytes]) -> None:
    data = _columns_reply(**override)
    reference = pb.StepBatchResponse.FromString(data).columns
    assert list(reference.terminated) == [False, True] and list(reference.steps) == [3, 300]
    dec = _BatchDecoder("rich", 0.3, np.dtype(np.float64), False, ["e1", "e2"], "paper", "discrete", "full")
    # The views read the servers' own encoding; any other one falls back to the generated classes.
    in_view = dec._read_columns(StepBatchResponseView.FromString(data).columns, slice(None), True)
    assert (in_view is None) == bool(override)
    obs, rewards, terminated, truncated, cols, reset_rows, *_rest, k = dec.decode_columns(data)
    assert k == 2 and reset_rows == []
    np.testing.assert_array_equal(obs[:, :9], np.reshape(reference.observations, (2, 9)))
    np.testing.assert_array_equal(obs[:, 9], [0.0, 1.0])  # target_tracked
    assert rewards.tolist() == [-1.0, 2.0] and terminated.tolist() == [False, True] and truncated.tolist() == [True, False]
    assert cols["step"].tolist() == [3, 300] and cols["step"].dtype == np.int64
    assert cols["outcome"].tolist() == ["timeout", OUTCOME_LABELS[pb.OUTCOME_LOCATED]] and cols["detection_steps"].tolist() == [0, 9]
    assert cols["seed"].tolist() == [5, 2**63] and cols["detected"].tolist() == [True, False]
    for array in (obs, rewards, terminated, truncated, *cols.values()):
        assert array.flags.writeable
