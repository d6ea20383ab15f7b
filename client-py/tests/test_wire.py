"""The hand-encoded hot-path requests equal the protobuf library's serialization."""

from __future__ import annotations

import numpy as np
import pytest

from explorer_client._proto import explorer_pb2 as pb
from explorer_client._wire import StepBatchEncoder, StepEncoder


@pytest.mark.parametrize("episode_id", ["e-1", "", "x" * 200, "épisode-ü"])
def test_step_request_bytes(episode_id: str) -> None:
    enc = StepEncoder(episode_id)
    for a0, a1 in [(0.0, 0.0), (-0.0, 1.0), (0.123456789, -0.987654321), (float("nan"), float("inf")), (5.0, -3e300)]:
        expected = pb.StepRequest(episode_id=episode_id, action=[a0, a1]).SerializeToString()
        assert enc.encode(a0, a1) == expected


@pytest.mark.parametrize("detail", [pb.RESULT_DETAIL_FULL, pb.RESULT_DETAIL_VECTOR, pb.RESULT_DETAIL_COLUMNS])
@pytest.mark.parametrize("auto_reset", [pb.AUTO_RESET_OFF, pb.AUTO_RESET_SAME_STEP, pb.AUTO_RESET_NEXT_STEP])
@pytest.mark.parametrize("n", [1, 3, 64, 300])
@pytest.mark.parametrize("packed", [False, True])
def test_step_batch_request_bytes(auto_reset: int, n: int, detail: int, packed: bool) -> None:
    rng = np.random.default_rng(n)
    ids = [f"episode-{i}" * (1 + i % 3) for i in range(n)]  # uneven lengths
    enc = StepBatchEncoder(ids, auto_reset, detail, packed=packed)
    for _ in range(3):
        acts = rng.uniform(-2, 2, size=(n, 2))
        if packed:
            message = pb.StepBatchRequest(episode_ids=ids, actions=acts.reshape(-1).tolist(), auto_reset=auto_reset, detail=detail)
        else:
            items = [pb.StepBatchItem(episode_id=e, action=a) for e, a in zip(ids, acts.tolist())]
            message = pb.StepBatchRequest(items=items, auto_reset=auto_reset, detail=detail)
        assert enc.encode(acts) == message.SerializeToString()
        parsed = pb.StepBatchRequest.FromString(enc.encode(acts.astype(np.float32)))
        got = np.array(parsed.actions).reshape(n, 2) if packed else np.array([list(i.action) for i in parsed.items])
        np.testing.assert_array_equal(got, acts.astype(np.float32))
