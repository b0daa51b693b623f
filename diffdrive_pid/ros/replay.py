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
``null``. ``dt``, ``t_end`` and the
distance-error mode come from the ``diffdrive_pid.run`` metadata's scenario when the file has
one; otherwise ``dt`` is the stamp spacing and ``t_end`` the last stamp of the longest episode.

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
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import sys
import time
from typing import Any, Callable, Sequence

from diffdrive_pid.core.control import distance_error_mode, tracking_errors
from diffdrive_pid.core.errors import EXIT_INTERRUPTED, RunFailure, UsageError
from diffdrive_pid.core.metrics import (DIVERGED_COST, EFFORT_KEYS, metrics_from_traces,
                                        sample_diverged)
from diffdrive_pid.core.model import limit_torque
from diffdrive_pid.core.scenario import Scenario, scenario_from_dict
from diffdrive_pid.ros.mcap_ros2 import (McapReader, message_class, RecordError, sim_time_ns,
                                         stamp_kind)
from diffdrive_pid.ros.messages import (MessageError, PROGRESS_TOPIC, read_pose,
                                        read_wheel_efforts, STAMP_PREFIX, STREAM_QOS)
from diffdrive_pid.ros.recorder import RUN_METADATA
from diffdrive_pid.tuning.stop import StopSignals
import numpy as np

ODOM_TOPIC = '/odom'
GROUND_TRUTH_TOPIC = '/simulator/ground_truth'
JOINT_STATES_TOPIC = '/joint_states'
ERROR_TOPIC = '/tracking_error'
REFERENCE_TOPIC = '/reference'
TORQUE_TOPIC = '/wheel_torques'
PATH_TOPIC = '/reference_path'
CLOCK_TOPIC = '/clock'
PROGRESS_LABELS = ('iteration', 'evaluations', 'best_cost')
GRID_TOLERANCE_NS = 1000


POSE_TYPES = ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseStamped')


@dataclass
class PoseSamples:
    """Stamped planar poses of one topic, in file order."""

    log_time: np.ndarray  # int64 ns
    stamp: np.ndarray  # int64 ns
    pose: np.ndarray  # (n, 3): x, y, yaw


def pose_samples(reader: McapReader, topic: str) -> PoseSamples:
    """Read ``(stamp, x, y, yaw)`` of an Odometry or PoseStamped ``topic``."""
    for channel in reader.channels.values():
        if channel.topic == topic and channel.type_name not in POSE_TYPES:
            raise RecordError(f'{reader.path}: {topic} holds {channel.type_name}, not '
                              f'{" or ".join(POSE_TYPES)}')
    log_time, stamp, pose = [], [], []
    for item in reader.messages([topic]):
        stamp_value, x, y, yaw = read_pose(item.message)
        log_time.append(item.log_time)
        stamp.append(stamp_value)
        pose.append((x, y, yaw))
    return PoseSamples(np.array(log_time, dtype=np.int64), np.array(stamp, dtype=np.int64),
                       np.array(pose, dtype=float).reshape(-1, 3))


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


def run_scenario(reader: McapReader) -> Scenario | None:
    """Return the scenario of the file's ``diffdrive_pid.run`` metadata, if it has one."""
    record = reader.metadata.get(RUN_METADATA)
    if not record or 'scenario' not in record:
        return None
    try:  # untrusted text: any JSON, nested as deep as it likes
        return scenario_from_dict(json.loads(record['scenario']))
    except RecursionError:
        raise RecordError(f'{reader.path}: invalid scenario in the {RUN_METADATA} metadata: '
                          'JSON nested too deeply') from None
    except (ValueError, UsageError) as error:
        raise RecordError(f'{reader.path}: invalid scenario in the {RUN_METADATA} metadata: '
                          f'{str(error)[:200]}') from None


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

    @property
    def samples(self) -> int:
        """Count the samples the metrics were computed from."""
        return int(self.traces['t'].size)


class EpisodeExtractor:
    """Pair ``/odom`` with ``/reference`` episodes of a file and recompute their metrics."""

    def __init__(self, reader: McapReader, odom_topic: str | None = None,
                 reference_topic: str = REFERENCE_TOPIC) -> None:
        if odom_topic is None:
            odom_topic = (GROUND_TRUTH_TOPIC if reader.message_counts.get(GROUND_TRUTH_TOPIC)
                          else ODOM_TOPIC)
        self.odom_topic = odom_topic
        reader.require_topics([odom_topic, reference_topic])
        self.reader = reader
        self.scenario = run_scenario(reader)
        self.odom = pose_samples(reader, odom_topic)
        self.reference = pose_samples(reader, reference_topic)
        self.odom_episodes = split_episodes(self.odom.stamp)
        self.reference_episodes = split_episodes(self.reference.stamp)
        self.warnings: list[str] = []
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
            raise RecordError(f'{self.reader.path}: {ODOM_TOPIC} has too few samples for an '
                              'episode')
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

    def episode(self, number: int) -> tuple[RecordedEpisode | None, str]:
        """Return episode ``number`` (0-based) or ``None`` and why it is incomplete."""
        indices = self.odom_episodes[number]
        odom = _last_per_stamp(self.odom, indices)
        reference = self._matching_reference(indices)
        stamps = np.array(sorted(odom), dtype=np.int64)
        steps = np.rint(stamps / self.dt_ns).astype(np.int64)
        on_grid = np.abs(stamps - steps * self.dt_ns) <= GRID_TOLERANCE_NS
        stamps, steps = stamps[on_grid], steps[on_grid]  # drop control substeps between samples
        if stamps.size == 0:
            return None, f'no {ODOM_TOPIC} stamp is a multiple of dt = {self.dt:g} s'
        if steps[0] != 0:
            return None, f'starts at t = {stamps[0] / 1e9:g} s, not at 0'
        contiguous = np.flatnonzero(steps != np.arange(steps.size))
        usable = steps.size if contiguous.size == 0 else int(contiguous[0])
        usable = min(usable, self.n_samples)
        paired = 0
        while paired < usable and int(stamps[paired]) in reference:
            paired += 1
        rows = [odom[int(s)] for s in stamps[:paired]]
        refs = [reference[int(s)] for s in stamps[:paired]]
        pose = self.odom.pose[rows].reshape(-1, 3)
        desired = self.reference.pose[refs].reshape(-1, 3)
        traces = self._errors(pose, desired)
        traces['t'] = steps[:paired] * self.dt
        diverged = any(sample_diverged(traces['e_x'][k], traces['e_y'][k], traces['e_theta'][k])
                       for k in range(paired))
        if paired < self.n_samples and not diverged:
            if paired < usable:
                why = f'no {REFERENCE_TOPIC} at t = {stamps[paired] / 1e9:g} s'
            elif usable < steps.size:
                why = f'missing {ODOM_TOPIC} samples after t = {(usable - 1) * self.dt:g} s'
            else:
                why = f'ends at t = {(paired - 1) * self.dt:g} s before t_end = {self.t_end:g} s'
            return None, why
        following = (int(self.odom.log_time[self.odom_episodes[number + 1][0]])
                     if number + 1 < len(self.odom_episodes) else None)
        episode = RecordedEpisode(
            traces=traces, metrics={}, dt=self.dt, t_end=self.t_end, index=number + 1,
            count=len(self.odom_episodes), timing_source=self.timing_source,
            log_span=(int(self.odom.log_time[indices[0]]), int(self.odom.log_time[indices[-1]])),
            next_log_time=following)
        episode.metrics = self._metrics(episode)
        return episode, ''

    def _metrics(self, episode: RecordedEpisode) -> dict:
        """Return the metrics of an episode's traces, with the recorded torques and ``e_d``."""
        traces = episode.traces
        n = traces['t'].size
        diverged_at = next((k for k in range(n) if sample_diverged(
            traces['e_x'][k], traces['e_y'][k], traces['e_theta'][k])), None)
        used = n if diverged_at is None else diverged_at  # samples before the divergence
        scenario = self.scenario or Scenario()
        substeps = scenario.sampling.substeps if self.scenario is not None else 1
        torques = applied_torques(self.reader, episode, self, self.dt / substeps,
                                  max(used - (diverged_at is None), 0) * substeps)
        distance_error = controller_distance_errors(self.reader, episode, self, self.dt, n)
        if distance_error is None:
            distance_error = traces['e_d']
        record = metrics_from_traces(traces['e_x'], traces['e_y'], traces['e_theta'],
                                     traces['theta'], self.dt, self.t_end, distance_error,
                                     torques, scenario.saturation_limit,
                                     scenario.cost.effort_weight,
                                     scenario.cost.smoothness_weight)
        if torques is None:
            for key in EFFORT_KEYS + ('effort_cost',):
                record[key] = None
        return record

    def _errors(self, pose: np.ndarray, desired: np.ndarray) -> dict[str, np.ndarray]:
        mode = distance_error_mode(self.mode)
        errors = np.array([tracking_errors(p[0], p[1], p[2], d[0], d[1], d[2], mode)
                           for p, d in zip(pose, desired)], dtype=float).reshape(-1, 4)
        return {'x': pose[:, 0].copy(), 'y': pose[:, 1].copy(), 'theta': pose[:, 2].copy(),
                'x_d': desired[:, 0].copy(), 'y_d': desired[:, 1].copy(),
                'theta_d': desired[:, 2].copy(), 'e_x': errors[:, 0].copy(),
                'e_y': errors[:, 1].copy(), 'e_theta': errors[:, 2].copy(),
                'e_d': errors[:, 3].copy()}

    def last_complete(self) -> RecordedEpisode:
        """Return the last complete episode; raise ``RecordError`` if there is none."""
        reasons = []
        for number in reversed(range(len(self.odom_episodes))):
            episode, why = self.episode(number)
            if episode is not None:
                if reasons:
                    self.warnings.append(
                        f'{self.reader.path}: the last episode is incomplete ({reasons[0]}); '
                        f'using episode {episode.index} of {episode.count}')
                return episode
            reasons.append(why)
        raise RecordError(f'{self.reader.path}: no complete episode in {ODOM_TOPIC} and '
                          f'{REFERENCE_TOPIC} (last one: {reasons[0]})')


def replay_record(episode: RecordedEpisode, source: str | Path) -> dict:
    """Return the ``replay --json`` object: the metrics, ``samples`` and ``source``."""
    record = dict(episode.metrics)
    record.update({'samples': episode.samples, 'source': str(source),
                   'episode': episode.index, 'episodes': episode.count})
    return record


def replay_metrics(path: str | Path) -> dict:
    """Recompute the ``replay --json`` object of the file at ``path``."""
    reader = McapReader(path)
    return replay_record(EpisodeExtractor(reader).last_complete(), path)


def progress_curve(reader: McapReader, topic: str = PROGRESS_TOPIC) -> dict[str, np.ndarray]:
    """
    Return ``iteration``, ``evaluations`` and ``best_cost`` arrays from ``/tuner/progress``.

    The messages are ``std_msgs/msg/Float64MultiArray``; values are found by their layout
    labels (one comma-separated dim or one label per dim), else taken as the first three
    values ``[iteration, evaluations, best_cost]``. Messages of another shape are skipped.
    """
    rows = []
    for item in reader.messages([topic]):
        data = list(getattr(item.message, 'data', []))
        labels, _ = _labelled(item.message)
        if all(name in labels for name in PROGRESS_LABELS) and len(data) >= len(labels):
            rows.append([data[labels.index(name)] for name in PROGRESS_LABELS])
        elif len(data) >= len(PROGRESS_LABELS):
            rows.append(data[:len(PROGRESS_LABELS)])
    table = np.array(rows, dtype=float).reshape(-1, len(PROGRESS_LABELS))
    return {name: table[:, i] for i, name in enumerate(PROGRESS_LABELS)}


def _labelled(message: Any) -> tuple[list[str], int | None]:
    """Return the element labels and the ``t_ns:`` stamp of a labelled MultiArray."""
    labels, stamp = [], None
    for dim in getattr(getattr(message, 'layout', None), 'dim', []):
        if dim.label.startswith(STAMP_PREFIX):
            try:
                stamp = int(dim.label[len(STAMP_PREFIX):])
            except ValueError:
                stamp = None
        elif not labels:
            labels = [label.strip() for label in dim.label.split(',')]
    return labels, stamp


def episode_torques(reader: McapReader, episode: RecordedEpisode,
                    extractor: EpisodeExtractor, topic: str = TORQUE_TOPIC
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return ``(t, tau_right, tau_left)`` of the episode from ``/wheel_torques``.

    The episode's messages (``_episode_messages``: by their ``t_ns:`` layout stamps, else
    received during it) count; each is placed at its stamp, or, without one, at the stamp of
    the latest ``/odom`` received before it. Elements are
    found by their labels ``tau_right``, ``tau_left``, else taken as ``data[0]``, ``data[1]``.
    """
    odom = extractor.odom
    indices = extractor.odom_episodes[episode.index - 1]
    log_times = odom.log_time[indices]
    stamps = odom.stamp[indices]
    t, right, left = [], [], []
    for item, stamp in _episode_messages(reader, episode, extractor, topic, _layout_stamp):
        data = list(getattr(item.message, 'data', []))
        labels, _ = _labelled(item.message)
        if 'tau_right' in labels and 'tau_left' in labels and len(data) >= len(labels):
            values = data[labels.index('tau_right')], data[labels.index('tau_left')]
        elif len(data) >= 2:
            values = data[0], data[1]
        else:
            continue
        if stamp is None:
            position = int(np.searchsorted(log_times, item.log_time, side='right')) - 1
            stamp = int(stamps[max(position, 0)])
        t.append(stamp / 1e9)
        right.append(values[0])
        left.append(values[1])
    order = np.argsort(np.array(t), kind='stable')
    return np.array(t)[order], np.array(right)[order], np.array(left)[order]


def _episode_messages(reader: McapReader, episode: RecordedEpisode,
                      extractor: EpisodeExtractor, topic: str,
                      stamp_of: Callable[[Any], int | None]):
    """
    Yield ``(item, stamp)`` for the messages of ``topic`` that belong to ``episode``.

    By stamp, not by arrival: the topic's stamped messages split into runs where the stamp
    goes back (a reset), as ``/odom``'s do, and the run whose median receive time falls in the
    episode's window (its first ``/odom`` received, to the next episode's) is the episode's,
    so a sample that arrived before the episode's first ``/odom`` still counts. Messages
    without a stamp (``stamp_of`` gives None) are taken by receive time, stamp None.
    """
    indices = extractor.odom_episodes[episode.index - 1]
    first = extractor.odom.log_time[indices[0]]
    end = episode.next_log_time

    def inside(log_time: float) -> bool:
        return first <= log_time and (end is None or log_time < end)

    stamped = []
    for item in reader.messages([topic]):
        stamp = stamp_of(item)
        if stamp is not None:
            stamped.append((item, stamp))
        elif inside(item.log_time):
            yield item, None
    for run in split_episodes(np.array([stamp for _, stamp in stamped], dtype=np.int64)):
        if inside(float(np.median([stamped[i][0].log_time for i in run]))):
            for i in run:
                yield stamped[i]


def _layout_stamp(item: Any) -> int | None:
    return _labelled(item.message)[1]


def _effort_stamp(item: Any) -> int | None:
    try:
        return read_wheel_efforts(item.message)[0]
    except MessageError:
        return None


def _on_grid(stamps: Sequence[int], values: Sequence, period: float,
             count: int) -> np.ndarray | None:
    """Values at the steps ``0 .. count - 1`` of ``period`` (the last per stamp), or None."""
    period_ns = period * 1e9
    table: dict[int, Any] = {}
    for stamp, value in zip(stamps, values):
        step = int(round(stamp / period_ns))
        if abs(stamp - step * period_ns) <= GRID_TOLERANCE_NS and 0 <= step < count:
            table[step] = value
    if len(table) < count:
        return None
    return np.array([table[step] for step in range(count)], dtype=float)


def applied_torques(reader: McapReader, episode: RecordedEpisode, extractor: EpisodeExtractor,
                    period: float, count: int) -> np.ndarray | None:
    """
    Return the torques the plant applied over the first ``count`` control steps (count, 2).

    From ``/joint_states`` efforts when recorded, else ``/wheel_torques`` clipped to the
    scenario's ``robot.tau_max``; ``None`` when a step is missing.
    """
    if count == 0:
        return np.zeros((0, 2))
    if reader.message_counts.get(JOINT_STATES_TOPIC):
        stamps, values = [], []
        for item, _ in _episode_messages(reader, episode, extractor, JOINT_STATES_TOPIC,
                                         _effort_stamp):
            try:
                stamp, right, left = read_wheel_efforts(item.message)
            except MessageError:
                continue
            stamps.append(stamp)
            values.append((right, left))
        return _on_grid(stamps, values, period, count)
    if not reader.message_counts.get(TORQUE_TOPIC):
        return None
    t, right, left = episode_torques(reader, episode, extractor)
    tau_max = extractor.scenario.robot.tau_max if extractor.scenario is not None else 0.0
    values = [(limit_torque(r, tau_max), limit_torque(l_, tau_max)) for r, l_ in zip(right, left)]
    return _on_grid([int(round(x * 1e9)) for x in t], values, period, count)


def controller_distance_errors(reader: McapReader, episode: RecordedEpisode,
                               extractor: EpisodeExtractor, dt: float,
                               count: int) -> np.ndarray | None:
    """Return the controller's ``e_d`` of the first ``count`` samples, or None."""
    if not reader.message_counts.get(ERROR_TOPIC):
        return None
    stamps, values = [], []
    for item, _ in _episode_messages(reader, episode, extractor, ERROR_TOPIC, _layout_stamp):
        labels, stamp = _labelled(item.message)
        data = list(getattr(item.message, 'data', []))
        if stamp is None or 'ed' not in labels or len(data) < len(labels):
            continue
        stamps.append(stamp)
        values.append(data[labels.index('ed')])
    table = _on_grid(stamps, values, dt, count)
    if table is None:  # the last, diverged sample may have no answer: the others suffice
        table = _on_grid(stamps, values, dt, count - 1)
        table = None if table is None else np.append(table, np.nan)
    return table


def reference_path(reader: McapReader, topic: str = PATH_TOPIC) -> np.ndarray | None:
    """Return the (n, 2) points of the last ``/reference_path`` message, if any."""
    if not reader.message_counts.get(topic):
        return None
    last = None
    for item in reader.messages([topic]):
        last = item.message
    points = [(p.pose.position.x, p.pose.position.y) for p in getattr(last, 'poses', [])]
    return np.array(points, dtype=float).reshape(-1, 2) if points else None


def write_plots(reader: McapReader, extractor: EpisodeExtractor, episode: RecordedEpisode,
                directory: str | Path) -> list[Path]:
    """Write the path, error, torque and (if recorded) convergence PNGs into ``directory``."""
    from diffdrive_pid.experiments import plots
    directory = Path(directory)
    traces = episode.traces
    label = f'episode {episode.index}'
    path = reference_path(reader)
    reference = ((path[:, 0], path[:, 1]) if path is not None
                 else (traces['x_d'], traces['y_d']))
    written = [plots.path_figure(directory / 'path.png', reference,
                                 {'robot': (traces['x'], traces['y'])},
                                 title=f'Path and reference ({label})')]
    for key, symbol, unit, name in (('e_x', 'e_x', 'm', 'error_x.png'),
                                    ('e_y', 'e_y', 'm', 'error_y.png'),
                                    ('e_theta', r'e_\theta', 'rad', 'error_theta.png')):
        written.append(plots.error_figure(directory / name, {label: (traces['t'], traces[key])},
                                          ylabel=f'${symbol}$ [{unit}]',
                                          title=f'${symbol}$ against time ({label})'))
    if reader.message_counts.get(TORQUE_TOPIC):
        t, right, left = episode_torques(reader, episode, extractor)
        if t.size:
            written.append(plots.torque_figure(directory / 'wheel_torques.png', t, right, left,
                                               title=f'Wheel torques ({label})'))
    if reader.message_counts.get(PROGRESS_TOPIC):
        curve = progress_curve(reader)
        if curve['evaluations'].size:
            written.append(plots.convergence_figure(
                directory / 'convergence.png',
                {'best so far': (curve['evaluations'], curve['best_cost'])},
                cap=DIVERGED_COST, title='Tuner convergence'))
    return written


# --- republishing ----------------------------------------------------------------------------

def play_times(reader: McapReader) -> list[tuple[int, Any]]:
    """
    Return ``(play time ns, message)`` in file order, on a monotonic time line.

    With ``/clock`` in the file the line is sim time (each message's own sim time, see
    ``mcap_ros2.stamp_kind``; messages without one at the latest sim time before them);
    without it, log time. A time going back (a reset) continues the line.
    """
    sim_time = bool(reader.message_counts.get(CLOCK_TOPIC))
    kinds = {c.topic: stamp_kind(c.type_name) if c.type_name else None
             for c in reader.channels.values()}
    out = []
    offset = 0
    last = None
    latest_stamp = None
    for item in reader.messages(deserialize=False):
        if sim_time:
            stamp = sim_time_ns(kinds.get(item.topic), item.data)
            if stamp is not None:
                latest_stamp = stamp
            if latest_stamp is None:
                continue  # nothing stamped yet: no sim time to place it at
            moment = latest_stamp
        else:
            moment = item.log_time
        if last is not None and moment + offset < last:
            offset = last - moment
        last = moment + offset
        out.append((last, item))
    return out


def player_qos(offer):
    """
    Return the QoS to republish a recorded offer with: the offer, its history deep enough.

    A player sends faster than the recorded publisher did (``--rate``, bursts after a slow
    start): a volatile keep-last writer overwrites the messages a subscriber has not yet
    acknowledged once more than ``depth`` are in flight, and a reliable subscriber then
    gets a gap, not the messages (measured: the recorded keep-last 10 lost blocks of
    samples at ``--rate 25`` and ``500``). The depth does not take part in QoS matching, so
    the player keeps at least ``STREAM_QOS.depth`` of them. A transient-local offer keeps its
    own depth: that is how many a late subscriber is meant to get.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy

    if (offer.history == HistoryPolicy.KEEP_LAST
            and offer.durability != DurabilityPolicy.TRANSIENT_LOCAL):
        offer.depth = max(int(offer.depth), STREAM_QOS.depth)
    return offer


# A sample lost on the way (a full receive buffer) comes again only when the subscriber
# answers the publisher's next heartbeat, up to Fast DDS's 3 s heartbeat period later;
# destroying the publisher before then loses it for good (measured: a 2 s wait lost samples
# at --rate 25 and more often at --rate 500).
ACK_TIMEOUT_S = 10.0


def wait_for_acknowledgements(publishers, timeout_s: float) -> list[str]:
    """Wait until every reliable subscriber has every message; return the topics short."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    short = []
    for publisher in publishers:
        left = max(0.0, deadline - time.monotonic())
        if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            short.append(publisher.topic_name)
    return short


def republish(reader: McapReader, rate: float, wait_for_subscribers: bool,
              stop: StopSignals, ros_args: Sequence[str]) -> int:
    """Publish the file's messages on their topics at ``rate`` times their recorded pace."""
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    schedule = play_times(reader)
    rclpy.init(args=['replay'] + list(ros_args), signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node('replay')
        publishers = {}
        for channel in reader.channels.values():
            if not reader.message_counts.get(channel.topic) or channel.topic in publishers:
                continue
            offers = channel.qos_profiles
            qos = player_qos(offers[0]) if offers else STREAM_QOS
            publishers[channel.topic] = node.create_publisher(
                message_class(channel.type_name), channel.topic, qos)
        clock_publisher = None
        if CLOCK_TOPIC not in publishers:
            clock_publisher = node.create_publisher(Clock, CLOCK_TOPIC, 10)
        if wait_for_subscribers:
            deadline = time.monotonic() + 10.0
            while (not stop.requested and time.monotonic() < deadline
                   and any(p.get_subscription_count() == 0 for p in publishers.values())):
                time.sleep(0.01)
        start_wall = time.monotonic()
        first = schedule[0][0] if schedule else 0
        for moment, item in schedule:
            due = start_wall + (moment - first) / 1e9 / rate
            while not stop.requested:
                remaining = due - time.monotonic()
                if remaining <= 0:
                    break
                time.sleep(min(remaining, 0.05))
            if stop.requested:
                print('replay: stopped', file=sys.stderr)
                return EXIT_INTERRUPTED
            if clock_publisher is not None:
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(item.log_time, 1_000_000_000)
                clock_publisher.publish(clock)
            publishers[item.topic].publish(item.data)
        unacknowledged = wait_for_acknowledgements(publishers.values(), ACK_TIMEOUT_S)
        if unacknowledged:
            raise RunFailure(f'a reliable subscriber of {", ".join(unacknowledged)} did not '
                             f'acknowledge every message within {ACK_TIMEOUT_S:g} s of the end')
        print(f'replay: republished {len(schedule)} messages on {len(publishers)} topics',
              file=sys.stderr)
        node.destroy_node()
    finally:
        if rclpy.ok():
            rclpy.shutdown()
    return 0
