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
One episode's stamped samples -> its scored episode: the graph client's and replay's assembler.

Samples are placed by their stamps (``records.stamps.step_index``), never by the order they
arrived in: the true pose and the reference of each sample give the errors the metrics use
(``core.control.tracking_errors``); the controller's ``e_d`` (``/tracking_error``) gives the
distance-error sign changes; the torques the plant applied over each control step (the
``/joint_states`` efforts) the effort metrics. ``core.metrics.metrics_from_traces`` scores them,
the cross-track metrics and the ``outcome`` (the scenario's ``cost.*`` thresholds) included.
"""

from __future__ import annotations

from typing import Sequence

from diffdrive_pid.core.control import cross_track_error, distance_error_mode, tracking_errors
from diffdrive_pid.core.metrics import metrics_from_traces, sample_diverged
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.records.names import RECORDED
from diffdrive_pid.records.stamps import quaternion_to_yaw, step_index, yaw_to_quaternion
import numpy as np

MISSING_TOPICS = {'truth': RECORDED['ground_truth'], 'reference': RECORDED['reference'],
                  'distance_error': RECORDED['tracking_error'],
                  'torques': RECORDED['joint_states']}


class EpisodeSamples:
    """
    The samples of one episode as they arrive, by sample (or control step) index.

    ``scenario`` gives the timing, the distance-error mode and the cost's weights; ``dt``,
    ``t_end``, ``substeps`` and ``distance_error`` override its values (a recording without
    its scenario). ``tolerance_ns``: how far off the grid a stamp may be (0: exactly on it).
    ``from_start`` (a live graph): a kind's samples count from its first stamp 0 on, so that
    messages of the previous episode still in flight are ignored. ``abort_beyond`` (m): the
    first sample whose cross-track error passes it is noted (``aborted_at``), for a client that
    ends the episode there (``aborted``).
    """

    def __init__(self, scenario: Scenario, *, dt: float | None = None,
                 t_end: float | None = None, substeps: int | None = None,
                 distance_error: str | None = None, tolerance_ns: int = 0,
                 from_start: bool = True, abort_beyond: float | None = None) -> None:
        self.scenario = scenario
        self.abort_beyond = abort_beyond
        self.aborted_at: int | None = None
        self.aborted_cross_track = 0.0
        self.dt = scenario.sampling.dt if dt is None else dt
        self.substeps = scenario.sampling.substeps if substeps is None else substeps
        self.control_dt = scenario.control_dt if dt is None and substeps is None \
            else self.dt / self.substeps
        self.t_end = scenario.trajectory.t_end if t_end is None else t_end
        self.mode = distance_error_mode(scenario.distance_error if distance_error is None
                                        else distance_error)
        n_steps = scenario.n_steps if dt is None and t_end is None \
            else int(round(self.t_end / self.dt))
        self.n = n_steps + 1
        self.n_applied = n_steps * self.substeps
        self.tolerance_ns = tolerance_ns
        self.truth = np.full((self.n, 3), np.nan)
        self.reference = np.full((self.n, 3), np.nan)
        self.distance_error = np.full(self.n, np.nan)
        self.errors = np.full((self.n, 4), np.nan)  # from truth and reference, once both came
        self.torques = np.full((max(self.n_applied, 1), 2), np.nan)
        self.have = {name: np.zeros(size, dtype=bool) for name, size in (
            ('truth', self.n), ('reference', self.n), ('distance_error', self.n),
            ('torques', max(self.n_applied, 1)))}
        self.from_start = from_start
        self.open = dict.fromkeys(self.have, not from_start)
        self.received = 0
        self.diverged_at: int | None = None
        self.number: int | None = None
        self.notes: dict[str, str] = {}  # topic: the first non-finite value received on it
        self.filled = {'reference': 0, 'distance_error': 0}  # by fill_late (real time)

    def _index(self, kind: str, stamp: int) -> int | None:
        # Messages of the previous episode still in flight come before this one's t = 0; on a
        # live graph a later t = 0 after later samples is an episode started again (a reset
        # whose answer was lost and that was sent again): the kind starts over from it.
        if stamp == 0 and self.from_start and self.have[kind][1:].any():
            self._restart(kind)
        self.open[kind] = self.open[kind] or stamp == 0
        if not self.open[kind]:
            return None
        if kind == 'torques':
            index = step_index(stamp, self.control_dt, self.tolerance_ns)
            size = self.n_applied
        else:
            index = step_index(stamp, self.dt, self.tolerance_ns)
            size = self.n
        if index is None or index >= size:
            return None
        self.received += not self.have[kind][index]
        self.have[kind][index] = True
        return index

    def _restart(self, kind: str) -> None:
        """Forget what ``kind`` had (a topic delivers in order: the rest is the new episode)."""
        self.received -= int(self.have[kind].sum())
        self.have[kind][:] = False
        if kind == 'truth':
            self.diverged_at = None  # recomputed from the new poses as they come
        self.notes.pop(RECORDED.get(kind, kind), None)

    def _note(self, topic: str, stamp: int, values: Sequence[float]) -> None:
        """Remember the first non-finite ``values`` received on ``topic`` (why it diverged)."""
        if topic not in self.notes and not all(map(np.isfinite, values)):
            shown = ', '.join(repr(float(v)) for v in values)
            self.notes[topic] = f'received non-finite {topic} [{shown}] at t = ' \
                                f'{stamp * 1e-9:.4f} s'

    def add_truth(self, stamp: int, x: float, y: float, theta: float) -> None:
        """Take the true pose of a sample (``/simulator/ground_truth``)."""
        index = self._index('truth', stamp)
        if index is not None:
            self.truth[index] = x, y, theta
            self._check(index)

    def add_reference(self, stamp: int, x: float, y: float, theta: float) -> None:
        """Take the desired pose of a sample (``/reference``)."""
        index = self._index('reference', stamp)
        if index is not None:
            self._note(RECORDED['reference'], stamp, (x, y, theta))
            self.reference[index] = x, y, theta
            self._check(index)

    def add_distance_error(self, stamp: int, distance_error: float,
                           values: Sequence[float] = ()) -> None:
        """Take the controller's ``e_d`` of a sample (of ``values``, its ``/tracking_error``)."""
        index = self._index('distance_error', stamp)
        if index is not None:
            self._note(RECORDED['tracking_error'], stamp, tuple(values) or (distance_error,))
            self.distance_error[index] = distance_error

    def add_torques(self, stamp: int, tau_right: float, tau_left: float) -> None:
        """Take the torques applied over a control step (``/joint_states`` efforts)."""
        index = self._index('torques', stamp)
        if index is not None:
            self._note(f'{RECORDED["joint_states"]} efforts', stamp, (tau_right, tau_left))
            self.torques[index] = tau_right, tau_left

    def _check(self, index: int) -> None:
        """Once a sample has its true pose and its reference: its errors, and divergence."""
        if self.have['truth'][index] and self.have['reference'][index]:
            self.errors[index] = tracking_errors(*self.truth[index], *self.reference[index],
                                                 self.mode)
            error_x, error_y, error_theta, _ = self.errors[index]
            if sample_diverged(error_x, error_y, error_theta) and \
                    (self.diverged_at is None or index < self.diverged_at):
                self.diverged_at = index
            if self.abort_beyond is not None and self.aborted_at is None:
                cross = abs(cross_track_error(error_x, error_y, self.reference[index, 2]))
                if not cross <= self.abort_beyond:
                    self.aborted_at, self.aborted_cross_track = index, float(cross)

    def needed(self, end: dict | None) -> dict[str, int]:
        """
        Return how many leading entries of each kind the metrics need.

        Everything; up to and including the first diverged sample ``k`` (its ``e_d`` and the
        torques from its step on are not used); or, when the simulator ended the episode on a
        non-finite pose at sample ``k``, the ``k`` samples before it (sample ``k`` is NaN) and
        the torques it applied.
        """
        if self.diverged_at is not None:
            k = self.diverged_at
            return {'truth': k + 1, 'reference': k + 1, 'distance_error': k,
                    'torques': k * self.substeps}
        if end is not None and end['reason'] == 'diverged':
            k = min(int(end['sample']), self.n - 1)
            applied = min(k * self.substeps, int(end.get('steps', 0)))
            return {'truth': k, 'reference': k, 'distance_error': k, 'torques': applied}
        return {'truth': self.n, 'reference': self.n, 'distance_error': self.n,
                'torques': self.n_applied}

    def complete(self, end: dict | None) -> bool:
        """Return True when every sample the metrics need has arrived."""
        if self.diverged_at is None and (end is None or end['reason'] != 'diverged'):
            return self.received == 3 * self.n + self.n_applied  # without array scans
        return self.missing(end) == 0

    def missing(self, end: dict | None, kinds: Sequence[str] | None = None) -> int:
        """Count the samples (of ``kinds``, default all) the metrics still wait for."""
        return int(sum(count - self.have[kind][:count].sum()
                       for kind, count in self.needed(end).items()
                       if kinds is None or kind in kinds))

    def leading(self, kinds: Sequence[str]) -> int:
        """Count the leading samples that have every one of ``kinds``."""
        have = np.logical_and.reduce([self.have[kind][:self.n] for kind in kinds])
        absent = np.flatnonzero(~have)
        return int(absent[0]) if absent.size else self.n

    def values(self, kind: str, count: int) -> np.ndarray | None:
        """Return the first ``count`` entries of ``kind``, or ``None`` if one is missing."""
        if not self.have[kind][:count].all():
            return None
        table = {'truth': self.truth, 'reference': self.reference,
                 'distance_error': self.distance_error, 'torques': self.torques}[kind]
        return table[:count].copy()

    def fill_late(self, end: dict | None) -> bool:
        """
        Real time ran late: fill what a late graph skipped, if that is all that is missing.

        When the plant held stale torques (``end['stale_torques'] > 0``), the controller may
        have skipped a step (a newer ``/odom`` came before the ``/reference`` it waited for):
        its ``e_d`` of such a sample is held from the sample before, as its torque was, and a
        ``/reference`` that did not come is the core's table (what the trajectory node sends).
        The true poses and the applied torques must all be there. Each kind fills at most
        ``stale_torques`` samples; returns True when the episode can be scored.
        """
        stale = 0 if end is None else int(end.get('stale_torques', 0))
        needed = self.needed(end)
        absent = {kind: np.flatnonzero(~self.have[kind][:count])
                  for kind, count in needed.items()}
        if not stale or absent['truth'].size or absent['torques'].size or \
                max(absent['reference'].size, absent['distance_error'].size) > stale:
            return False
        if absent['reference'].size:
            table = reference(self.scenario.trajectory, self.scenario.control_times())
            for index in absent['reference']:
                step = index * self.substeps
                yaw = quaternion_to_yaw(*yaw_to_quaternion(table.theta[step]))
                self.reference[index] = table.x[step], table.y[step], yaw
                self.have['reference'][index] = True
                self._check(index)
        for index in absent['distance_error']:
            self.distance_error[index] = self.distance_error[index - 1] if index else 0.0
            self.have['distance_error'][index] = True
        self.filled = {kind: int(absent[kind].size) for kind in ('reference', 'distance_error')}
        self.received += sum(self.filled.values())
        return self.missing(end) == 0

    def missing_detail(self, end: dict | None) -> str:
        """Say which samples are missing: per kind, how many and the first one."""
        parts = []
        for kind, count in self.needed(end).items():
            absent = np.flatnonzero(~self.have[kind][:count])
            if absent.size:
                topic = MISSING_TOPICS[kind]
                unit = 'control step' if kind == 'torques' else 'sample'
                parts.append(f'{absent.size} on {topic} (first: {unit} {absent[0]})')
        return ', '.join(parts)

    def last_time(self) -> float:
        """Return the time of the last sample received (0 if none)."""
        have = np.flatnonzero(self.have['truth'])
        return float(have[-1]) * self.dt if have.size else 0.0

    def score(self, errors: np.ndarray, theta: np.ndarray, distance_error: np.ndarray | None,
              torques: np.ndarray | None) -> dict:
        """Return the ``evaluate --json`` object of these samples' errors, ``e_d`` and torques."""
        scenario = self.scenario
        return metrics_from_traces(errors[:, 0], errors[:, 1], errors[:, 2], theta, self.dt,
                                   self.t_end, distance_error, torques,
                                   scenario.saturation_limit, scenario.cost.effort_weight,
                                   scenario.cost.smoothness_weight, scenario.cost,
                                   self.control_dt)

    def aborted(self) -> tuple[dict, dict]:
        """
        Return the record and traces of an episode ended at ``aborted_at`` (``aborted``).

        Not scored (its metrics need the whole episode): the record holds the outcome, where
        and why it was ended; the traces hold the samples up to that one (NaN where one of a
        sample's messages had not come).
        """
        at, m = self.aborted_at * self.dt, self.aborted_at + 1
        record = {'outcome': 'aborted', 'diverged': False, 'mse': None, 'cross_track_rms': None,
                  'cross_track_max': self.aborted_cross_track, 'aborted_at': at,
                  'aborted': f'cross-track error {self.aborted_cross_track:.3f} m beyond '
                             f'{self.abort_beyond:g} m at t = {at:.2f} s'}
        return record, self._traces(self.errors[:m].copy(), self.truth[:m, 2].copy(),
                                    self.distance_error[:m],
                                    self.torques[:self.aborted_at * self.substeps])

    def record(self, end: dict | None) -> tuple[dict, dict]:
        """Return the metrics object and the traces of the samples used."""
        needed = self.needed(end)
        m = needed['truth']
        errors = self.errors[:m].copy()
        theta = self.truth[:m, 2].copy()
        if self.diverged_at is None and end is not None and end['reason'] == 'diverged':
            m += 1  # sample k: the simulator's non-finite pose
            errors = np.vstack([errors, np.full((1, 4), np.nan)])
            theta = np.append(theta, np.nan)
        distance_error = self.distance_error[:m]
        torques = self.torques[:needed['torques']]
        record = self.score(errors, theta, distance_error, torques)
        return record, self._traces(errors, theta, distance_error, torques)

    def _traces(self, errors: np.ndarray, theta: np.ndarray, distance_error: np.ndarray,
                torques: np.ndarray) -> dict:
        """Return the traces of these samples (``errors`` and ``theta`` the caller's own)."""
        return {'t': np.arange(len(theta)) * self.dt, 'e_x': errors[:, 0], 'e_y': errors[:, 1],
                'e_theta': errors[:, 2], 'e_d': distance_error.copy(), 'theta': theta,
                'tau_right': torques[:, 0].copy(), 'tau_left': torques[:, 1].copy()}


def lateness(end: dict | None, filled: dict) -> dict:
    """
    Return an episode's lateness for its record: ``stale_torques``, ``max_late_s``, ``degraded``.

    From the simulator's ``/simulator/episode_end`` (``None``: none came) and the samples the
    scoring filled in: ``stale_torques`` the steps that held a stale torque (0 in lockstep),
    ``max_late_s`` how far real time fell behind at worst (``None`` in lockstep), ``degraded``
    whether the episode is not the one lockstep would have run (stale torques, filled samples
    or no end message).
    """
    stale = int(end.get('stale_torques', 0)) if end is not None else 0
    late = end.get('max_late_s') if end is not None else None
    return {'stale_torques': stale, 'max_late_s': None if late is None else float(late),
            'degraded': bool(end is None or stale or any(filled.values()))}


def late_note(end: dict, filled: dict) -> str:
    """Say how late a real-time episode ran and what its scoring had to fill in."""
    late = end.get('max_late_s')
    text = (f'real time ran late: {end["stale_torques"]} of {end["steps"]} steps held a '
            'stale torque' + (f', at worst {late * 1e3:.1f} ms behind' if late else ''))
    if filled['distance_error']:
        text += (f'; {filled["distance_error"]} /tracking_error samples the controller '
                 'skipped were held from the sample before')
    if filled['reference']:
        text += f'; {filled["reference"]} /reference samples taken from the core\'s table'
    return text
