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
Replay a recorded run: the MSE table, the paper's figures, or the messages republished.

``replay FILE.mcap [--plot DIR] [--json] [--republish [--rate R] [--wait-for-subscribers]]``

Metrics: the errors (eqs 10, 11) and the per-axis MSE (eq 12) are recomputed by the core
(``tracking_errors``, ``metrics_from_traces``) from the true pose (``/simulator/ground_truth``
when recorded, else ``/odom``, which with sensing noise or delay is what the controller saw) and
``/reference`` (PoseStamped: x_d, y_d, theta_d) paired by stamp. The effort metrics come from
the applied torques (``/joint_states`` efforts, else ``/wheel_torques`` clipped to the
scenario's ``robot.tau_max``) and the sign changes from the controller's ``e_d``
(``/tracking_error``, else the recomputed one); without a complete torque record they are
``null``. ``cross_track_rms``, ``cross_track_max`` and the ``outcome`` come from the same
true poses, references and applied torques, with the scenario's ``cost.*`` thresholds.
``dt``, ``t_end``, the distance-error mode and those thresholds come from the
``diffdrive_pid.run`` metadata's scenario when the file has one; otherwise ``dt`` is the stamp
spacing, ``t_end`` the last stamp of the longest episode and the thresholds the defaults.

Episodes: ``/odom`` stamps restarting (going back, to 0 after a reset) start a new episode. The
LAST complete episode is used: every sample from 0 to ``t_end`` (or up to the diverged sample),
each with its ``/reference``; an incomplete last episode (a killed run) falls back to the
previous complete one, with a warning.

``--republish`` plays the messages back on their topics (QoS as recorded, a volatile history
at least 1000 deep, ``player_qos``; reliable, keep last 1000 where the file has none) like
``ros2 bag play``: if the file has ``/clock``, on the
sim-time line (stamped messages at their stamp, the others at the latest stamp before them;
episodes follow one another), else on the log-time line with a ``/clock`` published from it;
``--rate`` scales the speed.

The file is read once for the metrics and figures (``records.recorded_samples``), without
rclpy; ``--republish`` (``ros.replay``) needs rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from diffdrive_pid.core.metrics import EFFORT_KEYS
from diffdrive_pid.core.model import limit_torque
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.records.episode_samples import EpisodeSamples
from diffdrive_pid.records.names import RECORDED
from diffdrive_pid.records.reader import RecordError, RecordReader
from diffdrive_pid.records.recorded_samples import (PoseSamples, PROGRESS_LABELS, read_samples,
                                                    RecordedSamples, run_scenario,
                                                    StampedValues)
import numpy as np

ODOM_TOPIC = RECORDED['odom']
GROUND_TRUTH_TOPIC = RECORDED['ground_truth']
JOINT_STATES_TOPIC = RECORDED['joint_states']
ERROR_TOPIC = RECORDED['tracking_error']
REFERENCE_TOPIC = RECORDED['reference']
TORQUE_TOPIC = RECORDED['wheel_torques']
PROGRESS_TOPIC = RECORDED['progress']
GRID_TOLERANCE_NS = 1000


def split_episodes(stamps: np.ndarray) -> list[np.ndarray]:
    """Return the index arrays of the episodes: a stamp below its predecessor starts one."""
    if stamps.size == 0:
        return []
    starts = np.flatnonzero(np.diff(stamps) < 0) + 1
    bounds = np.concatenate(([0], starts, [stamps.size]))
    return [np.arange(bounds[i], bounds[i + 1]) for i in range(bounds.size - 1)]


def _last_per_stamp(samples: PoseSamples, indices: np.ndarray) -> dict[int, int]:
    latest: dict[int, int] = {}
    for index in indices:
        latest[int(samples.stamp[index])] = int(index)
    return latest


@dataclass
class RecordedEpisode:
    """One episode recomputed from a file: traces, metrics and where they came from."""

    traces: dict[str, np.ndarray]  # t, x, y, theta, x_d, y_d, theta_d, e_x, e_y, e_theta, e_d
    metrics: dict
    dt: float
    t_end: float
    index: int  # 1-based
    count: int
    timing_source: str  # 'run metadata' or 'stamps'
    log_span: tuple[int, int]  # first and last /odom log time of the episode (ns)
    next_log_time: int | None  # first /odom log time of the next episode
    torques: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # /wheel_torques t, R, L

    @property
    def samples(self) -> int:
        """Count the samples the metrics were computed from."""
        return int(self.traces['t'].size)


class EpisodeExtractor:
    """Pair ``/odom`` with ``/reference`` episodes of a file and recompute their metrics."""

    def __init__(self, recording: RecordedSamples, odom_topic: str | None = None,
                 reference_topic: str = REFERENCE_TOPIC) -> None:
        if odom_topic is None:
            odom_topic = (GROUND_TRUTH_TOPIC if recording.count(GROUND_TRUTH_TOPIC)
                          else ODOM_TOPIC)
        self.odom_topic = odom_topic
        recording.require_topics([odom_topic, reference_topic])
        self.recording = recording
        self.warnings: list[str] = []
        self.scenario = run_scenario(recording, self.warnings)
        self.odom = recording.pose_samples(odom_topic)
        self.reference = recording.pose_samples(reference_topic)
        self.odom_episodes = split_episodes(self.odom.stamp)
        self.reference_episodes = split_episodes(self.reference.stamp)
        if self.scenario is not None:
            self.dt_ns = int(round(self.scenario.sampling.dt * 1e9))
            self.dt = self.scenario.sampling.dt
            self.t_end = self.scenario.trajectory.t_end
            self.mode = self.scenario.distance_error
            self.timing_source = 'run metadata'
        else:
            self.dt_ns = self._stamp_spacing()
            self.dt = self.dt_ns / 1e9
            longest = max(int(self.odom.stamp[e].max()) for e in self.odom_episodes)
            self.t_end = int(round(longest / self.dt_ns)) * self.dt
            self.mode = 'signed'
            self.timing_source = 'stamps'
        self.n_samples = int(round(self.t_end / self.dt)) + 1

    def _stamp_spacing(self) -> int:
        spacings = np.concatenate([np.diff(np.unique(self.odom.stamp[e]))
                                   for e in self.odom_episodes])
        if spacings.size == 0 or np.median(spacings) <= 0:
            raise RecordError(f'{self.recording.path}: {ODOM_TOPIC} has too few samples for '
                              'an episode')
        return int(np.median(spacings))

    def _matching_reference(self, odom_indices: np.ndarray) -> dict[int, int]:
        stamps = {int(s) for s in self.odom.stamp[odom_indices]}
        first = int(self.odom.log_time[odom_indices[0]])
        last = int(self.odom.log_time[odom_indices[-1]])
        best, best_key = {}, None
        for indices in self.reference_episodes:
            latest = _last_per_stamp(self.reference, indices)
            common = len(stamps.intersection(latest))
            overlap = (min(last, int(self.reference.log_time[indices[-1]]))
                       - max(first, int(self.reference.log_time[indices[0]])))
            key = (common, overlap)
            if best_key is None or key >= best_key:
                best, best_key = latest, key
        return best

    def assembler(self) -> EpisodeSamples:
        """Return an empty assembler with the file's timing (stamps within 1 us of the grid)."""
        if self.scenario is not None:
            return EpisodeSamples(self.scenario, tolerance_ns=GRID_TOLERANCE_NS,
                                  from_start=False)
        return EpisodeSamples(Scenario(), dt=self.dt, t_end=self.t_end, substeps=1,
                              distance_error=self.mode, tolerance_ns=GRID_TOLERANCE_NS,
                              from_start=False)

    def _poses(self, number: int) -> tuple[EpisodeSamples, np.ndarray]:
        """Return an assembler with the episode's poses and references; its /odom stamps."""
        indices = self.odom_episodes[number]
        odom = _last_per_stamp(self.odom, indices)
        reference = self._matching_reference(indices)
        stamps = np.array(sorted(odom), dtype=np.int64)
        steps = np.rint(stamps / self.dt_ns).astype(np.int64)
        on_grid = np.abs(stamps - steps * self.dt_ns) <= GRID_TOLERANCE_NS
        stamps = stamps[on_grid]  # drop control substeps between samples
        samples = self.assembler()
        for stamp in stamps:
            samples.add_truth(int(stamp), *self.odom.pose[odom[int(stamp)]])
            if int(stamp) in reference:
                samples.add_reference(int(stamp), *self.reference.pose[reference[int(stamp)]])
        return samples, stamps

    def _incomplete(self, samples: EpisodeSamples, stamps: np.ndarray) -> str:
        """Say why the episode's poses cannot be scored ('' if they can)."""
        if stamps.size == 0:
            return f'no {ODOM_TOPIC} stamp is a multiple of dt = {self.dt:g} s'
        if not samples.have['truth'][0]:
            return f'starts at t = {stamps[0] / 1e9:g} s, not at 0'
        if samples.missing(None, ('truth', 'reference')) == 0:
            return ''
        usable = samples.leading(('truth',))
        paired = samples.leading(('truth', 'reference'))
        if paired < usable:
            return f'no {REFERENCE_TOPIC} at t = {stamps[paired] / 1e9:g} s'
        if usable < stamps.size:
            return f'missing {ODOM_TOPIC} samples after t = {(usable - 1) * self.dt:g} s'
        return f'ends at t = {(paired - 1) * self.dt:g} s before t_end = {self.t_end:g} s'

    def episode(self, number: int) -> tuple[RecordedEpisode | None, str]:
        """Return episode ``number`` (0-based) or ``None`` and why it is incomplete."""
        samples, stamps = self._poses(number)
        why = self._incomplete(samples, stamps)
        if why:
            return None, why
        paired = samples.leading(('truth', 'reference'))
        traces = _traces(samples, paired)
        indices = self.odom_episodes[number]
        following = (int(self.odom.log_time[self.odom_episodes[number + 1][0]])
                     if number + 1 < len(self.odom_episodes) else None)
        episode = RecordedEpisode(
            traces=traces, metrics={}, dt=self.dt, t_end=self.t_end, index=number + 1,
            count=len(self.odom_episodes), timing_source=self.timing_source,
            log_span=(int(self.odom.log_time[indices[0]]), int(self.odom.log_time[indices[-1]])),
            next_log_time=following)
        if self.recording.count(TORQUE_TOPIC):
            episode.torques = episode_torques(self, episode)
        episode.metrics = self._metrics(episode, samples)
        return episode, ''

    def _metrics(self, episode: RecordedEpisode, samples: EpisodeSamples) -> dict:
        """Return the metrics of an episode's traces, with the recorded torques and ``e_d``."""
        traces = episode.traces
        n = traces['t'].size
        self._add_applied_torques(episode, samples)
        torques = samples.values('torques', samples.needed(None)['torques'])
        if samples.needed(None)['torques'] == 0:
            torques = np.zeros((0, 2))
        distance_error = None
        if self.recording.count(ERROR_TOPIC):
            self._add_distance_errors(episode, samples)
            distance_error = samples.values('distance_error', n)
            if distance_error is None:  # the last, diverged sample may have no answer
                distance_error = samples.values('distance_error', n - 1)
                if distance_error is not None:
                    distance_error = np.append(distance_error, np.nan)
        if distance_error is None:
            distance_error = traces['e_d']
        errors = np.column_stack([traces['e_x'], traces['e_y'], traces['e_theta']])
        record = samples.score(errors, traces['theta'], distance_error, torques)
        if torques is None:
            for key in EFFORT_KEYS + ('effort_cost',):
                record[key] = None
        return record

    def _add_applied_torques(self, episode: RecordedEpisode, samples: EpisodeSamples) -> None:
        """Add the torques applied: ``/joint_states`` efforts, else the clipped commands."""
        if self.recording.count(JOINT_STATES_TOPIC):
            efforts = self.recording.values[JOINT_STATES_TOPIC]
            for _, stamp, values in episode_messages(self, episode, efforts):
                if values is not None:
                    samples.add_torques(stamp, *values)
        elif episode.torques is not None:
            tau_max = self.scenario.robot.tau_max if self.scenario is not None else 0.0
            t, right, left = episode.torques
            for time, tau_right, tau_left in zip(t, right, left):
                samples.add_torques(int(round(time * 1e9)), limit_torque(tau_right, tau_max),
                                    limit_torque(tau_left, tau_max))

    def _add_distance_errors(self, episode: RecordedEpisode, samples: EpisodeSamples) -> None:
        """Add the controller's ``e_d`` of ``/tracking_error``, by stamp."""
        for _, stamp, values in episode_messages(self, episode,
                                                 self.recording.values[ERROR_TOPIC]):
            if stamp is not None and values is not None:
                samples.add_distance_error(stamp, values[0])

    def last_complete(self) -> RecordedEpisode:
        """Return the last complete episode; raise ``RecordError`` if there is none."""
        reasons = []
        for number in reversed(range(len(self.odom_episodes))):
            episode, why = self.episode(number)
            if episode is not None:
                if reasons:
                    self.warnings.append(
                        f'{self.recording.path}: the last episode is incomplete ({reasons[0]});'
                        f' using episode {episode.index} of {episode.count}')
                return episode
            reasons.append(why)
        raise RecordError(f'{self.recording.path}: no complete episode in {ODOM_TOPIC} and '
                          f'{REFERENCE_TOPIC} (last one: {reasons[0]})')


def _traces(samples: EpisodeSamples, count: int) -> dict[str, np.ndarray]:
    """Return the first ``count`` samples' poses, references, recomputed errors and ``t``."""
    columns = ((samples.truth, ('x', 'y', 'theta')),
               (samples.reference, ('x_d', 'y_d', 'theta_d')),
               (samples.errors, ('e_x', 'e_y', 'e_theta', 'e_d')))
    traces = {name: table[:count, i].copy() for table, names in columns
              for i, name in enumerate(names)}
    traces['t'] = np.arange(count) * samples.dt
    return traces


def episode_messages(extractor: EpisodeExtractor, episode: RecordedEpisode,
                     messages: StampedValues) -> Iterator[tuple[int, int | None, tuple | None]]:
    """
    Yield ``(log_time, stamp, values)`` for the messages of a topic that belong to ``episode``.

    By stamp, not by arrival: the topic's stamped messages split into runs where the stamp
    goes back (a reset), as ``/odom``'s do, and the run whose median receive time falls in the
    episode's window (its first ``/odom`` received, to the next episode's) is the episode's,
    so a sample that arrived before the episode's first ``/odom`` still counts. Messages
    without a stamp are taken by receive time, stamp None.
    """
    first = extractor.odom.log_time[extractor.odom_episodes[episode.index - 1][0]]
    end = episode.next_log_time

    def inside(log_time: float) -> bool:
        return first <= log_time and (end is None or log_time < end)

    stamped = []
    for item in zip(messages.log_time, messages.stamp, messages.values):
        if item[1] is not None:
            stamped.append(item)
        elif inside(item[0]):
            yield item
    for run in split_episodes(np.array([stamp for _, stamp, _ in stamped], dtype=np.int64)):
        if inside(float(np.median([stamped[i][0] for i in run]))):
            for i in run:
                yield stamped[i]


def episode_torques(extractor: EpisodeExtractor, episode: RecordedEpisode
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return ``(t, tau_right, tau_left)`` of the episode from ``/wheel_torques``.

    The episode's messages (``episode_messages``: by their ``t_ns:`` layout stamps, else
    received during it) count; each is placed at its stamp, or, without one, at the stamp of
    the latest ``/odom`` received before it. Elements are
    found by their labels ``tau_right``, ``tau_left``, else taken as ``data[0]``, ``data[1]``.
    """
    odom = extractor.odom
    indices = extractor.odom_episodes[episode.index - 1]
    log_times = odom.log_time[indices]
    stamps = odom.stamp[indices]
    t, right, left = [], [], []
    for log_time, stamp, values in episode_messages(extractor, episode,
                                                    extractor.recording.values[TORQUE_TOPIC]):
        if values is None:
            continue
        if stamp is None:
            position = int(np.searchsorted(log_times, log_time, side='right')) - 1
            stamp = int(stamps[max(position, 0)])
        t.append(stamp / 1e9)
        right.append(values[0])
        left.append(values[1])
    order = np.argsort(np.array(t), kind='stable')
    return np.array(t)[order], np.array(right)[order], np.array(left)[order]


def replay_record(episode: RecordedEpisode, source: str | Path) -> dict:
    """Return the ``replay --json`` object: the metrics, ``samples`` and ``source``."""
    record = dict(episode.metrics)
    record.update({'samples': episode.samples, 'source': str(source),
                   'episode': episode.index, 'episodes': episode.count})
    return record


def replay_metrics(path: str | Path) -> dict:
    """Recompute the ``replay --json`` object of the file at ``path`` (one pass, no rclpy)."""
    extractor = EpisodeExtractor(read_samples(RecordReader(path)))
    return replay_record(extractor.last_complete(), path)


def progress_curve(recording: RecordedSamples) -> dict[str, np.ndarray]:
    """
    Return ``iteration``, ``evaluations`` and ``best_cost`` arrays from ``/tuner/progress``.

    The messages are ``std_msgs/msg/Float64MultiArray``; values are found by their layout
    labels (one comma-separated dim or one label per dim), else taken as the first three
    values ``[iteration, evaluations, best_cost]``. Messages of another shape are skipped.
    """
    return {name: recording.progress[:, i] for i, name in enumerate(PROGRESS_LABELS)}
