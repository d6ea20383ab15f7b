"""``ExplorerEnv``: one server-side Explorer episode as a ``gymnasium.Env``.

    import gymnasium as gym
    import explorer_client  # registers Explorer-D0-v1 … Explorer-D3-v1

    env = gym.make("Explorer-D0-v1", address="127.0.0.1:50051")
    obs, info = env.reset(seed=7)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The server owns the episode and its random generator: ``reset(seed=s)`` reseeds it (same seed
and same actions ⇒ bit-identical trajectory), ``reset()`` continues its stream. ``terminated``
means ``destroyed`` or ``located``, ``truncated`` means ``timeout`` (the server's step limit:
no ``TimeLimit`` wrapper is needed, and the registered ids add none).

The registered ids set ``spec.max_episode_steps`` to the level's step limit (D0 400, D1 800,
D2 2000, D3 4000), so ``gym.make`` adds Gymnasium's ``TimeLimit`` at the limit the server
truncates at anyway; with ``custom_timing`` or a ``step_limit`` override, pass
``max_episode_steps=`` to ``gym.make`` as well (or ``-1`` for no ``TimeLimit``).

Rendering: the class's ``metadata["render_modes"]`` is ``["rgb_array"]`` (what ``gym.make``
checks); an instance's is ``["rgb_array"]`` only when the server lists ``"render"`` among its
capabilities (and the client's stubs have the Render RPC); otherwise it is empty and
``render_mode="rgb_array"`` is refused. ``render()`` returns the server's frame (the paper's
Fig. 1 view) through :meth:`ExplorerClient.render_frame`, decoded from PNG by the standard
library (or Pillow where it is installed: faster); no extra is needed. Frames are never drawn
on the client.

Lifetime: :meth:`ExplorerEnv.close` closes the server episode (and the client and local server
the env owns). An env that is never closed does the same when it is garbage-collected, or at
the latest at interpreter exit (``weakref.finalize``), so episodes do not stay on the server
until its idle timeout. After ``close()``, ``reset``/``step``/``render`` raise
:class:`~explorer_client.errors.EnvClosed`.

Pickling and ``copy.deepcopy``: an env pickles as its creation arguments and connection
settings (address, token, TLS options, timeouts; a shared ``client=`` is replaced by a new
connection to the same address). Unpickling connects again and creates a *new* episode with
the same creation arguments (``address="local"`` starts a new local server). Carried: level,
rule set, overrides, custom timing, privileged info, observation mode, dtype, creation seed,
``render_mode`` and ``spec``. Not carried: the episode's progress and its generator state (the
copy starts at a fresh episode: call ``reset``), nor ``np_random``. To fork an episode's exact
state, use :meth:`ExplorerClient.snapshot` / :meth:`ExplorerClient.restore`.
"""

from __future__ import annotations

import dataclasses
import warnings
import weakref
from typing import Any, Mapping, Sequence, SupportsFloat

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from ._proto import explorer_pb2 as pb
from .client import ExplorerClient, _reset_request
from .errors import EnvClosed, EpisodeNotFound, ExplorerError
from .local_server import LocalServer
from .observation import ObservationMode, info_dict, observation_array, observation_space
from .types import Level, RuleSet

__all__ = ["ExplorerEnv", "render_modes_of"]

RENDER_CAPABILITY = "render"
"""The GetServerInfo capability that says the server renders frames."""


def render_modes_of(client: ExplorerClient) -> list[str]:
    """``["rgb_array"]`` when the server can render and this client's stubs can ask it to."""
    can_ask = "Render" in pb.DESCRIPTOR.services_by_name["Explorer"].methods_by_name
    return ["rgb_array"] if can_ask and RENDER_CAPABILITY in client.server_info().capabilities else []


def creation_args(
    level: Level | str | int,
    rule_set: RuleSet | str | int | None,
    overrides: Mapping[str, Any] | None,
    custom_timing: tuple[float, int] | None,
    privileged_info: bool,
) -> dict[str, Any]:
    """The :meth:`ExplorerClient.create` arguments (all but ``seed``) of an env's episodes,
    kept to create them again (see :func:`warn_recreated`)."""
    return {
        "level": None if custom_timing is not None else level,
        "rule_set": rule_set,
        "overrides": overrides,
        "custom_timing": custom_timing,
        "privileged_info": privileged_info,
    }


def warn_recreated(old: Sequence[str | None], new: Sequence[str]) -> None:
    """A ``RuntimeWarning`` that ``reset`` replaced episodes the server no longer had."""
    pairs = ", ".join(f"{o} -> {n}" for o, n in zip(old, new))
    warnings.warn(
        f"reset: the server no longer had {len(new)} episode(s) of this env (evicted after its "
        f"--idle-timeout, or the server restarted); created new ones with the same arguments: {pairs}",
        RuntimeWarning,
        stacklevel=3,
    )


def connect(
    address: str | None, client: ExplorerClient | None, client_kwargs: Mapping[str, Any]
) -> tuple[ExplorerClient, bool, LocalServer | None]:
    """The client to use, whether the caller owns it, and a local server it started.

    ``address="local"`` starts a :class:`LocalServer` that lives as long as the environment.
    """
    if client is not None:
        if address is not None or client_kwargs:
            raise ValueError("give either client or address/connection options, not both")
        return client, False, None
    server = None
    if address == "local":
        server = LocalServer().start()
        address = server.address
    try:
        return ExplorerClient(address, **client_kwargs), True, server
    except BaseException:
        if server is not None:
            server.stop()
        raise


class Held:
    """What an environment holds: its client (and whether it owns it), a local server it
    started, its episode ids on the server and its streams. :func:`release` frees them; an env's
    ``weakref.finalize`` holds this object, never the env, so the env can be collected."""

    __slots__ = ("client", "owns_client", "server", "episode_ids", "streams")

    def __init__(self, client: ExplorerClient, owns_client: bool, server: LocalServer | None) -> None:
        self.client = client
        self.owns_client = owns_client
        self.server = server
        self.episode_ids: list[str] = []
        self.streams: list[Any] = []


def release(held: Held) -> None:
    """Close the streams, the episodes (or the owned client, which closes them), then the local
    server. Runs once per env: from ``close()``, garbage collection, or interpreter exit."""
    for stream in held.streams:
        try:
            stream.close()
        except Exception:
            pass
    held.streams.clear()
    client = held.client
    if client is not None and not client.closed:
        if held.owns_client:
            client.close()  # closes the episodes it owns, the env's included
        else:
            for eid in held.episode_ids:
                try:
                    client.close_episode(eid, timeout=5.0)
                except ExplorerError:
                    pass  # already gone (evicted, server stopped): nothing to release
    held.episode_ids.clear()
    if held.server is not None:
        held.server.stop()
        held.server = None


def reconnect_kwargs(address: str | None, client: ExplorerClient | None, client_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The connection arguments a pickled env is made again with."""
    if client is not None:
        return {"address": client.address, **getattr(client, "_connect_kwargs", {})}
    return {"address": address, **client_kwargs}


def portable_spec(spec: EnvSpec | None) -> EnvSpec | None:
    """``spec`` without a live ``client`` in its kwargs (one cannot be copied or pickled): it is
    replaced by the client's address and connection settings, so that ``spec.make()``,
    ``copy.deepcopy`` and pickling make a connection of their own to the same server."""
    if spec is None or "client" not in spec.kwargs:
        return spec
    kwargs = dict(spec.kwargs)
    client = kwargs.pop("client")
    if client is not None:
        kwargs.update(reconnect_kwargs(None, client, {}))
    return dataclasses.replace(spec, kwargs=kwargs)


def closed_error(what: str) -> EnvClosed:
    return EnvClosed(f"{what}: this environment was closed; make a new one (closing released its server episode)", method=what)


class ExplorerEnv(gym.Env[npt.NDArray[Any], npt.NDArray[Any]]):
    """One Explorer episode on a server.

    Args:
        level: ``"D0"`` … ``"D3"`` (the registered ids set it).
        address: the server's ``host:port`` (default ``$EXPLORER_ADDRESS`` or
            ``127.0.0.1:50051``), or ``"local"`` to start a :class:`LocalServer` for this env.
        client: an existing :class:`ExplorerClient` to share (not closed by :meth:`close`).
        rule_set: ``"paper"`` (default) or ``"physical"``.
        overrides: parameter overrides by the proto's names, e.g. ``{"located_after": 50}``.
        custom_timing: ``(tau, step_limit)`` instead of ``level``.
        privileged_info: put the true displacement, distance and behaviour angle in ``info``.
        observation: ``"vector"`` (Eq. 20, ``Box(9)``) or ``"rich"`` (``Box(14)``: plus
            ``target_tracked``, own velocity / V_max and ζ; see :mod:`explorer_client.observation`).
        dtype: dtype of observations and actions (float32, as most RL libraries expect).
        seed: seed of the episode's creation (``reset(seed=...)`` reseeds anyway).
        render_mode: ``None``, or ``"rgb_array"`` where the server renders.
        timeout, token, tls, ...: passed to :class:`ExplorerClient` when ``client`` is not given.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        level: Level | str | int = "D0",
        *,
        address: str | None = None,
        client: ExplorerClient | None = None,
        rule_set: RuleSet | str | int | None = None,
        overrides: Mapping[str, Any] | None = None,
        custom_timing: tuple[float, int] | None = None,
        privileged_info: bool = False,
        observation: ObservationMode = "vector",
        dtype: type[np.floating[Any]] = np.float32,
        seed: int | None = None,
        render_mode: str | None = None,
        **client_kwargs: Any,
    ) -> None:
        super().__init__()
        self._spec: EnvSpec | None = None
        self._closed = False
        self._init_kwargs: dict[str, Any] = {
            "level": level, "rule_set": rule_set, "overrides": overrides, "custom_timing": custom_timing,
            "privileged_info": privileged_info, "observation": observation, "dtype": dtype, "seed": seed,
            "render_mode": render_mode, **reconnect_kwargs(address, client, client_kwargs),
        }
        self._client, self._owns_client, server = connect(address, client, client_kwargs)
        self._held = Held(self._client, self._owns_client, server)
        self._finalizer = weakref.finalize(self, release, self._held)
        try:
            modes = render_modes_of(self._client)
            self.metadata = {**type(self).metadata, "render_modes": modes}
            if render_mode is not None and render_mode not in modes:
                raise ValueError(
                    f"render_mode={render_mode!r} is not available: this server offers "
                    f"{modes or 'no rendering'} (its capabilities lack 'render')"
                )
            self.render_mode = render_mode
            self._mode: ObservationMode = observation
            self._dtype = np.dtype(dtype)
            self._create_args = creation_args(level, rule_set, overrides, custom_timing, privileged_info)
            description, first = self._client.create(seed=seed, **self._create_args)
            self.episode_id = description.episode_id
            self.description = description
            self.metadata["render_fps"] = 1.0 / float(description.parameters["tau"])
            self._v_max = float(description.parameters["v_max"])
            self.observation_space = observation_space(description.observation_spec, observation, dtype)
            aspec = description.action_spec
            self.action_space = spaces.Box(
                low=aspec.minimum.astype(dtype), high=aspec.maximum.astype(dtype), shape=aspec.shape, dtype=dtype
            )
        except BaseException:
            self.close()
            raise
        self._step_stream = self._client._lockstep("Step")
        self._held.streams.append(self._step_stream)

    @property
    def episode_id(self) -> str | None:
        """The server's id of the current episode; ``None`` once closed."""
        ids = self._held.episode_ids
        return ids[0] if ids else None

    @episode_id.setter
    def episode_id(self, value: str | None) -> None:
        self._held.episode_ids[:] = [] if value is None else [value]

    @property
    def _server(self) -> LocalServer | None:
        return self._held.server

    @property
    def client(self) -> ExplorerClient:
        return self._client

    @property
    def spec(self) -> EnvSpec | None:
        """The ``EnvSpec`` ``gym.make`` gave this env; a shared ``client=`` in its kwargs is
        replaced by that client's address and connection settings (see :func:`portable_spec`)."""
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        self._spec = portable_spec(value)

    def __getstate__(self) -> dict[str, Any]:
        return {"init": dict(self._init_kwargs), "spec": self.spec}

    def __setstate__(self, state: dict[str, Any]) -> None:
        kwargs = dict(state["init"])
        level = kwargs.pop("level")
        type(self).__init__(self, level, **kwargs)
        self.spec = state.get("spec")

    def _observation(self, msg: Any) -> npt.NDArray[np.floating[Any]]:
        return observation_array(msg, self._mode, self._v_max, self._dtype)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[npt.NDArray[np.floating[Any]], dict[str, Any]]:
        """Start a new episode; with ``seed`` the server's generator is reseeded.

        ``options`` is accepted for API compatibility; no option is defined yet, and an unknown
        one is an error rather than silently ignored.
        """
        if self._closed:
            raise closed_error("reset")
        if isinstance(seed, np.integer):
            seed = int(seed)  # e.g. an info["seed"] (a numpy.uint64) given back
        super().reset(seed=seed)
        if options:
            raise ValueError(f"ExplorerEnv.reset has no options; got {sorted(options)}")
        assert self.episode_id is not None
        req = _reset_request(self.episode_id, seed)
        try:
            r = self._client._call("Reset", self._client._stub.Reset, req, self._client.timeout).reset
        except EpisodeNotFound:
            r = self._recreate(seed)
        return self._observation(r.observation), info_dict(self.episode_id, r.observation, r.info)

    def _recreate(self, seed: int | None) -> Any:
        """A new episode with this env's creation arguments, in place of one the server no
        longer has (evicted after ``--idle-timeout``, or a restarted server); its first
        observation and info as a reset reply's ``reset`` message."""
        old = self.episode_id
        reply = self._client._replace_episode(old, seed, self._create_args)
        self.episode_id = reply.episode.episode_id
        warn_recreated([old], [self.episode_id])
        return reply.reset

    def step(
        self, action: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.floating[Any]], SupportsFloat, bool, bool, dict[str, Any]]:
        """One operating cycle. Stepping an ended episode raises
        :class:`~explorer_client.errors.FailedPrecondition` until :meth:`reset`."""
        if self._closed:
            raise closed_error("step")
        # The server checks the action (two finite values) and refuses it in its own words.
        request = pb.StepRequest(episode_id=self.episode_id, action=np.asarray(action, dtype=np.float64).reshape(-1).tolist())
        r = self._client._call("Step", self._step_stream, request, self._client.timeout).result
        assert self.episode_id is not None
        return (
            self._observation(r.observation),
            r.reward,
            r.terminated,
            r.truncated,
            info_dict(self.episode_id, r.observation, r.info),
        )

    def render(self) -> npt.NDArray[np.uint8] | None:
        """The server's RGB frame when ``render_mode == "rgb_array"``; ``None`` otherwise."""
        if self._closed:
            raise closed_error("render")
        if self.render_mode is None:
            return None
        assert self.episode_id is not None
        return self._client.render_frame(self.episode_id)

    def close(self) -> None:
        """Close the episode on the server, then the client and local server this env owns
        (idempotent; later ``reset``/``step``/``render`` raise ``EnvClosed``)."""
        self._closed = True
        finalizer = getattr(self, "_finalizer", None)
        if finalizer is not None:
            finalizer()  # runs release() once, and detaches it from garbage collection
        super().close()
