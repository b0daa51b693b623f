# Copyright 2026 The diffdrive_pid Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
A live view over the Foxglove WebSocket protocol (``foxglove-sdk``), without ROS.

``LiveServer`` serves a few channels on ``127.0.0.1`` only; each channel keeps its last
message and sends it again when a viewer subscribes (the viewers already subscribed get it
once more), so a viewer that connects late (or after the run) sees the current state at once.
``TuningLiveView`` is a tuner's progress callback (``tuning.runs.ProgressCallback``): it
publishes

- ``/tuning/convergence`` (JSON): ``iteration``, ``evaluations``, ``best_cost``,
  ``elapsed_s``, ``status`` (``running``, then the run's) and ``history``
  (``evaluations`` and ``best_cost`` arrays of every iteration so far: the convergence
  curve, for a Plot panel with ``history.evaluations`` as its x axis);
- ``/tuning/best_episode`` (JSON, ``EPISODE_SCHEMA``): the current best gains' episode, the
  path ``x, y`` against the reference ``x_d, y_d`` and the wheel torques against time;
- ``/tuning/best_path`` (``foxglove.SceneUpdate``): the same path and reference as two lines
  in the ``odom`` frame, for a 3D panel.

Publishing never changes the search: the best episode is run again on a runner of its own
(the search's random generators are not touched) and at most every ``TRACE_PERIOD`` seconds,
and never more often than keeps its share of the wall time under ``TRACE_SHARE``; the
convergence message goes out at most every ``CONVERGENCE_PERIOD`` seconds. ``finish`` sends
the final state whatever the throttles say. The SDK is imported when a server starts, so an
executable without ``--live`` never loads it.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from typing import Any, Callable, Sequence

from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.extras import import_extra
from diffdrive_pid.tuning.search import full_gains
import numpy as np

LIVE_HOST = '127.0.0.1'  # localhost only: the view is never offered to the network
DEFAULT_LIVE_PORT = 8765  # the Foxglove app's default connection, ws://localhost:8765
MAX_PORT = 65535
CONVERGENCE_TOPIC = '/tuning/convergence'
BEST_EPISODE_TOPIC = '/tuning/best_episode'
BEST_PATH_TOPIC = '/tuning/best_path'
EPISODE_TRACE_TOPIC = '/episode/trace'  # episode --live: the episode so far
EPISODE_PATH_TOPIC = '/episode/path'
PATH_FRAME = 'odom'
CONVERGENCE_PERIOD = 0.1  # s: at most 10 convergence messages a second
TRACE_PERIOD = 0.5  # s: at most 2 best-episode updates a second
TRACE_SHARE = 0.05  # the best-episode runs take at most this share of the wall time
TRACE_KEYS = ('t', 'x', 'y', 'x_d', 'y_d', 'tau_right', 'tau_left')
_NUMBERS = {'type': 'array', 'items': {'type': ['number', 'null']}}
CONVERGENCE_SCHEMA = {
    'type': 'object', 'title': 'diffdrive_pid.TuningConvergence',
    'properties': {'iteration': {'type': 'integer'}, 'evaluations': {'type': 'integer'},
                   'best_cost': {'type': ['number', 'null']},
                   'elapsed_s': {'type': 'number'}, 'status': {'type': 'string'},
                   'history': {'type': 'object', 'properties': {'evaluations': _NUMBERS,
                                                                'best_cost': _NUMBERS}}}}
EPISODE_SCHEMA = {
    'type': 'object', 'title': 'diffdrive_pid.EpisodeTrace',
    'properties': {**{key: _NUMBERS for key in TRACE_KEYS},
                   'tau_max': {'type': ['number', 'null']}, 'gains': _NUMBERS,
                   'cost': {'type': ['number', 'null']}, 'evaluations': {'type': 'integer'},
                   'samples': {'type': 'integer'}, 'status': {'type': 'string'}}}


class LiveUnavailable(UsageError):
    """The live view's port is out of range or cannot be bound (exit status 2)."""


def check_port(port: int) -> int:
    """Return ``port`` if it is 0 (any free port) to ``MAX_PORT``, else raise ``UsageError``."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= MAX_PORT:
        raise LiveUnavailable(f'--live: port {port!r} is out of range (0 to {MAX_PORT}; 0: any '
                              'free port)')
    return port


def finite(values: Any) -> list:
    """Return ``values`` as a JSON list: floats, NaN and infinities as ``None``."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=float)]


def finite_number(value: float) -> float | None:
    """Return ``value`` as a float, or ``None`` when it is not finite (JSON has no NaN)."""
    return float(value) if math.isfinite(value) else None


class LiveServer:
    """
    A Foxglove WebSocket server on ``127.0.0.1:port`` (0: any free port; ``port`` tells).

    ``json_topics`` maps topic -> JSON schema; ``scene_topics`` are ``SceneUpdate`` channels.
    Raises ``LiveUnavailable`` when the port is out of range or cannot be bound.
    """

    def __init__(self, port: int, name: str, json_topics: dict[str, dict],
                 scene_topics: Sequence[str] = ()) -> None:
        check_port(port)
        try:
            foxglove = import_extra('live')  # the foxglove-sdk distribution
        except UsageError as error:  # not installed: as a port that cannot be served
            raise LiveUnavailable(str(error)) from None
        from foxglove.channels import SceneUpdateChannel
        self._lock = threading.Lock()  # one log at a time: a resend never overtakes a publish
        self._latest: dict[str, Any] = {}
        self._resends: queue.SimpleQueue = queue.SimpleQueue()
        self._channels: dict[str, Any] = {
            topic: foxglove.Channel(topic, schema=schema) for topic, schema in json_topics.items()}
        self._channels.update({topic: SceneUpdateChannel(topic) for topic in scene_topics})
        server = self

        class Listener(foxglove.ServerListener):
            """Sends a channel's last message to each new subscriber (like a latched topic)."""

            def on_subscribe(self, client, channel) -> None:
                server._resends.put(channel.topic)  # sent from our thread, not the server's

        try:
            self._server = foxglove.start_server(name=name, host=LIVE_HOST, port=port,
                                                 server_listener=Listener())
        except RuntimeError as error:  # FoxgloveError: Failed to bind port: ... (os error 98)
            self.close_channels()
            reason = str(error).split('Failed to bind port: ')[-1]
            raise LiveUnavailable(f'--live: cannot serve on {LIVE_HOST}:{port}: '
                                  f'{reason}'[:200]) from None
        self.port = int(self._server.port)
        self._closed = False
        self._resender = threading.Thread(target=self._resend_loop, daemon=True,
                                          name='live-view-resend')
        self._resender.start()

    @property
    def url(self) -> str:
        """Return the address a viewer connects to (Foxglove: Open connection)."""
        return f'ws://{LIVE_HOST}:{self.port}'

    def publish(self, topic: str, message: Any) -> None:
        """Send ``message`` (a dict, or a ``SceneUpdate``) on ``topic`` and keep it as its last."""
        with self._lock:
            self._latest[topic] = message
            self._channels[topic].log(message)

    def _resend_loop(self) -> None:
        while True:
            topic = self._resends.get()
            if topic is None:
                return
            with self._lock:
                if topic in self._latest:
                    self._channels[topic].log(self._latest[topic])

    def close_channels(self) -> None:
        """Close the channels (a viewer sees them unadvertised)."""
        for channel in self._channels.values():
            channel.close()

    def close(self) -> None:
        """Stop the server and close its channels (a second call does nothing)."""
        if self._closed:
            return
        self._closed = True
        self._server.stop()
        self._resends.put(None)
        self._resender.join(timeout=5.0)
        self.close_channels()

    def hold(self, seconds: float, stop: Any) -> None:
        """Keep serving for ``seconds`` or until ``stop.requested`` (a signal), then return."""
        end = time.monotonic() + max(0.0, seconds)
        while not stop.requested and time.monotonic() < end:
            time.sleep(0.05)


def episode_message(traces: dict[str, Any], tau_max: float | None, **extra: Any) -> dict:
    """
    Return an ``EPISODE_SCHEMA`` message of ``traces`` (arrays ``TRACE_KEYS``, equal lengths).

    ``tau_max`` is the plant's torque limit (``None`` or 0: none, ``null`` in the message);
    ``extra`` adds ``gains``, ``cost``, ``evaluations``, ``status`` as given.
    """
    message = {key: finite(traces[key]) for key in TRACE_KEYS}
    message['samples'] = len(message['t'])
    message['tau_max'] = finite_number(tau_max) if tau_max else None  # 0: no limit
    message.update(extra)
    return message


def publish_episode(server: LiveServer, topics: tuple[str, str], traces: dict[str, Any],
                    tau_max: float | None, **extra: Any) -> None:
    """Publish ``traces`` on ``topics``: (the ``EPISODE_SCHEMA`` one, the ``SceneUpdate`` one)."""
    server.publish(topics[0], episode_message(traces, tau_max, **extra))
    server.publish(topics[1], path_scene(traces['x'], traces['y'], traces['x_d'],
                                         traces['y_d']))


def path_scene(x: Sequence[float], y: Sequence[float], x_d: Sequence[float],
               y_d: Sequence[float]):
    """Return a ``SceneUpdate``: the path (blue) and the reference (grey) in ``PATH_FRAME``."""
    from foxglove.messages import (Color, LinePrimitive, Point3, Pose, Quaternion, SceneEntity,
                                   SceneUpdate, Vector3)
    identity = Pose(position=Vector3(), orientation=Quaternion(w=1.0))  # the SDK's w is 0

    def line(xs, ys, color, thickness):
        points = [Point3(x=float(a), y=float(b)) for a, b in zip(xs, ys)
                  if math.isfinite(a) and math.isfinite(b)]
        return LinePrimitive(pose=identity, points=points, color=color, thickness=thickness,
                             scale_invariant=True)

    return SceneUpdate(entities=[SceneEntity(frame_id=PATH_FRAME, id='path', lines=[
        line(x_d, y_d, Color(r=0.6, g=0.6, b=0.6, a=1.0), 2.0),
        line(x, y, Color(r=0.1, g=0.4, b=0.9, a=1.0), 3.0)])])


class TuningLiveView:
    """
    A tuner's progress callback that publishes the search on a ``LiveServer``.

    ``trace`` runs one episode of a candidate and returns its traces (``TRACE_KEYS``), e.g.
    ``episode_traces``; ``tau_max`` is the torque limit drawn beside the torques;
    ``lateral_gain`` completes a candidate of six to the seven gains the message names.
    """

    def __init__(self, server: LiveServer, trace: Callable[[np.ndarray], dict],
                 tau_max: float | None = None, lateral_gain: float = 0.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.server = server
        self.lateral_gain = lateral_gain
        self.trace = trace
        self.tau_max = tau_max
        self.clock = clock
        self.history: list[tuple[int, float]] = []
        self.last: tuple | None = None  # (record, best_x, elapsed) of the latest callback
        self._sent_convergence = -math.inf
        self._next_trace = -math.inf
        self._traced: tuple[float, ...] | None = None  # the gains of the episode shown

    def __call__(self, record, best_x, elapsed: float) -> None:
        """Take one iteration's progress; publish what the throttles allow."""
        self.history.append((int(record.evaluations), float(record.best_cost)))
        self.last = (record, None if best_x is None else np.array(best_x, dtype=float), elapsed)
        now = self.clock()
        if now - self._sent_convergence >= CONVERGENCE_PERIOD:
            self._sent_convergence = now
            self.server.publish(CONVERGENCE_TOPIC, self.convergence('running'))
        if now >= self._next_trace:
            self._publish_best('running')

    def convergence(self, status: str) -> dict:
        """Return the ``/tuning/convergence`` message of the progress so far."""
        record, _, elapsed = self.last
        return {'iteration': int(record.iteration), 'evaluations': int(record.evaluations),
                'best_cost': finite_number(record.best_cost), 'elapsed_s': float(elapsed),
                'status': status,
                'history': {'evaluations': [e for e, _ in self.history],
                            'best_cost': [finite_number(c) for _, c in self.history]}}

    def _publish_best(self, status: str, force: bool = False) -> None:
        """Run and publish the best gains' episode, unless it is the one shown already."""
        record, best_x, _ = self.last
        if best_x is None or not np.all(np.isfinite(best_x)):
            return
        gains = tuple(float(g) for g in best_x)
        if gains == self._traced and not force:
            return
        started = self.clock()
        traces = self.trace(best_x)
        took = self.clock() - started
        self._next_trace = started + max(TRACE_PERIOD, took / TRACE_SHARE)
        self._traced = gains
        publish_episode(self.server, (BEST_EPISODE_TOPIC, BEST_PATH_TOPIC), traces,
                        self.tau_max, gains=full_gains(gains, self.lateral_gain),
                        cost=finite_number(record.best_cost),
                        evaluations=int(record.evaluations), status=status)

    def finish(self, status: str) -> None:
        """Publish the final convergence and best episode (``status``: the run's)."""
        if self.last is None:
            return
        self.server.publish(CONVERGENCE_TOPIC, self.convergence(status))
        self._publish_best(status, force=True)


def episode_server(port: int) -> LiveServer:
    """Return ``episode``'s ``LiveServer``: its trace and path channels."""
    return LiveServer(port, 'diffdrive_pid episode', {EPISODE_TRACE_TOPIC: EPISODE_SCHEMA},
                      [EPISODE_PATH_TOPIC])


def tuning_server(port: int) -> LiveServer:
    """Return the tuner's ``LiveServer``: convergence, best episode and best path channels."""
    return LiveServer(port, 'diffdrive_pid tuner',
                      {CONVERGENCE_TOPIC: CONVERGENCE_SCHEMA, BEST_EPISODE_TOPIC: EPISODE_SCHEMA},
                      [BEST_PATH_TOPIC])


def episode_traces(scenario, plant: str = 'model',
                   lateral_gain: float | None = None) -> Callable[[np.ndarray], dict]:
    """
    Return ``gains -> traces`` of one episode of ``scenario`` on ``plant`` (its own runner).

    Six gains run with ``lateral_gain`` (default: the scenario's ``controller.lateral_gain``).
    The traces are the core's (``core.episode.TRACE_KEYS``), no torque after the last sample.
    """
    from diffdrive_pid.physics import episode_runner
    runner = episode_runner(scenario, plant, threads=1)
    k_lat = scenario.controller.lateral_gain if lateral_gain is None else lateral_gain

    def traces(gains: np.ndarray) -> dict:
        batch = runner.run([full_gains(gains, k_lat)], traces=True)
        return {key: np.asarray(value[0]) for key, value in batch.traces.items()}

    return traces


__all__ = ['BEST_EPISODE_TOPIC', 'BEST_PATH_TOPIC', 'check_port', 'CONVERGENCE_TOPIC',
           'DEFAULT_LIVE_PORT', 'EPISODE_PATH_TOPIC', 'EPISODE_TRACE_TOPIC', 'episode_message',
           'episode_server', 'episode_traces', 'LIVE_HOST', 'LiveServer', 'LiveUnavailable',
           'path_scene', 'publish_episode', 'tuning_server', 'TuningLiveView']
