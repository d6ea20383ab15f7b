"""``ExplorerVectorEnv``: N server-side episodes stepped by one StepBatch call per step.

    envs = gym.make_vec("Explorer-D0-v1", num_envs=64, address="127.0.0.1:50051")
    obs, infos = envs.reset(seed=0)          # sub-env i is seeded with 0 + i
    obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())

Autoreset (``metadata["autoreset_mode"]``, a ``gymnasium.vector.AutoresetMode``) is done by the
server, in the mode of the same name, so no extra round trip is needed:

``AutoresetMode.NEXT_STEP`` (default; Gymnasium's own default)
    Server mode ``AUTO_RESET_NEXT_STEP``. The step that ends a sub-episode returns its final
    observation, reward and ``terminated``/``truncated`` as usual: the final observation *is*
    ``obs[i]`` of that step. On the next ``step`` that sub-env's action is ignored and it is
    reset (without reseeding: its generator continues): ``obs[i]`` is the first observation,
    ``rewards[i] = 0``, ``terminated[i] = truncated[i] = False`` and ``infos`` hold the reset's
    info.
``AutoresetMode.SAME_STEP``
    Server mode ``AUTO_RESET_SAME_STEP``. The step that ends a sub-episode returns the reward,
    ``terminated`` and ``truncated`` of the final transition but ``obs[i]`` is already the
    first observation of the next episode; the final observation and info are in
    ``infos["final_obs"][i]`` (an object array, ``None`` elsewhere) and
    ``infos["final_info"]`` (masked by ``infos["_final_obs"]`` / ``infos["_final_info"]``),
    exactly as Gymnasium's ``SyncVectorEnv`` in this mode.
``AutoresetMode.DISABLED``
    Server mode ``AUTO_RESET_OFF``. Stepping a sub-env whose episode ended raises
    :class:`~explorer_client.errors.FailedPrecondition` (and steps none: StepBatch is all or
    nothing); reset ended sub-envs with ``reset(options={"reset_mask": mask})``.

Beyond ``reset``/``step``/``close``, the env has Gymnasium's ``VectorEnv`` methods ``render``
(a tuple of the sub-envs' server frames with ``render_mode="rgb_array"``), ``call``,
``get_attr`` and ``set_attr`` (over per-sub-env views: ``episode_id``, ``render``, the single
spaces, ``metadata``, ``render_mode``, ``spec``, and any attribute ``set_attr`` stored). Closing,
garbage collection, pickling and ``EnvClosed`` after ``close()`` work as for
:class:`~explorer_client.env.ExplorerEnv`; a pickled vector env comes back with ``num_envs`` new
episodes of the same arguments.

``infos`` follow Gymnasium's vector convention: each key of the single env's info maps to an
array over sub-envs, with a boolean mask under ``"_" + key``.

Replies come in columns (``RESULT_DETAIL_COLUMNS``: one packed array per field, read into
NumPy with one ``numpy.asarray`` of the generated message's field each) from servers that offer
the ``batch_columns_v2`` capability, except with ``privileged_info=True``, whose truth only the
per-item replies carry; the values are the same either way. Requests are StepBatch's packed
form (``episode_ids`` and ``actions``, no message per item) for servers with the
``batch_packed`` capability. Both go on a StreamSteps stream of the env's own
(:mod:`explorer_client._lockstep`).
"""

from __future__ import annotations

import weakref
from typing import Any, Literal, Mapping, Sequence

import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._proto import explorer_pb2 as pb
from .client import ExplorerClient
from .env import (
    Held,
    closed_error,
    connect,
    creation_args,
    portable_spec,
    reconnect_kwargs,
    release,
    render_modes_of,
    warn_recreated,
)
from .errors import EpisodeNotFound, ExplorerError
from .local_server import LocalServer
from .observation import OUTCOME_LABELS, SAMPLING_LABELS, ObservationMode, observation_space
from .types import AutoReset, Level, RuleSet

__all__ = ["ExplorerVectorEnv"]

_SERVER_MODE: dict[AutoresetMode, AutoReset] = {
    AutoresetMode.NEXT_STEP: AutoReset.NEXT_STEP,
    AutoresetMode.SAME_STEP: AutoReset.SAME_STEP,
    AutoresetMode.DISABLED: AutoReset.OFF,
}


InfoLevel = Literal["full", "lean"]
LEAN_KEYS: tuple[str, ...] = ("step", "outcome", "detection_steps")
"""The info keys of ``infos="lean"``: what WR and PMC bookkeeping needs (docs/model.md Sec. 10)."""


_COLUMNS: dict[str, tuple[type[np.generic], int]] = {
    "observations": (np.float64, 9),
    "target_tracked": (np.bool_, 1),
    "velocities": (np.float64, 3),
    "zeta": (np.float64, 1),
    "rewards": (np.float64, 1),
    "terminated": (np.bool_, 1),
    "truncated": (np.bool_, 1),
    "outcomes": (np.intp, 1),
    "steps": (np.int64, 1),
    "detected": (np.bool_, 1),
    "detection_steps": (np.int64, 1),
    "collided": (np.bool_, 1),
    "reward_terms": (np.float64, 3),
    "seeds": (np.uint64, 1),
}
"""BatchColumns' columns: the dtype the env gives each, and its values per row."""
_BASE_COLUMNS = ("observations", "rewards", "terminated", "truncated", "steps", "outcomes", "detection_steps")
_RICH_COLUMNS = ("target_tracked", "velocities", "zeta")
_FULL_COLUMNS = ("detected", "collided", "target_tracked", "reward_terms", "seeds")


class _BatchDecoder:
    """Reads StepBatch replies (columns, or items) and reset replies into an observation array
    and Gymnasium's info columns. This is the hot path of ``step``. A column reply costs one
    ``numpy.asarray`` a column (the generated repeated fields hand NumPy their values in one
    go). Items cost a Python attribute read per field and item (~40 ns each, times the fields,
    times N), which is why ``infos="lean"`` reads three info fields instead of eleven."""

    def __init__(
        self,
        mode: ObservationMode,
        v_max: float,
        dtype: np.dtype[Any],
        privileged: bool,
        episode_ids: Sequence[str],
        rule_set: str,
        collision_sampling: str,
        level: InfoLevel,
    ) -> None:
        self.rich = mode == "rich"
        self.v_max = v_max
        self.dtype = dtype
        self.privileged = privileged and level == "full"
        self.lean = level == "lean"
        self.episode_ids = np.array(episode_ids, dtype=object)
        # Fixed by each episode's resolved parameters at creation: the same on every step.
        self.rule_set = rule_set
        self.collision_sampling = collision_sampling
        # The two constant label columns by row count, copied out each step (np.full of an
        # object array costs ~5 µs, a copy ~0.4 µs).
        self._labels: dict[int, tuple[npt.NDArray[Any], npt.NDArray[Any]]] = {}
        self._outcomes = np.array([OUTCOME_LABELS[k] for k in range(max(OUTCOME_LABELS) + 1)], dtype=object)
        # The BatchColumns columns this decoder reads, each once: (name, dtype, width).
        names = _BASE_COLUMNS + (_RICH_COLUMNS if self.rich else ()) + (() if self.lean else _FULL_COLUMNS)
        self._column_specs = tuple((name, *_COLUMNS[name]) for name in dict.fromkeys(names))

    def _read(self, o: Any, info: Any, acc: "_Acc") -> None:
        acc.vecs.extend(o.vector)
        if self.lean:
            acc.ints.extend((info.step, info.outcome, info.detection_steps))
        else:
            t = o.target_tracked
            terms = info.reward_terms
            acc.ints.extend((info.step, info.outcome, info.detected, info.detection_steps, info.collided, t))
            acc.floats.extend((terms.boundary, terms.tracking, terms.sacrifice))
            acc.seeds.append(info.seed)
        if self.rich:
            t = o.target_tracked
            v = o.velocity
            vm = self.v_max
            acc.extra.extend((1.0 if t else 0.0, v.x / vm, v.y / vm, v.z / vm, o.track.zeta if t else 0.0))
        if self.privileged:
            tr = info.truth
            d = tr.displacement
            angle = tr.behaviour_angle if tr.HasField("behaviour_angle") else np.nan
            acc.truth.extend((d.dx, d.dy, d.dh, tr.distance, angle))

    def _columns(
        self, rows: npt.NDArray[np.intp] | slice, acc: "_Acc", k: int
    ) -> tuple[npt.NDArray[Any], dict[str, npt.NDArray[Any]]]:
        """The observations and info columns of the ``k`` rows ``acc`` holds."""
        if len(acc.vecs) != 9 * k:
            raise ExplorerError(f"the replies hold {len(acc.vecs)} observation values for {k} observations of 9", method="StepBatch")
        obs = np.array(acc.vecs, dtype=self.dtype).reshape(k, 9)
        extra = np.array(acc.extra, dtype=np.float64).reshape(k, 5) if self.rich else None
        if self.lean:
            i3 = np.array(acc.ints, dtype=np.int64).reshape(k, 3)
            return self._assemble(rows, obs, extra, i3[:, 0].copy(), i3[:, 1], i3[:, 2].copy())
        i6 = np.array(acc.ints, dtype=np.int64).reshape(k, 6)
        truth = np.array(acc.truth, dtype=np.float64).reshape(k, 5) if self.privileged else None
        return self._assemble(
            rows, obs, extra, i6[:, 0].copy(), i6[:, 1], i6[:, 3].copy(),
            detected=i6[:, 2].astype(np.bool_),
            collided=i6[:, 4].astype(np.bool_),
            tracked=i6[:, 5].astype(np.bool_),
            terms=np.array(acc.floats, dtype=np.float64).reshape(k, 3),
            seeds=np.array(acc.seeds, dtype=np.uint64),
            truth=truth,
        )

    def _assemble(
        self,
        rows: npt.NDArray[np.intp] | slice,
        obs: npt.NDArray[Any],
        extra: npt.NDArray[np.float64] | None,
        step: npt.NDArray[np.int64],
        outcome: npt.NDArray[np.int64],
        detection_steps: npt.NDArray[np.int64],
        *,
        detected: npt.NDArray[np.bool_] | None = None,
        collided: npt.NDArray[np.bool_] | None = None,
        tracked: npt.NDArray[np.bool_] | None = None,
        terms: npt.NDArray[np.float64] | None = None,
        seeds: npt.NDArray[np.uint64] | None = None,
        truth: npt.NDArray[np.float64] | None = None,
    ) -> tuple[npt.NDArray[Any], dict[str, npt.NDArray[Any]]]:
        """The observation array and Gymnasium's info columns from per-row arrays (the keyword
        ones are needed for full infos only; ``extra``: the rich observation's five extra
        elements; ``truth``: displacement, distance and behaviour angle)."""
        if self.rich:
            assert extra is not None
            obs = np.hstack([obs, extra.astype(self.dtype)])
        if self.lean:
            return obs, {"step": step, "outcome": self._outcomes[outcome], "detection_steps": detection_steps}
        assert detected is not None and collided is not None and tracked is not None
        assert terms is not None and seeds is not None
        k = len(step)
        labels = self._labels.get(k)
        if labels is None:
            labels = self._labels[k] = (
                np.full(k, self.rule_set, dtype=object),
                np.full(k, self.collision_sampling, dtype=object),
            )
        cols: dict[str, npt.NDArray[Any]] = {
            "episode_id": self.episode_ids[rows],
            "step": step,
            "outcome": self._outcomes[outcome],
            "detected": detected,
            "detection_steps": detection_steps,
            "collided": collided,
            "target_tracked": tracked,
            "reward_boundary": terms[:, 0].copy(),
            "reward_tracking": terms[:, 1].copy(),
            "reward_sacrifice": terms[:, 2].copy(),
            "seed": seeds,
            "rule_set": labels[0].copy(),
            "collision_sampling": labels[1].copy(),
        }
        if self.privileged:
            assert truth is not None
            cols["true_displacement"] = truth[:, :3].copy()
            cols["true_distance"] = truth[:, 3].copy()
            cols["behaviour_angle"] = truth[:, 4].copy()
        return obs, cols

    def _read_columns(
        self, c: pb.BatchColumns, rows: npt.NDArray[np.intp] | slice
    ) -> tuple[npt.NDArray[Any], dict[str, npt.NDArray[Any]], npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
        """Observations, info columns, rewards, terminated and truncated of a ``BatchColumns``;
        every array is a new one, the caller's to modify."""
        k = int(c.rows)
        col: dict[str, npt.NDArray[Any]] = {}
        for name, dtype, width in self._column_specs:
            out = np.asarray(getattr(c, name), dtype=dtype)
            if out.shape != (k * width,):
                raise ExplorerError(f"StepBatch column {name} has {out.size} values for {k} rows of {width}", method="StepBatch")
            col[name] = out.reshape(k, width) if width > 1 else out
        extra = None
        if self.rich:
            tracked = col["target_tracked"]
            extra = np.column_stack([tracked.astype(np.float64), col["velocities"] / self.v_max, col["zeta"]])
        full: dict[str, Any] = {}
        if not self.lean:
            full = {
                "detected": col["detected"],
                "collided": col["collided"],
                "tracked": col["target_tracked"],
                "terms": col["reward_terms"],
                "seeds": col["seeds"],
            }
        obs = col["observations"].astype(self.dtype, copy=False)
        obs, cols = self._assemble(rows, obs, extra, col["steps"], col["outcomes"], col["detection_steps"], **full)
        return obs, cols, col["rewards"], col["terminated"], col["truncated"]

    def decode_columns(self, reply: pb.StepBatchResponse) -> tuple[
        npt.NDArray[Any], npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.bool_],
        dict[str, npt.NDArray[Any]], list[int], npt.NDArray[Any], dict[str, npt.NDArray[Any]], int,
    ]:
        """A StepBatch reply in columns (``RESULT_DETAIL_COLUMNS``): observations, rewards,
        terminated, truncated and info columns of every sub-env (after any same-step reset),
        and the rows, final observations and final info columns of the same-step resets, and
        the number of items."""
        obs, cols, rewards, terminated, truncated = self._read_columns(reply.columns, slice(None))
        reset_rows = [int(i) for i in reply.reset_items]
        resets = self._read_columns(reply.resets, np.asarray(reset_rows, dtype=np.intp)) if reset_rows else None
        k = len(rewards)
        if resets is None:
            return obs, rewards, terminated, truncated, cols, [], obs[:0], {}, k
        # Same-step resets: the rows hold the final transitions; the sub-envs go on from the
        # new episodes' first observations and infos.
        rows = np.asarray(reset_rows, dtype=np.intp)
        if rows.size and (rows.min() < 0 or rows.max() >= k):
            raise ExplorerError(f"StepBatch reset_items {reset_rows} out of range for {k} items", method="StepBatch")
        reset_obs, reset_cols = resets[0], resets[1]
        final_obs, final_cols = obs[rows].copy(), {key: value[rows] for key, value in cols.items()}
        obs = obs.copy()
        obs[rows] = reset_obs
        for key, value in reset_cols.items():
            column = cols[key].copy()
            column[rows] = value
            cols[key] = column
        return obs, rewards, terminated, truncated, cols, reset_rows, final_obs, final_cols, k

    def decode_pairs(
        self, rows: Sequence[int], pairs: Sequence[tuple[Any, Any]]
    ) -> tuple[npt.NDArray[Any], dict[str, npt.NDArray[Any]]]:
        """Observations and info columns of the sub-envs ``rows`` from (observation, info)
        messages."""
        acc = _Acc()
        for o, info in pairs:
            self._read(o, info, acc)
        return self._columns(np.asarray(rows, dtype=np.intp), acc, len(pairs))

    def decode_step(self, reply: pb.StepBatchResponse) -> tuple[
        npt.NDArray[Any], npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.bool_],
        dict[str, npt.NDArray[Any]], list[int], list[tuple[Any, Any]], int,
    ]:
        """A StepBatch reply in items: observations, rewards, terminated, truncated and info
        columns of every sub-env; the rows and messages of same-step final transitions, and
        the number of items."""
        acc = _Acc()
        rtt: list[float] = []  # reward, terminated, truncated per item
        final_rows: list[int] = []
        finals: list[tuple[Any, Any]] = []
        read = self._read
        results = reply.results
        # The plain layout with full infos is the common case: read it inline, with the list
        # methods bound once (a method call per item costs as much as several field reads).
        fast = not (self.rich or self.privileged or self.lean)
        vec_extend, ints_extend, floats_extend = acc.vecs.extend, acc.ints.extend, acc.floats.extend
        seeds_append, rtt_extend = acc.seeds.append, rtt.extend
        for i, item in enumerate(results):
            if item.HasField("reset"):
                rr = item.reset
                read(rr.observation, rr.info, acc)
                if item.HasField("result"):  # same-step: the final transition, then the reset
                    r = item.result
                    rtt_extend((r.reward, r.terminated, r.truncated))
                    final_rows.append(i)
                    finals.append((r.observation, r.info))
                else:  # next-step: this item was reset instead of stepped
                    rtt_extend((0.0, False, False))
            elif fast:
                r = item.result
                o = r.observation
                info = r.info
                terms = info.reward_terms
                vec_extend(o.vector)
                ints_extend((info.step, info.outcome, info.detected, info.detection_steps, info.collided, o.target_tracked))
                floats_extend((terms.boundary, terms.tracking, terms.sacrifice))
                seeds_append(info.seed)
                rtt_extend((r.reward, r.terminated, r.truncated))
            else:
                r = item.result
                read(r.observation, r.info, acc)
                rtt_extend((r.reward, r.terminated, r.truncated))
        k = len(results)
        obs, cols = self._columns(slice(None), acc, k)
        r3 = np.array(rtt, dtype=np.float64).reshape(k, 3)
        return obs, r3[:, 0].copy(), r3[:, 1] != 0, r3[:, 2] != 0, cols, final_rows, finals, k


class _Acc:
    """Flat lists that one decoding pass appends to."""

    __slots__ = ("vecs", "ints", "floats", "seeds", "extra", "truth")

    def __init__(self) -> None:
        self.vecs: list[float] = []  # the observation vectors, one after the other
        self.ints: list[int] = []
        self.floats: list[float] = []
        self.seeds: list[int] = []
        self.extra: list[float] = []
        self.truth: list[float] = []


def _masked(cols: dict[str, npt.NDArray[Any]], mask: npt.NDArray[np.bool_]) -> dict[str, Any]:
    """Gymnasium's vector info layout: every key with its ``"_" + key`` mask."""
    out: dict[str, Any] = {}
    for key, value in cols.items():
        out[key] = value
        out["_" + key] = mask.copy()
    return out


def _scatter(cols: dict[str, npt.NDArray[Any]], rows: list[int], n: int) -> dict[str, npt.NDArray[Any]]:
    """Columns of ``len(rows)`` entries spread into arrays of ``n`` (zeros/None elsewhere)."""
    out: dict[str, npt.NDArray[Any]] = {}
    for key, value in cols.items():
        full = np.full((n, *value.shape[1:]), None, dtype=object) if value.dtype == object else np.zeros((n, *value.shape[1:]), dtype=value.dtype)
        full[rows] = value
        out[key] = full
    return out


class ExplorerVectorEnv(VectorEnv[npt.NDArray[np.floating[Any]], npt.NDArray[np.floating[Any]], npt.NDArray[Any]]):
    """N Explorer episodes on one server, stepped together by StepBatch.

    Args:
        num_envs: number of sub-envs (at most the server's ``max_batch`` and ``max_episodes``).
        level, rule_set, overrides, custom_timing, privileged_info, observation, dtype: as
            :class:`~explorer_client.env.ExplorerEnv`, the same for every sub-env.
        autoreset_mode: see the module's documentation (a ``gymnasium.vector.AutoresetMode``
            or its value ``"NextStep"``, ``"SameStep"``, ``"Disabled"``).
        render_mode: ``None``, or ``"rgb_array"`` where the server renders (``render()`` then
            returns one frame per sub-env).
        max_episode_steps: what ``gym.make_vec`` passes from the id's spec; the server's step
            limit truncates, so it must equal the episodes' step limit (``None``: unchecked).
        address, client, **client_kwargs: as :class:`~explorer_client.env.ExplorerEnv`.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"]}

    def __init__(
        self,
        num_envs: int,
        level: Level | str | int = "D0",
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        address: str | None = None,
        client: ExplorerClient | None = None,
        rule_set: RuleSet | str | int | None = None,
        overrides: Mapping[str, Any] | None = None,
        custom_timing: tuple[float, int] | None = None,
        privileged_info: bool = False,
        observation: ObservationMode = "vector",
        dtype: type[np.floating[Any]] = np.float32,
        infos: InfoLevel = "full",
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        **client_kwargs: Any,
    ) -> None:
        self.closed = True  # until the episodes exist: close() then has nothing to do twice
        if infos not in ("full", "lean"):
            raise ValueError(f"infos must be 'full' or 'lean', got {infos!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be ≥ 1, got {num_envs}")
        mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        self.num_envs = num_envs
        self.autoreset_mode = mode
        self._server_mode = _SERVER_MODE[mode]
        self._init_kwargs: dict[str, Any] = {
            "num_envs": num_envs, "level": level, "autoreset_mode": mode, "rule_set": rule_set,
            "overrides": overrides, "custom_timing": custom_timing, "privileged_info": privileged_info,
            "observation": observation, "dtype": dtype, "infos": infos, "render_mode": render_mode,
            "max_episode_steps": max_episode_steps, **reconnect_kwargs(address, client, client_kwargs),
        }
        self._client, self._owns_client, server = connect(address, client, client_kwargs)
        self._held = Held(self._client, self._owns_client, server)
        self._finalizer = weakref.finalize(self, release, self._held)
        self.episode_ids: list[str] = self._held.episode_ids
        self._sub_attrs: list[dict[str, Any]] = [{} for _ in range(num_envs)]
        self.closed = False
        try:
            modes = render_modes_of(self._client)
            if render_mode is not None and render_mode not in modes:
                raise ValueError(
                    f"render_mode={render_mode!r} is not available: this server offers "
                    f"{modes or 'no rendering'} (its capabilities lack 'render')"
                )
            self.render_mode = render_mode
            self.metadata = {"autoreset_mode": mode, "render_modes": modes}
            server_info = self._client.server_info()
            limits = server_info.limits
            capabilities = set(server_info.capabilities)
            if limits.max_batch and num_envs > limits.max_batch:
                raise ValueError(f"num_envs={num_envs} exceeds the server's max_batch={limits.max_batch}")
            description = None
            self._create_args = creation_args(level, rule_set, overrides, custom_timing, privileged_info)
            for _ in range(num_envs):
                description, _first = self._client.create(**self._create_args)
                self.episode_ids.append(description.episode_id)
            assert description is not None
            self.description = description
            step_limit = int(description.parameters["step_limit"])
            if max_episode_steps is not None and max_episode_steps not in (-1, step_limit):
                raise ValueError(
                    f"max_episode_steps={max_episode_steps}, but the server truncates these episodes at "
                    f"step {step_limit}: change the step limit with custom_timing or overrides instead"
                )
            self._v_max = float(description.parameters["v_max"])
            self._mode: ObservationMode = observation
            self._dtype = np.dtype(dtype)
            self.single_observation_space = observation_space(description.observation_spec, observation, dtype)
            aspec = description.action_spec
            self.single_action_space = spaces.Box(
                low=aspec.minimum.astype(dtype), high=aspec.maximum.astype(dtype), shape=aspec.shape, dtype=dtype
            )
            self.observation_space = batch_space(self.single_observation_space, num_envs)
            self.action_space = batch_space(self.single_action_space, num_envs)
        except BaseException:
            self.close()
            raise
        self._codec_args = (
            observation, self._v_max, self._dtype, privileged_info,
            description.rule_set.label, SAMPLING_LABELS[int(description.parameters["collision_sampling"])],
            infos,
        )
        # Columns unless the infos need the truth (which columns do not carry) or the server
        # predates them.
        self._use_columns = not privileged_info and "batch_columns_v2" in capabilities
        self._packed = "batch_packed" in capabilities
        self._make_codec()
        self._step_batch_stream = self._client._lockstep("StepBatch")
        self._held.streams.append(self._step_batch_stream)
        self._obs = np.zeros((num_envs, *self.single_observation_space.shape), dtype=self._dtype)

    def _make_codec(self) -> None:
        """The request (whose actions each step sets) and the reply decoder for the current
        episode ids."""
        observation, v_max, dtype, privileged, rule_set, sampling, infos = self._codec_args
        self._decoder = _BatchDecoder(observation, v_max, dtype, privileged, self.episode_ids, rule_set, sampling, infos)
        detail = pb.RESULT_DETAIL_COLUMNS if self._use_columns else pb.RESULT_DETAIL_FULL
        self._request = pb.StepBatchRequest(auto_reset=pb.AutoReset.Name(int(self._server_mode)), detail=detail)
        if self._packed:
            self._request.episode_ids.extend(self.episode_ids)
        else:
            for eid in self.episode_ids:
                self._request.items.add(episode_id=eid)

    @property
    def client(self) -> ExplorerClient:
        return self._client

    def _reset_replies(self, indices: list[int], seeds: list[int | None]) -> list[Any]:
        """The Reset replies of the sub-envs ``indices``, pipelined over one stream. Sub-envs
        whose episode the server no longer has (evicted after its ``--idle-timeout``, or a
        restarted server) get a new episode with the same arguments, with a warning."""
        replies: list[Any] = []
        gone: list[int] = []  # positions in `indices` whose episode is gone
        with self._client.stream(timeout=self._client.timeout) as stream:
            for i in indices:
                stream.send_reset(self.episode_ids[i], seeds[i])
            for k in range(len(indices)):
                try:  # an error reply consumes only its own message: the rest still come
                    replies.append(stream.recv_message().reset.reset)
                except EpisodeNotFound:
                    replies.append(None)
                    gone.append(k)
        old, new = [], []
        for k in gone:
            i = indices[k]
            reply = self._client._replace_episode(self.episode_ids[i], seeds[i], self._create_args)
            old.append(self.episode_ids[i])
            self.episode_ids[i] = reply.episode.episode_id
            new.append(self.episode_ids[i])
            replies[k] = reply.reset
        if new:
            self._make_codec()
            warn_recreated(old, new)
        return replies

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[npt.NDArray[np.floating[Any]], dict[str, Any]]:
        """Reset every sub-env (or those in ``options["reset_mask"]``).

        ``seed``: an int seeds sub-env i with ``seed + i``; a list gives one seed (or ``None``)
        per sub-env; ``None`` continues every generator's stream.
        """
        if self.closed:
            raise closed_error("reset")
        super().reset(seed=seed if isinstance(seed, int) or seed is None else None)
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed list has length {len(seeds)}; num_envs={n}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; only 'reset_mask' is defined")
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},)")
        indices = [i for i in range(n) if mask[i]]
        # Pipelined over one stream: N resets cost about one round trip.
        replies = self._reset_replies(indices, seeds)
        obs, cols = self._decoder.decode_pairs(indices, [(r.observation, r.info) for r in replies])
        self._obs[indices] = obs
        infos = _masked(_scatter(cols, indices, n), mask) if len(indices) < n else _masked(cols, mask)
        return self._obs.copy(), infos

    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[
        npt.NDArray[np.floating[Any]], npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.bool_], dict[str, Any]
    ]:
        """Step every sub-env with its row of ``actions`` (shape ``(num_envs, 2)``)."""
        if self.closed:
            raise closed_error("step")
        acts = np.asarray(actions, dtype=np.float64)
        n = self.num_envs
        if acts.shape != (n, 2):
            raise ValueError(f"actions must have shape ({n}, 2), got {acts.shape}")
        request = self._request
        if self._packed:
            request.actions[:] = acts.reshape(-1).tolist()
        else:
            for item, action in zip(request.items, acts.tolist()):
                item.action[:] = action
        reply = self._client._call("StepBatch", self._step_batch_stream, request, self._client.timeout)
        if self._use_columns:
            obs, rewards, terminated, truncated, cols, final_rows, final_obs_rows, final_cols, k = self._decoder.decode_columns(reply)
        else:
            obs, rewards, terminated, truncated, cols, final_rows, finals, k = self._decoder.decode_step(reply)
            if final_rows:
                final_obs_rows, final_cols = self._decoder.decode_pairs(final_rows, finals)
        if k != n:
            raise ExplorerError(f"StepBatch answered {k} items for {n}", method="StepBatch")
        self._obs = obs
        infos = _masked(cols, np.ones(n, dtype=np.bool_))
        if final_rows:
            ended = np.zeros(n, dtype=np.bool_)
            ended[final_rows] = True
            final_obs = np.full(n, None, dtype=object)
            for row, value in zip(final_rows, final_obs_rows):
                final_obs[row] = value
            infos["final_obs"] = final_obs
            infos["_final_obs"] = ended
            infos["final_info"] = _masked(_scatter(final_cols, final_rows, n), ended)
            infos["_final_info"] = ended.copy()
        return obs.copy(), rewards, terminated, truncated, infos

    @property
    def _server(self) -> LocalServer | None:
        return self._held.server

    def render(self) -> tuple[npt.NDArray[np.uint8], ...] | None:
        """The server's RGB frame of each sub-env (a tuple, as ``SyncVectorEnv.render``) when
        ``render_mode == "rgb_array"``; ``None`` otherwise."""
        if self.closed:
            raise closed_error("render")
        if self.render_mode is None:
            return None
        return tuple(self._client.render_frame(eid) for eid in self.episode_ids)

    def _sub_env(self, i: int) -> "_SubEnv":
        return _SubEnv(self, i)

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Attribute ``name`` of each sub-env (see :class:`_SubEnv` for what a sub-env has)."""
        return tuple(getattr(self._sub_env(i), name) for i in range(self.num_envs))

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call method ``name`` of each sub-env with ``args``/``kwargs``, or read it where it
        is not callable (Gymnasium's ``SyncVectorEnv.call``)."""
        out = []
        for i in range(self.num_envs):
            value = getattr(self._sub_env(i), name)
            out.append(value(*args, **kwargs) if callable(value) else value)
        return tuple(out)

    def set_attr(self, name: str, values: list[Any] | tuple[Any, ...] | Any) -> None:
        """Set attribute ``name`` of each sub-env: ``values`` one per sub-env (a list or tuple
        of ``num_envs``) or one value for all. The attributes are the client's (stored per
        sub-env, read back by ``get_attr``); the built-in ones (``episode_id``, spaces, ...)
        cannot be set."""
        if not isinstance(values, (list, tuple)):
            values = [values for _ in range(self.num_envs)]
        if len(values) != self.num_envs:
            raise ValueError(f"values has length {len(values)}; num_envs={self.num_envs}")
        if name in _SubEnv.BUILT_IN:
            raise AttributeError(f"sub-env attribute {name!r} is the server's and cannot be set")
        for attrs, value in zip(self._sub_attrs, values):
            attrs[name] = value

    def __getstate__(self) -> dict[str, Any]:
        return {"init": dict(self._init_kwargs), "spec": portable_spec(self.spec), "sub_attrs": self._sub_attrs}

    def __setstate__(self, state: dict[str, Any]) -> None:
        kwargs = dict(state["init"])
        num_envs = kwargs.pop("num_envs")
        type(self).__init__(self, num_envs, **kwargs)
        self.spec = state.get("spec")
        self._sub_attrs = [dict(a) for a in state.get("sub_attrs", self._sub_attrs)]

    def close_extras(self, **kwargs: Any) -> None:
        """Close the sub-episodes, then the client and local server this env owns."""
        finalizer = getattr(self, "_finalizer", None)
        if finalizer is not None:
            finalizer()  # release() once, detached from garbage collection


class _SubEnv:
    """Sub-env ``i`` of an :class:`ExplorerVectorEnv`, as ``get_attr``/``call`` see it."""

    BUILT_IN = frozenset(
        {"episode_id", "render", "observation_space", "action_space", "metadata", "render_mode", "spec", "description", "client"}
    )

    def __init__(self, vec: ExplorerVectorEnv, i: int) -> None:
        self._vec = vec
        self._i = i

    @property
    def episode_id(self) -> str:
        return self._vec.episode_ids[self._i]

    @property
    def observation_space(self) -> spaces.Space[Any]:
        return self._vec.single_observation_space

    @property
    def action_space(self) -> spaces.Space[Any]:
        return self._vec.single_action_space

    @property
    def metadata(self) -> dict[str, Any]:
        return self._vec.metadata

    @property
    def render_mode(self) -> str | None:
        return self._vec.render_mode

    @property
    def spec(self) -> Any:
        return self._vec.spec

    @property
    def description(self) -> Any:
        return self._vec.description

    @property
    def client(self) -> ExplorerClient:
        return self._vec.client

    def render(self) -> npt.NDArray[np.uint8] | None:
        if self._vec.render_mode is None:
            return None
        return self._vec.client.render_frame(self.episode_id)

    def __getattr__(self, name: str) -> Any:
        attrs = self._vec._sub_attrs[self._i]
        if name in attrs:
            return attrs[name]
        raise AttributeError(f"sub-env {self._i} of ExplorerVectorEnv has no attribute {name!r}")
