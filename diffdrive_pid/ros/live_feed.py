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
An episode's path, reference and wheel torques as the graph publishes them (``episode --live``).

``EpisodeFeed`` subscribes on its own to ``/simulator/ground_truth``, ``/reference`` and
``/joint_states`` (the episode client's subscriptions are untouched, so the episode is scored
as without it) and, every ``period`` wall seconds while its node is spun, hands the samples so
far to a plain callback: arrays ``t, x, y, x_d, y_d, tau_right, tau_left`` on the true pose's
stamps (NaN where a reference or torque of that stamp has not come). A stamp 0 on a topic
starts a new episode there (the topics arrive in any order). The callback is what shows them
(``experiments.live`` through ``cli.live``).
"""

from __future__ import annotations

import time
from typing import Callable, Mapping

from diffdrive_pid.records.decode import MessageError, read_pose, read_wheel_efforts
from diffdrive_pid.ros import messages
import numpy as np

FEED_PERIOD = 0.25  # s of wall time between two updates (4 a second)
SETTLE_QUIET = 0.25  # s: after the episode, wait for its last samples until none came this long
SETTLE_TIMEOUT = 2.0  # s: and never longer than this
SPIN_PERIOD = 0.02  # s


class EpisodeFeed:
    """The samples of the episode under way, for ``on_update(traces)`` every ``period`` s."""

    def __init__(self, node, on_update: Callable[[dict], None],
                 period: float = FEED_PERIOD, nodes: Mapping[str, str] | None = None) -> None:
        self.node = node
        self.on_update = on_update
        self.truth: dict[int, tuple[float, float]] = {}
        self.reference: dict[int, tuple[float, float]] = {}
        self.torques: dict[int, tuple[float, float]] = {}
        self._changed = False
        self.received = 0  # messages taken, of the three kinds
        self._subscriptions = messages.subscribe_episode_samples(
            node, self._on_truth, self._on_reference, self._on_joint_states, nodes)
        self._timer = node.create_timer(period, self._tick)

    def _take(self, samples: dict, stamp: int, values: tuple[float, float]) -> None:
        if stamp == 0:  # a new episode on this topic (topics may come in any order)
            samples.clear()
        samples[stamp] = values
        self.received += 1

    def _on_truth(self, msg) -> None:
        stamp, x, y, _ = read_pose(msg)
        self._take(self.truth, stamp, (x, y))
        self._changed = True

    def _on_reference(self, msg) -> None:
        stamp, x, y, _ = read_pose(msg)
        self._take(self.reference, stamp, (x, y))

    def _on_joint_states(self, msg) -> None:
        try:
            stamp, right, left = read_wheel_efforts(msg)
        except MessageError:
            return
        self._take(self.torques, stamp, (right, left))

    def matched(self) -> bool:
        """Tell whether each of the three topics has a publisher matched."""
        return all(s.get_publisher_count() > 0 for s in self._subscriptions)

    def complete(self, samples: int) -> bool:
        """Tell whether ``samples`` poses and references came (and the torques before them)."""
        return (len(self.truth) >= samples and len(self.reference) >= samples
                and len(self.torques) >= samples - 1)

    def spin_until(self, executor, done: Callable[[], bool], timeout: float,
                   quiet: float | None = None) -> None:
        """Spin ``executor`` until ``done()``, ``timeout`` s, or ``quiet`` s without a message."""
        start = last = time.monotonic()
        received = self.received
        while not done():
            now = time.monotonic()
            if self.received != received:
                received, last = self.received, now
            if now - start > timeout or (quiet is not None and now - last > quiet):
                return
            executor.spin_once(timeout_sec=SPIN_PERIOD)

    def settle(self, executor, samples: int) -> None:
        """Take the episode's last samples still in flight (``samples``: the episode's)."""
        self.spin_until(executor, lambda: self.complete(samples), SETTLE_TIMEOUT, SETTLE_QUIET)

    def traces(self) -> dict[str, np.ndarray]:
        """Return the samples so far on the true pose's stamps (seconds in ``t``)."""
        stamps = sorted(self.truth)
        missing = (np.nan, np.nan)
        truth = np.array([self.truth[s] for s in stamps]).reshape(-1, 2)
        ref = np.array([self.reference.get(s, missing) for s in stamps]).reshape(-1, 2)
        tau = np.array([self.torques.get(s, missing) for s in stamps]).reshape(-1, 2)
        return {'t': np.array(stamps, dtype=float) * 1e-9, 'x': truth[:, 0], 'y': truth[:, 1],
                'x_d': ref[:, 0], 'y_d': ref[:, 1], 'tau_right': tau[:, 0],
                'tau_left': tau[:, 1]}

    def _tick(self) -> None:
        if self._changed:
            self._changed = False
            self.on_update(self.traces())

    def close(self) -> None:
        """Drop the subscriptions and the timer."""
        for subscription in self._subscriptions:
            self.node.destroy_subscription(subscription)
        self.node.destroy_timer(self._timer)
