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
A tuner run's ``run.mcap``: progress, the run's parameters and the best gains' episode.

The file holds ``/tuner/progress`` for every iteration (written as the run goes, so an
interrupted run keeps them), the ``diffdrive_pid.run`` metadata record (scenario, algorithm,
settings, seed, backend, and at the end the best gains) and, after the search, one episode
with the best gains through the node graph: ``/clock``, ``/odom``, ``/reference``,
``/reference_path``, ``/wheel_torques``, ``/tracking_error``, ``/simulator/ground_truth``,
``/joint_states``, the PID state topics ``/controller/pid/velocity`` and
``/controller/pid/azimuth``, ``/simulator/episode_end`` and the episode client's
``/episode/outcome`` (``records.names.RUN_TOPICS``). Each step once: a step the simulator
published again after its ``retry_timeout`` (and the answers to it) is recorded once
(``Recorder(once_per_stamp=True)``); the run metadata's ``repeated`` counts, per topic, the
copies left out (``{}``: none).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from diffdrive_pid.records.names import RECORDED, RUN_KEYS
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.recorder import drain, Recorder, wait_for_topics


class RunRecording:
    """Writes one tuner run into an MCAP file through a ``Recorder`` on the tuner's node."""

    def __init__(self, node, path: str | Path, scenario, **metadata: Any) -> None:
        self.node = node
        self.scenario = scenario
        self.metadata = metadata
        self.recorder = Recorder(node, path, once_per_stamp=True)
        self.path = self.recorder.path
        self.recorder.add_run_metadata(scenario, gains=None, status='running', **metadata)

    def progress(self, message) -> None:
        """Write one ``/tuner/progress`` message."""
        self.recorder.write(messages.PROGRESS_TOPIC, message)
        self.recorder.flush()

    def episode(self, client, executor, gains: Sequence[float]) -> dict:
        """
        Record the graph's topics while ``client`` runs one episode; return its record.

        The topics are found as ``client``'s node resolves them (its namespace, its remaps,
        the graph's renamed nodes: ``client.under``) and written under the usual names
        (``/odom``, ``/simulator/ground_truth``, ...).
        """
        resolve = client.node.resolve_topic_name
        names = {resolve(client.under(messages.TOPICS[key])): RECORDED[key] for key in RUN_KEYS}
        self.recorder.topics = list(names)
        self.recorder.rename = names
        wait_for_topics(executor, self.recorder)
        record = client.run(list(gains))
        drain(executor, self.recorder)
        return record

    def close(self, best_gains: Sequence[float] | None, status: str) -> None:
        """
        Write the run metadata (with the best gains) and finalise the file (once).

        A file that could not be written is removed (``RecordWriteError``, one line).
        """
        if self.recorder.writer.closed:
            return
        gains = None if best_gains is None else [float(g) for g in best_gains]
        self.recorder.add_run_metadata(self.scenario, gains=gains, status=status,
                                       repeated=dict(sorted(self.recorder.repeated.items())),
                                       **self.metadata)
        self.recorder.close()
