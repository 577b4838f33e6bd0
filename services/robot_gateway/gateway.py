"""The robot gateway: one robot's observations in over zenoh, the served model's action chunks out.

Threads (``docs/gateway.md`` describes the timing):

* zenoh's receive thread runs :meth:`Gateway._on_sample`: decode, admit (or count the refusal),
  and keep the newest T_o observations taken, never a queue of stale ones;
* the worker feeds them to the predictor in order and, when the robot asked for a chunk, predicts
  one for the newest observation and publishes it (T_a actions; for an ACT model with temporal
  ensembling, the averages from that observation's step on); it swaps in a newly loaded model
  between chunks;
* the watchdog publishes a safe stop when observations stop coming or a prediction overruns
  its deadline (whose chunk, when it comes, is dropped);
* the alias poller (``NAME@ALIAS`` models) loads a version the alias moved to, in the background;
  while the registry does not answer, the loaded version keeps serving and status says so.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from doorpass.errors import DoorpassError
from doorpass.runtime.ensemble import TemporalEnsemble
from doorpass.services.robot_gateway.intake import ModelInputs, ObservationGate
from doorpass.services.robot_gateway.models import LoadedModel, ModelError, ModelSource, RegistryUnreachable
from doorpass.services.robot_gateway.status import GatewayStats
from doorpass.services.robot_gateway.watchdog import OVERDUE, SILENCE, Watchdog
from doorpass.wire import (
    ActionChunk,
    Answered,
    Observation,
    RobotKeys,
    SessionConfig,
    WireError,
    declare_control_publisher,
    decode_observation,
    encode_chunk,
    encode_status,
    hold_action,
    open_session,
)
from doorpass.wire.bounds import ACTION_BOUNDS

LIVELINESS_TIMEOUT_S = 1.0
"""How long the gateway listens for another gateway's token before it serves."""


class GatewayError(DoorpassError):
    """The gateway cannot serve: the robot is served already, or the session or model fails."""


@dataclass(frozen=True)
class GatewayConfig:
    """One gateway: the robot it serves, its zenoh session, its watchdog and alias polling.

    ``watchdog_ms``: silence (no observation, no chunk) after which a safe stop goes out; also the
    freshness window of observations. ``prediction_timeout_ms``: how long one prediction may run
    before a safe stop goes out. ``poll_alias_s``: seconds between looks at the alias.
    """

    robot_id: str
    session: SessionConfig
    watchdog_ms: int = 500
    prediction_timeout_ms: int = 2000
    poll_alias_s: float = 10.0


@dataclass
class _Taken:
    observation: Observation
    arrival_s: float
    """``time.perf_counter()`` when it arrived."""


class Gateway:
    """Serves ``source``'s model to robot ``config.robot_id``; :meth:`open`, :meth:`serve`, :meth:`close`."""

    def __init__(self, config: GatewayConfig, source: ModelSource) -> None:
        self.config = config
        self.source = source
        self.keys = RobotKeys(config.robot_id)
        self.stats = GatewayStats()
        self.watchdog = Watchdog(config.watchdog_ms * 1_000_000, config.prediction_timeout_ms * 1_000_000)
        self._gate = ObservationGate(config.robot_id, config.watchdog_ms * 1_000_000)
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._session: Any = None
        self._declared: list[Any] = []
        self._threads: list[threading.Thread] = []
        self._model: LoadedModel | None = None
        self._next: LoadedModel | None = None
        self._update: dict[str, Any] | None = None
        """The newest alias move: ``{"version", "state": loading | failed, "error"}``; ``None`` when served."""
        self._refused: str | None = None
        """A version that failed to load: not tried again until the alias moves elsewhere."""
        self._registry_reachable: bool | None = True if source.follows_alias else None
        """Whether the newest look at the registry got an answer (``None``: a folder, no registry)."""
        self._registry_error: str | None = None
        self._pending: deque[_Taken] = deque()
        self._request = False
        self._predicting_since: int | None = None
        """``time.time_ns()`` when the worker took the observations it is working on; ``None``: idle."""
        self._overdue = False
        """The work in progress overran its deadline (a safe stop went out): its chunk is dropped."""
        self._history: deque[Observation] = deque()
        """This episode's newest T_o observations (replayed into a model swapped in mid-episode)."""
        self._episode: tuple[int, int] | None = None
        self._ensemble: TemporalEnsemble | None = None
        """The served ACT model's temporal ensemble of this episode (``None`` for chunked models)."""
        self._ensembled_step: int | None = None
        """Episode step of the newest chunk in the ensemble."""
        self._ensembled: np.ndarray | None = None
        """(L, 17) the ensemble's rows sent for that step."""
        self._generator: Any = None
        """The CPU generator of the sampling noise, made with the first model (torch loads late, so
        refusals come before it)."""
        self._last_taken: Observation | None = None
        self._last_action: np.ndarray | None = None
        self._chunk_seq = 0
        self._started_ns = time.time_ns()

    # ------------------------------------------------------------------ life cycle

    def open(self) -> None:
        """Open the session, make sure no other gateway serves the robot, load the model, declare
        the keys and start the threads. :class:`GatewayError` or :class:`ModelError` say why not."""
        self._session = open_session(self.config.session)
        try:
            self._refuse_if_served()
            self._install(self.source.load(self.source.current_version()))
            session = self._session
            self._declared = [
                session.liveliness().declare_token(self.keys.gateway_alive),
                session.declare_queryable(self.keys.status, self._on_query),
            ]
            self._publisher = declare_control_publisher(session, self.keys.actions)
            self._declared.append(self._publisher)
            self._declared.append(session.declare_subscriber(self.keys.observation, self._on_sample))
        except BaseException:
            self.close()
            raise
        self._start(self._work, "worker")
        self._start(self._watch, "watchdog")
        if self.source.follows_alias:
            self._start(self._poll, "alias poller")

    def serve(self, stop: threading.Event) -> None:
        """Serve until ``stop`` is set."""
        while not stop.wait(0.2):
            pass

    def close(self) -> None:
        """Stop the threads, undeclare everything and close the session (idempotent)."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        for thread in self._threads:
            thread.join(timeout=5.0)
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared = []
        if self._session is not None:
            self._session.close()
            self._session = None

    def _start(self, target, name: str) -> None:
        thread = threading.Thread(target=target, name=f"gateway {name}", daemon=True)
        thread.start()
        self._threads.append(thread)

    def _refuse_if_served(self) -> None:
        replies = self._session.liveliness().get(self.keys.gateway_alive, timeout=LIVELINESS_TIMEOUT_S)
        if any(reply.ok is not None for reply in replies):
            raise GatewayError(
                f"robot '{self.config.robot_id}' is already served by another gateway "
                f"(liveliness token {self.keys.gateway_alive} is held)"
            )

    # ------------------------------------------------------------------ status

    def status(self) -> dict[str, Any]:
        """What the status queryable answers (``docs/gateway.md``, "Status")."""
        with self._cond:
            model = self._model
            config = model.predictor.config
            return {
                "robot": self.config.robot_id,
                "model": {
                    "name": model.model.name,
                    "version": model.model.version,
                    "alias": model.model.alias,
                    "source": model.source,
                    "policy": config.name,
                    **ModelInputs.of(config).to_json(),
                    "n_obs_steps": config.n_obs_steps,
                    "horizon": config.horizon,
                    "n_action_steps": config.n_action_steps,
                    "temporal_ensemble_coeff": getattr(config, "temporal_ensemble_coeff", None),
                },
                "model_update": None if self._update is None else dict(self._update),
                "registry_reachable": self._registry_reachable,
                "registry_error": self._registry_error,
                **self.stats.to_json(),
                "watchdog": self.watchdog.to_json(),
                "episode": None if self._episode is None else {"session": self._episode[0], "id": self._episode[1]},
                "uptime_s": (time.time_ns() - self._started_ns) / 1e9,
            }

    def _on_query(self, query) -> None:
        query.reply(self.keys.status, encode_status(self.status()))

    # ------------------------------------------------------------------ receiving

    def _on_sample(self, sample) -> None:
        """Decode, admit and keep one observation, or count its refusal; never raises."""
        arrival = time.perf_counter()
        data = sample.payload.to_bytes()
        with self._cond:
            inputs, limits = self._inputs, self._limits
        try:
            observation = decode_observation(data, limits)
            with self._cond:
                self._gate.admit(observation, time.time_ns(), inputs)
                self.stats.observations += 1
                self.stats.last_seq = observation.seq
                self.stats.last_session = observation.session
                self.watchdog.observed(time.time_ns())
                self._last_taken = observation
                self._pending.append(_Taken(observation, arrival))
                self._request = self._request or observation.request
                self._cond.notify()
        except WireError as error:
            with self._cond:
                self.stats.rejected[error.reason] += 1

    # ------------------------------------------------------------------ the worker

    def _install(self, loaded: LoadedModel) -> None:
        """Make ``loaded`` the served model (under the lock, or before the threads start)."""
        import torch

        config = loaded.predictor.config
        if self._generator is None:
            self._generator = torch.Generator()
        self._model = loaded
        coeff = getattr(config, "temporal_ensemble_coeff", None)
        self._ensemble = None if coeff is None else TemporalEnsemble(coeff)
        self._ensembled_step = None
        self._inputs = ModelInputs.of(config)
        self._limits = self._inputs.limits()
        self._pending = deque(self._pending, maxlen=config.n_obs_steps)
        self._history = deque(self._history, maxlen=config.n_obs_steps)

    def _work(self) -> None:
        while not self._stop.is_set():
            with self._cond:
                if self._next is not None:
                    self._swap()
                if not self._pending:
                    self._cond.wait(timeout=0.1)
                    continue
                taken = list(self._pending)
                self._pending.clear()
                request, self._request = self._request, False
                self._predicting_since, self._overdue = time.time_ns(), False
            try:
                self._answer(taken, request)
            finally:
                with self._cond:
                    self._predicting_since = None

    def _answer(self, taken: list[_Taken], request: bool) -> None:
        """Feed the observations taken to the predictor; publish a chunk for the newest if asked."""
        predictor = self._model.predictor
        newest = taken[-1]
        try:
            for item in taken:
                self._feed(predictor, item.observation)
            if not request:
                return
            chunk = predictor.predict(self._generator)[predictor.config.current_index :]
            rows = self._rows(chunk, newest.observation.episode.step)
            if not np.all(np.isfinite(rows)):
                raise ValueError("the model returned non-finite actions")
            # Within the sane bounds every robot's limits lie in, so the robot's own clamp decides.
            rows = np.clip(rows, ACTION_BOUNDS[:, 0], ACTION_BOUNDS[:, 1])
        except Exception as error:  # a failing model must stop the robot, not the gateway
            print(f"gateway: model failed, safe stop: {error}", file=sys.stderr)
            self._publish_safe_stop(newest.observation, "model_error")
            return
        with self._cond:
            if self._overdue:  # the robot was told to stop: an old answer must not restart it
                self.stats.late_chunks_dropped += 1
                print(f"gateway: dropped a chunk past the {self.config.prediction_timeout_ms} ms deadline", file=sys.stderr)
                return
        self._publish(rows, newest.observation, safe_stop=False, reason=None)
        with self._cond:
            self.stats.chunks_sent += 1
            self.stats.latency_s.append(time.perf_counter() - newest.arrival_s)
            self._last_action = rows[-1].copy()

    def _rows(self, chunk: np.ndarray, step: int) -> np.ndarray:
        """The actions (n, 17) to send for ``chunk`` (L, 17), predicted at episode ``step``: its
        first T_a; for a temporal ensemble, the average for ``step`` and the averages so far for
        the steps after it (L rows; the robot asks again at every step, and the chunks of steps it
        did not ask about are missing from the average)."""
        if self._ensemble is None:
            return np.asarray(chunk[: self._model.predictor.config.n_action_steps], dtype=np.float32)
        if self._ensembled_step is None or step > self._ensembled_step:
            advance = 1 if self._ensembled_step is None else step - self._ensembled_step
            now = self._ensemble.update(chunk, advance)
            self._ensembled = np.vstack([now, self._ensemble.ahead()]).astype(np.float32)
            self._ensembled_step = step
        return self._ensembled  # a step asked about again gets the same answer

    def _feed(self, predictor, observation: Observation) -> None:
        episode = (observation.session, observation.episode.id)
        if episode != self._episode:
            predictor.reset()
            if self._ensemble is not None:
                self._ensemble.reset()
                self._ensembled_step = None
            self._generator.manual_seed(observation.episode.seed)
            self._history.clear()
            self._episode = episode
        predictor.observe(_policy_input(predictor.config, observation))
        self._history.append(observation)

    def _swap(self) -> None:
        """Serve ``self._next`` from the next chunk on (under the lock), its history refilled."""
        loaded, self._next = self._next, None
        old = self._model.model.version
        self._install(loaded)
        loaded.predictor.reset()
        inputs = self._inputs
        for observation in self._history:
            try:
                inputs.check(observation)
            except WireError:  # the new model reads inputs the old one did not: it starts afresh
                self._history.clear()
                break
            loaded.predictor.observe(_policy_input(loaded.predictor.config, observation))
        self._update = None
        print(f"gateway: switched from version {old} to version {loaded.model.version}", file=sys.stderr)

    # ------------------------------------------------------------------ publishing

    def _publish(self, rows: np.ndarray, answers: Observation | None, safe_stop: bool, reason: str | None) -> None:
        with self._cond:
            seq = self._chunk_seq
            self._chunk_seq += 1
            model = self._model.model
        answered = None
        if answers is not None:
            answered = Answered(answers.session, answers.seq, answers.stamp_ns, answers.episode.id, answers.episode.step)
        chunk = ActionChunk(self.config.robot_id, seq, time.time_ns(), answered, model, safe_stop, reason, rows)
        self._publisher.put(encode_chunk(chunk))
        with self._cond:
            self.watchdog.published(time.time_ns())

    def _publish_safe_stop(self, last: Observation | None, reason: str) -> None:
        if last is None:  # nothing was ever measured: there is no position to hold
            return
        with self._cond:
            row = hold_action(last.state, self._last_action)
            self.stats.safe_stops_sent += 1
        self._publish(row[None], last, safe_stop=True, reason=reason)

    # ------------------------------------------------------------------ watchdog and alias

    def _watch(self) -> None:
        period = max(0.002, min(0.05, self.config.watchdog_ms / 4000, self.config.prediction_timeout_ms / 4000))
        while not self._stop.wait(period):
            with self._cond:
                reason = self.watchdog.check(time.time_ns(), self._predicting_since)
                self._overdue = self._overdue or reason == OVERDUE
                last = self._last_taken
            if reason == SILENCE:
                print(f"gateway: no observation for {self.config.watchdog_ms} ms: safe stop", file=sys.stderr)
            elif reason == OVERDUE:
                print(f"gateway: a prediction passed {self.config.prediction_timeout_ms} ms: safe stop", file=sys.stderr)
            if reason is not None:
                self._publish_safe_stop(last, reason)

    def _poll(self) -> None:
        while not self._stop.wait(self.config.poll_alias_s):
            try:
                version = self.source.current_version()
            except RegistryUnreachable as error:
                self._registry_seen(error)
                continue
            except ModelError as error:  # the registry answered: the alias points nowhere
                self._registry_seen(None)
                with self._cond:
                    self._update = {"version": None, "state": "failed", "error": str(error)}
                continue
            self._registry_seen(None)
            with self._cond:
                serving = self._model.model.version
                loading = self._update["version"] if self._update and self._update["state"] == "loading" else None
                if version == serving:  # nothing to do; an earlier failure is history
                    self._update, self._refused = None, None
                if version in (serving, loading, self._refused):
                    continue
                self._update = {"version": version, "state": "loading", "error": None}
            print(f"gateway: alias moved to version {version}: loading it", file=sys.stderr)
            try:
                loaded = self.source.load(version)
            except RegistryUnreachable as error:  # cut off mid-download: tried again at the next look
                self._registry_seen(error)
                with self._cond:
                    self._update = {"version": version, "state": "failed", "error": str(error)}
                continue
            except ModelError as error:
                print(f"gateway: version {version} does not load, still serving {serving}: {error}", file=sys.stderr)
                with self._cond:
                    self._update = {"version": version, "state": "failed", "error": str(error)}
                    self._refused = version
                continue
            with self._cond:
                self._next = loaded
                self._cond.notify()

    def _registry_seen(self, error: RegistryUnreachable | None) -> None:
        """Record whether the newest look at the registry got an answer (``error`` if not); logs one
        line when that changes, not at every look."""
        reachable = error is None
        with self._cond:
            was = self._registry_reachable
            self._registry_reachable = reachable
            self._registry_error = None if reachable else str(error)
            serving = self._model.model.version
        if was and not reachable:
            print(f"gateway: registry unreachable, still serving version {serving}: {error}", file=sys.stderr)
        elif reachable and not was:
            print(f"gateway: registry reachable again, serving version {serving}", file=sys.stderr)


def _policy_input(config, observation: Observation) -> dict[str, object]:
    from doorpass.runtime import policy_observation

    environment = {"state": observation.state, **observation.images}
    return policy_observation(config, environment, observation.privileged)
