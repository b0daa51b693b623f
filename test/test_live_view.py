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
``tuner --live`` and ``episode --live``, read by a real Foxglove WebSocket client.

The client (``websockets``) speaks the protocol itself: the ``serverInfo`` and ``advertise``
ops, ``subscribe``, and the binary message frames (opcode 0x01, subscription id u32 LE,
timestamp u64 LE, payload), JSON payloads decoded as JSON and ``foxglove.SceneUpdate`` ones
with protobuf from the descriptors the server advertises.
"""

import base64
from dataclasses import asdict
import json
import math
import os
import queue
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.experiments.live import (BEST_EPISODE_TOPIC, BEST_PATH_TOPIC,
                                            CONVERGENCE_TOPIC, EPISODE_PATH_TOPIC,
                                            EPISODE_TRACE_TOPIC, episode_traces, LiveServer,
                                            LiveUnavailable, tuning_server, TuningLiveView)
from diffdrive_pid.tuning.problem import TrackingProblem
from diffdrive_pid.tuning.runs import algorithm_settings, TuningRun
from graph_helpers import assert_same_metrics, GAINS, start_node, stop
from in_process import run_cli
import numpy as np
import pytest
from websockets.sync.client import connect

# foxglove-sdk 0.30 accepts this subprotocol only (HTTP 400 for foxglove.websocket.v1); the
# ops and frames are those of the Foxglove WebSocket protocol
SUBPROTOCOLS = ['foxglove.sdk.v1']
MESSAGE_DATA = 0x01
WAIT = 120.0  # s: the longest wait for a message or a line (a loaded machine)
LIVE_LINE = re.compile(r'live view on ws://127\.0\.0\.1:(\d+)')


class FoxgloveClient:
    """A Foxglove WebSocket client: channels by topic, decoded messages by topic."""

    def __init__(self, port: int) -> None:
        self.connection = connect(f'ws://127.0.0.1:{port}', subprotocols=SUBPROTOCOLS,
                                  max_size=None, open_timeout=WAIT)
        self.channels = {}  # topic -> advertised channel
        self.by_subscription = {}
        self.messages = {}  # topic -> decoded payloads, in order
        self.arrivals = []  # (topic, payload) of every message, in order

    def __enter__(self) -> 'FoxgloveClient':
        self.ws = self.connection.__enter__()
        self.server_info = json.loads(self.ws.recv(timeout=WAIT))
        return self

    def __exit__(self, *exc_info) -> None:
        self.connection.__exit__(*exc_info)

    def wait_for_channels(self, topics) -> None:
        deadline = time.monotonic() + WAIT
        while not set(topics) <= set(self.channels):
            self._receive(deadline)

    def subscribe(self, topics) -> None:
        subscriptions = []
        for number, topic in enumerate(topics, start=1):
            self.by_subscription[number] = topic
            subscriptions.append({'id': number, 'channelId': self.channels[topic]['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subscriptions}))

    def wait_for(self, done) -> None:
        """Receive until ``done(self.messages)``; fails after ``WAIT`` seconds."""
        deadline = time.monotonic() + WAIT
        while not done(self.messages):
            self._receive(deadline)

    def _receive(self, deadline: float) -> None:
        left = deadline - time.monotonic()
        if left <= 0:
            pytest.fail(f'no such messages within {WAIT} s: got '
                        f'{ {t: len(m) for t, m in self.messages.items()} }')
        try:
            frame = self.ws.recv(timeout=left)
        except TimeoutError:
            return
        if isinstance(frame, str):
            message = json.loads(frame)
            if message['op'] == 'advertise':
                self.channels.update({c['topic']: c for c in message['channels']})
            return
        assert frame[0] == MESSAGE_DATA
        subscription, stamp = struct.unpack_from('<IQ', frame, 1)
        assert stamp > 0
        topic = self.by_subscription[subscription]
        payload = self.decode(topic, frame[13:])
        self.messages.setdefault(topic, []).append(payload)
        self.arrivals.append((topic, payload))

    def decode(self, topic: str, payload: bytes):
        channel = self.channels[topic]
        if channel['encoding'] == 'json':
            return json.loads(payload)
        assert channel['encoding'] == 'protobuf'
        return decode_protobuf(channel, payload)


def decode_protobuf(channel: dict, payload: bytes) -> dict:
    """Decode a protobuf payload with the descriptor set the channel advertised."""
    protobuf = pytest.importorskip('google.protobuf')
    from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
    assert protobuf and channel['schemaEncoding'] == 'protobuf'
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel['schema']))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    message_class = message_factory.GetMessageClass(
        pool.FindMessageTypeByName(channel['schemaName']))
    return json_format.MessageToDict(message_class.FromString(payload))


class Executable:
    """``python -m diffdrive_pid ...`` in its own process group; stderr read as it comes."""

    def __init__(self, *args: str) -> None:
        self.process = subprocess.Popen(
            [sys.executable, '-m', 'diffdrive_pid', *map(str, args)], env=os.environ.copy(),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.lines = queue.Queue()
        self.stderr = []
        self.stdout = ''
        self._readers = [threading.Thread(target=self._read_stderr, daemon=True),
                         threading.Thread(target=self._read_stdout, daemon=True)]
        for reader in self._readers:
            reader.start()

    def _read_stderr(self) -> None:
        for line in self.process.stderr:
            self.stderr.append(line)
            self.lines.put(line)
        self.lines.put(None)

    def _read_stdout(self) -> None:
        self.stdout = self.process.stdout.read()

    def port(self) -> int:
        """Return the port of the live view line on stderr (fails if the process ends first)."""
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=deadline - time.monotonic())
            except queue.Empty:
                break
            if line is None:
                break
            match = LIVE_LINE.search(line)
            if match:
                return int(match.group(1))
        pytest.fail(f'no live view line: {"".join(self.stderr)}')

    def end(self) -> int:
        """SIGTERM (ends the --live-hold wait), then the exit status."""
        self.process.send_signal(signal.SIGTERM)
        status = self.process.wait(timeout=WAIT)
        for reader in self._readers:
            reader.join(timeout=WAIT)
        return status

    def kill(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'diffdrive_pid', *map(str, args)],
                          capture_output=True, text=True, timeout=WAIT, env=os.environ.copy())


def final(topic: str):
    """Return ``done(messages)``: a message on ``topic`` whose status is no longer running."""
    return lambda messages: any(m['status'] != 'running' for m in messages.get(topic, []))


def path_after_final(arrivals, episode_topic: str, path_topic: str) -> bool:
    """Tell whether a path came after the first final episode message (published before it)."""
    finals = [i for i, (topic, m) in enumerate(arrivals)
              if topic == episode_topic and m['status'] != 'running']
    return bool(finals) and any(topic == path_topic for topic, _ in arrivals[finals[0]:])


def json_list(values) -> list:
    return [float(v) if math.isfinite(v) else None for v in values]


def read_summary(folder) -> dict:
    return json.loads((folder / 'summary.json').read_text())


def test_a_client_reads_the_tuners_convergence_and_best_episode(tmp_path):
    out = tmp_path / 'run'
    tuner = Executable('tuner', '--algo', 'abc', '--iterations', '10', '--seed', '3',
                       '--output', out, '--live', '0', '--live-hold', WAIT)
    try:
        topics = [CONVERGENCE_TOPIC, BEST_EPISODE_TOPIC, BEST_PATH_TOPIC]
        with FoxgloveClient(tuner.port()) as client:
            assert client.server_info['op'] == 'serverInfo'
            client.wait_for_channels(topics)
            assert client.channels[CONVERGENCE_TOPIC]['encoding'] == 'json'
            assert client.channels[CONVERGENCE_TOPIC]['schemaEncoding'] == 'jsonschema'
            assert client.channels[BEST_PATH_TOPIC]['schemaName'] == 'foxglove.SceneUpdate'
            client.subscribe(topics)
            client.wait_for(lambda m: final(CONVERGENCE_TOPIC)(m)
                            and path_after_final(client.arrivals, BEST_EPISODE_TOPIC,
                                                 BEST_PATH_TOPIC))
        assert tuner.end() == 0, ''.join(tuner.stderr)  # the hold ended by SIGTERM: exit 0
    finally:
        tuner.kill()
    summary = read_summary(out)
    convergence = client.messages[CONVERGENCE_TOPIC][-1]
    assert convergence['status'] == summary['status'] == 'completed'
    costs = convergence['history']['best_cost']
    assert costs == [entry['best_cost'] for entry in summary['history']]
    assert all(later <= earlier for earlier, later in zip(costs, costs[1:]))
    assert costs[-1] < costs[0] and convergence['best_cost'] == summary['best_cost']
    assert convergence['history']['evaluations'][-1] == summary['evaluations']
    for message in client.messages[CONVERGENCE_TOPIC]:  # every one seen: a prefix of the end
        assert message['history']['best_cost'] == costs[:len(message['history']['best_cost'])]
    best = client.messages[BEST_EPISODE_TOPIC][-1]
    assert best['gains'] == summary['best_gains'] and best['cost'] == summary['best_cost']
    traces = EpisodeRunner(load_scenario()).run([summary['best_gains']], traces=True).traces
    assert best['samples'] == traces['t'].shape[1] == 501
    for key in ('t', 'x', 'y', 'x_d', 'y_d', 'tau_right', 'tau_left'):
        assert best[key] == json_list(traces[key][0]), key
    scene = client.messages[BEST_PATH_TOPIC][-1]
    reference, path = scene['entities'][0]['lines']
    assert scene['entities'][0]['frameId'] == 'odom'
    shown = np.isfinite(traces['x'][0])  # the kernel's traces end where an episode diverges
    assert len(reference['points']) == len(path['points']) == shown.sum() > 1
    # protobuf leaves out zeros (the start, x = 0)
    assert [p.get('x', 0.0) for p in path['points']] == traces['x'][0][shown].tolist()
    assert [p.get('y', 0.0) for p in reference['points']] == traces['y_d'][0][shown].tolist()


def test_the_live_view_follows_the_search_and_changes_nothing():
    # a clock that moves a second a call: no message is held back by the throttles
    scenario = load_scenario()
    settings = algorithm_settings('abc', iterations=5)
    plain = TuningRun('abc', settings, 7, TrackingProblem(scenario)).run()
    ticks = iter(range(10_000))
    server = LiveServer(0, 'test', {CONVERGENCE_TOPIC: {}, BEST_EPISODE_TOPIC: {}},
                        [BEST_PATH_TOPIC])
    try:
        with FoxgloveClient(server.port) as client:
            topics = [CONVERGENCE_TOPIC, BEST_EPISODE_TOPIC]
            client.wait_for_channels(topics)
            client.subscribe(topics)
            view = TuningLiveView(server, episode_traces(scenario), lateral_gain=0.0,
                                  clock=lambda: float(next(ticks)))
            run = TuningRun('abc', settings, 7, TrackingProblem(scenario))
            seen = []  # the message the client had received as each iteration was reported
            run.progress.append(view)

            def received(record, *_):  # the client has this iteration before the next runs
                client.wait_for(lambda m: m.get(CONVERGENCE_TOPIC, [{}])[-1].get(
                    'iteration') == record.iteration)
                seen.append(client.messages[CONVERGENCE_TOPIC][-1])

            run.progress.append(received)
            live = run.run()
            view.finish(live.status)
            client.wait_for(lambda m: final(CONVERGENCE_TOPIC)(m)
                            and final(BEST_EPISODE_TOPIC)(m))
    finally:
        server.close()
    assert live.best_x.tolist() == plain.best_x.tolist()
    assert [asdict(r) for r in live.history] == [asdict(r) for r in plain.history]
    assert [m['iteration'] for m in seen] == [r.iteration for r in plain.history]
    assert all(m['status'] == 'running' for m in seen)
    assert [m['best_cost'] for m in seen] == [r.best_cost for r in plain.history]
    episodes = client.messages[BEST_EPISODE_TOPIC]
    assert episodes[-1]['status'] == 'completed'
    assert episodes[-1]['gains'][:6] == plain.best_x.tolist()
    assert all(m['samples'] == 501 for m in episodes)


def test_same_gains_with_and_without_live(tmp_path):
    args = ['tuner', '--algo', 'ga', '--iterations', '8', '--seed', '5', '--quiet']
    with_live = run(*args, '--output', tmp_path / 'live', '--live', '0')
    without = run(*args, '--output', tmp_path / 'plain')
    assert with_live.returncode == 0 and without.returncode == 0, with_live.stderr
    assert 'live view on ws://127.0.0.1:' in with_live.stderr
    live, plain = read_summary(tmp_path / 'live'), read_summary(tmp_path / 'plain')
    for key in ('best_gains', 'best_cost', 'history', 'evaluations', 'metrics'):
        assert live[key] == plain[key], key


def test_a_port_in_use_is_one_line_and_exit_2_unless_optional(tmp_path):
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        result = run('tuner', '--algo', 'abc', '--iterations', '2', '--live', port,
                     '--output', tmp_path / 'refused')
        assert result.returncode == 2, result.stderr
        assert result.stderr.strip() == (f'diffdrive_pid tuner: error: --live: cannot serve on '
                                         f'127.0.0.1:{port}: Address already in use (os error '
                                         '98)')
        assert not (tmp_path / 'refused').exists()  # refused before any work
        result = run('tuner', '--algo', 'abc', '--iterations', '2', '--live', port,
                     '--live-optional', '--output', tmp_path / 'optional')
        assert result.returncode == 0, result.stderr
        assert 'warning: --live: cannot serve' in result.stderr
        assert 'going on without the live view' in result.stderr
        assert read_summary(tmp_path / 'optional')['status'] == 'completed'
        with pytest.raises(LiveUnavailable, match='Address already in use'):
            tuning_server(port)


@pytest.mark.parametrize('args, message', [
    (['--live', '70000'], '--live: port 70000 is out of range (0 to 65535; 0: any free port)'),
    (['--live', '-1'], '--live: port -1 is out of range'),
    (['--live', 'eighty'], "argument --live: invalid int value: 'eighty'"),
    (['--live-hold', '5'], '--live-hold and --live-optional need --live'),
    (['--live-optional'], '--live-hold and --live-optional need --live'),
    (['--live', '0', '--live-hold', '-1'], '--live-hold must be a number of seconds >= 0'),
    (['--live', '0', '--live-hold', 'nan'], '--live-hold must be a number of seconds >= 0'),
])
@pytest.mark.parametrize('executable', [['tuner', '--algo', 'abc', '--iterations', '1'],
                                        ['episode', '--gains', '1', '1', '1', '1', '1', '1']])
def test_bad_live_options_are_one_line_and_exit_2(tmp_path, executable, args, message):
    result = run_cli(*executable, *args, '--output' if executable[0] == 'tuner' else '--wait',
                     tmp_path / 'out' if executable[0] == 'tuner' else '1')
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (tmp_path / 'out').exists()


@pytest.fixture(scope='module')
def graph():
    processes = [start_node('simulator', '--no-autostart'), start_node('controller'),
                 start_node('trajectory')]
    try:
        yield processes
    finally:
        stop(processes, signal.SIGKILL)


def test_episode_live_shows_the_episode_on_the_graph(graph):
    gains = [str(g) for g in GAINS['tuned']]
    plain = run('episode', '--gains', *gains, '--json', '--wait', '60')
    assert plain.returncode == 0, plain.stderr
    episode = Executable('episode', '--gains', *gains, '--json', '--wait', '60', '--live', '0',
                         '--live-hold', WAIT)
    try:
        with FoxgloveClient(episode.port()) as client:
            client.wait_for_channels([EPISODE_TRACE_TOPIC, EPISODE_PATH_TOPIC])
            client.subscribe([EPISODE_TRACE_TOPIC, EPISODE_PATH_TOPIC])
            client.wait_for(lambda m: path_after_final(client.arrivals, EPISODE_TRACE_TOPIC,
                                                       EPISODE_PATH_TOPIC))
        assert episode.end() == 0, ''.join(episode.stderr)
    finally:
        episode.kill()
    assert_same_metrics(json.loads(episode.stdout), json.loads(plain.stdout))  # as without
    trace = client.messages[EPISODE_TRACE_TOPIC][-1]
    assert trace['status'] == 'completed' and trace['outcome'] == 'tracked'
    core = EpisodeRunner(load_scenario()).run([GAINS['tuned']], traces=True).traces
    assert trace['samples'] == 501
    for key in ('t', 'x', 'y', 'x_d', 'y_d'):
        assert trace[key] == pytest.approx(core[key][0].tolist(), abs=1e-9), key
    lines = client.messages[EPISODE_PATH_TOPIC][-1]['entities'][0]['lines']
    assert [len(line['points']) for line in lines] == [501, 501]
    assert trace['tau_right'][:500] == pytest.approx(core['tau_right'][0][:500].tolist(),
                                                     rel=1e-6, abs=1e-9)


def test_without_live_the_sdk_is_not_imported(tmp_path):
    # the tuner's whole run in this process, as its executable runs it: foxglove never loads
    probe = ('import sys\n'
             'from diffdrive_pid.cli.tuner import tune\n'
             f'status = tune(["--algo", "abc", "--iterations", "1", "--quiet", "--output", '
             f'{str(tmp_path / "run")!r}])\n'
             'print(status, "foxglove" in sys.modules)\n')
    result = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True,
                            timeout=WAIT, env=os.environ.copy())
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-1] == '0 False'
