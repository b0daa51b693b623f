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

"""Shared by the node-graph tests: gain vectors, the parity check, node processes."""

import os
import signal
import subprocess
import sys
import tempfile
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import paper_gains
from diffdrive_pid.core.scenario import load_scenario
import pytest

STABLE = {'tuned': [158.51, 30.15, 3.4, 51.19, 196.89, 0.65],
          'modest': [50.0, 1.0, 0.5, 30.0, 0.0, 0.5],
          'azimuth_only': [0.0, 0.0, 0.0, 30.0, 0.0, 0.5]}  # finite under paper_literal too
GAINS = dict(STABLE, ga=paper_gains('ga'), abc=paper_gains('abc'))
# Well-conditioned under `realistic` (noise, delay, torque limit, filter): a 1e-12 m nudge of
# the start pose moves their MSE by < 1e-10 relative. Gains that ride the torque limit every
# sample (the ones above) are chaotic there: the same nudge moves the MSE by 1e-4 to 1e-2, so
# the yaw's quaternion rounding on /odom is enough to change the episode.
REALISTIC_GAINS = {'gentle': [3.0, 0.3, 0.3, 2.0, 0.1, 0.1],
                   'firm': [10.0, 1.0, 0.5, 5.0, 0.2, 0.1]}


def assert_same_metrics(graph_record: dict, core_record: dict) -> None:
    """Check the node graph's metrics against the core's: 1e-9 relative, same outcome."""
    assert graph_record['diverged'] == core_record['diverged']
    assert graph_record['t_diverged'] == core_record['t_diverged']
    assert graph_record['outcome'] == core_record['outcome']
    for key, value in core_record.items():
        if key in ('diverged', 't_diverged', 'outcome', 'traces'):
            continue
        if value is None or isinstance(value, (str, dict)):  # a name; the margins (one function)
            assert graph_record[key] == value, key
        else:
            assert graph_record[key] == pytest.approx(value, rel=1e-9, abs=0.0), key


def assert_graph_episode_is_the_core(client, preset: str, shape: str, gains: str) -> dict:
    """Run ``gains`` (a key of GAINS or REALISTIC_GAINS) through ``client``; return the core's."""
    scenario = load_scenario(preset, None, shape)
    vector = GAINS.get(gains) or REALISTIC_GAINS[gains]
    client.configure(scenario)
    record = client.run(vector)
    core = EpisodeRunner(scenario).run([vector]).record(0)
    assert_same_metrics(record, core)
    return core


def start_node(name: str, *args: str) -> subprocess.Popen:
    """
    Start ``python -m diffdrive_pid NAME ARGS`` in its own process group.

    Its output goes to a temporary file (a pipe nobody reads would fill up and block the
    node); ``output(process)`` reads it.
    """
    log = tempfile.TemporaryFile(mode='w+')
    process = subprocess.Popen([sys.executable, '-m', 'diffdrive_pid', name, *args],
                               env=os.environ.copy(), start_new_session=True,
                               stdout=log, stderr=subprocess.STDOUT, text=True)
    process.log = log
    return process


def output(process: subprocess.Popen) -> str:
    """Return what a process started by ``start_node`` has printed so far."""
    process.log.seek(0)
    return process.log.read()


def wait_for_output(process: subprocess.Popen, text: str, timeout: float = 30.0) -> bool:
    """Wait until a process started by ``start_node`` has printed ``text``; False on timeout."""
    deadline = time.monotonic() + timeout
    while text not in output(process):
        if time.monotonic() > deadline or process.poll() is not None:
            return text in output(process)
        time.sleep(0.05)
    return True


def stop(processes, sig=signal.SIGINT) -> None:
    """Signal each process group, then kill what has not exited within 10 s."""
    for process in processes:
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            pass
    for process in processes:
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
