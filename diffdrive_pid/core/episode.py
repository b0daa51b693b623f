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
The closed-loop episode for a batch of N gain vectors at once.

At each of the ``N + 1`` samples: the true errors (eqs 10, 11), the metrics sums, the
divergence check; at every control step (``substeps`` per sample, period ``h``) except after
the last sample: the pose the controller sees (the true pose ``delay_steps`` steps ago plus
that step's sensing noise), its errors, the PID pair, the mixing and the controller's clamp,
the plant's torque limit, and the torques held over one RK4 step of ``h``. With
``controller.delay_compensation: reference_time`` the controller compares its pose with the
reference of step ``max(j - delay_steps, 0)``, else with step ``j``'s. The control step
is ``control.controller_step`` and the delay line's rule ``sensing.delay_line_advance``, the
functions the loop over any plant (``core.plant``) calls too; both take and return scalars and
tuples only, so LLVM inlines them here and the kernel pays no reference counting per step.
"""

from __future__ import annotations

from dataclasses import dataclass

from diffdrive_pid.core.control import controller_step, distance_error_mode, MEMORY_START
from diffdrive_pid.core.gains import gains_matrix
from diffdrive_pid.core.metrics import (accumulate_torques, metrics_record, scenario_finalize,
                                        score_sample, SUM_SIZE)
from diffdrive_pid.core.model import rk4_step
from diffdrive_pid.core.numba_cache import njit, prange
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.core.sensing import compared_step, delay_line_advance
import numpy as np

TRACE_KEYS = ('t', 'x', 'y', 'theta', 'x_d', 'y_d', 'theta_d', 'e_x', 'e_y', 'e_theta', 'e_d',
              'tau_right', 'tau_left')
_RECORDED = len(TRACE_KEYS) - 1  # every trace but t is written by the kernel
PARALLEL_THRESHOLD = 64  # batches at least this large use the threaded kernel


@njit(cache=True, error_model='numpy')
def _episode(i, gains, ref_x, ref_y, ref_theta, initial, p, h, substeps, mode, n_steps,
             settings, tau_max, saturation_limit, noise, delay, sensing, compensate,
             settle_sample, settle_step, record, traces, sums, diverged_index):
    """Run episode ``i`` of the batch: write its sums, diverged index and (if asked) traces."""
    memory = MEMORY_START
    history = np.empty((delay + 1, 3))  # the true poses of the last delay + 1 steps
    slot = 0
    gains_i = (gains[i, 0], gains[i, 1], gains[i, 2], gains[i, 3], gains[i, 4], gains[i, 5],
               gains[i, 6])
    settings_tuple = (settings[0], settings[1], settings[2], settings[3])
    sums_i = sums[i]
    x, y, theta, omega_right, omega_left = (initial[0], initial[1], initial[2],
                                            initial[3], initial[4])
    diverged_index[i] = -1
    for k in range(n_steps + 1):
        for s in range(substeps):
            j = k * substeps + s
            seen_x, seen_y, seen_theta = x, y, theta
            if sensing:
                history[slot, 0] = x
                history[slot, 1] = y
                history[slot, 2] = theta
                slot, source = delay_line_advance(slot, j, delay)
                seen_x = history[source, 0] + noise[j, 0]
                seen_y = history[source, 1] + noise[j, 1]
                seen_theta = history[source, 2] + noise[j, 2]
            r = compared_step(j, delay, compensate)
            (error_x, error_y, error_theta, seen_distance_error, tau_right, tau_left,
             memory) = controller_step(gains_i, memory, settings_tuple, tau_max, mode, h, x, y,
                                       theta, sensing or compensate, seen_x, seen_y,
                                       seen_theta, ref_x[j], ref_y[j], ref_theta[j], ref_x[r],
                                       ref_y[r], ref_theta[r])
            if s == 0:
                if record:
                    row = traces[i, k]
                    row[0] = x
                    row[1] = y
                    row[2] = theta
                    row[3] = ref_x[j]
                    row[4] = ref_y[j]
                    row[5] = ref_theta[j]
                    row[6] = error_x
                    row[7] = error_y
                    row[8] = error_theta
                    row[9] = seen_distance_error
                    row[10] = tau_right
                    row[11] = tau_left
                if score_sample(sums_i, error_x, error_y, error_theta, theta, ref_theta[j],
                                seen_distance_error, k >= settle_sample):
                    diverged_index[i] = k
                    return
                if k == n_steps:
                    return
            accumulate_torques(sums_i, tau_right, tau_left, saturation_limit, j >= settle_step)
            x, y, theta, omega_right, omega_left = rk4_step(
                x, y, theta, omega_right, omega_left, tau_right, tau_left, p, h)


# Two separate functions, not one function jitted twice: numba's on-disk cache keys an entry
# by the function's name, line and signature (not by the parallel flag), so one Python
# function compiled serial and parallel would share, and swap, a single cache entry.
@njit(cache=True, error_model='numpy')
def _episodes_serial(gains, ref_x, ref_y, ref_theta, initial, p, h, substeps, mode, n_steps,
                     settings, tau_max, saturation_limit, noise, delay, sensing, compensate,
                     settle_sample, settle_step, record, traces, sums, diverged_index):
    for i in range(gains.shape[0]):
        _episode(i, gains, ref_x, ref_y, ref_theta, initial, p, h, substeps, mode, n_steps,
                 settings, tau_max, saturation_limit, noise, delay, sensing, compensate,
                 settle_sample, settle_step, record, traces, sums, diverged_index)


@njit(cache=True, error_model='numpy', parallel=True)
def _episodes_parallel(gains, ref_x, ref_y, ref_theta, initial, p, h, substeps, mode,
                       n_steps, settings, tau_max, saturation_limit, noise, delay, sensing,
                       compensate, settle_sample, settle_step, record, traces, sums,
                       diverged_index):
    for i in prange(gains.shape[0]):
        _episode(i, gains, ref_x, ref_y, ref_theta, initial, p, h, substeps, mode, n_steps,
                 settings, tau_max, saturation_limit, noise, delay, sensing, compensate,
                 settle_sample, settle_step, record, traces, sums, diverged_index)


@dataclass
class EpisodeBatch:
    """Metrics (arrays over the batch) and, when requested, traces (N, N_steps + 1)."""

    metrics: dict[str, np.ndarray]
    traces: dict[str, np.ndarray] | None

    def record(self, index: int = 0) -> dict:
        """One candidate's ``evaluate --json`` object."""
        return metrics_record(self.metrics, index)

    @property
    def cost(self) -> np.ndarray:
        """Optimizer cost: eq 12's MSE, or the diverged ranking cost."""
        return self.metrics['cost']


def episode_batch(scenario: Scenario, sums: np.ndarray, diverged_index: np.ndarray,
                  traces: np.ndarray | None) -> EpisodeBatch:
    """Return the ``EpisodeBatch`` of a batch's metric sums and (N, N + 1, 12) traces."""
    n, n_steps = len(sums), scenario.n_steps
    metrics = scenario_finalize(sums, diverged_index, scenario)
    trace_dict = None
    if traces is not None:
        trace_dict = {'t': np.broadcast_to(scenario.sample_times(), (n, n_steps + 1))}
        for column, key in enumerate(TRACE_KEYS[1:]):
            trace_dict[key] = traces[:, :, column]
    return EpisodeBatch(metrics=metrics, traces=trace_dict)


class EpisodeRunner:
    """Precomputes a scenario's references and initial state; runs batches of gains."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        ref = reference(scenario.trajectory, scenario.control_times())
        self.ref_x = np.ascontiguousarray(ref.x)
        self.ref_y = np.ascontiguousarray(ref.y)
        self.ref_theta = np.ascontiguousarray(ref.theta)
        self.initial = scenario.initial_state_vector()
        self.params = scenario.robot.packed()
        self.mode = distance_error_mode(scenario.distance_error)
        self.settings = scenario.controller.packed()
        self.noise = np.ascontiguousarray(scenario.sensing_noise())
        self.compensate = scenario.compensates_delay

    def run(self, gains, traces: bool = False, parallel: bool | None = None) -> EpisodeBatch:
        """
        Run one episode per row of ``gains``: (N, 6) or (N, 7) (``gains_matrix``).

        A row is ``[kp1, ki1, kd1, kp2, ki2, kd2]`` (``k_lat`` the scenario's
        ``controller.lateral_gain``) or those and ``k_lat``.
        """
        scenario = self.scenario
        gains = gains_matrix(gains, scenario.controller.lateral_gain)
        n = gains.shape[0]
        n_steps = scenario.n_steps
        trace_array = np.full((n, n_steps + 1, _RECORDED) if traces else (1, 1, _RECORDED),
                              np.nan)
        sums = np.zeros((n, SUM_SIZE))
        diverged_index = np.empty(n, dtype=np.int64)
        if parallel is None:
            parallel = n >= PARALLEL_THRESHOLD
        kernel = _episodes_parallel if parallel else _episodes_serial
        kernel(gains, self.ref_x, self.ref_y, self.ref_theta, self.initial, self.params,
               scenario.control_dt, scenario.sampling.substeps, self.mode, n_steps,
               self.settings, scenario.robot.tau_max, scenario.saturation_limit, self.noise,
               scenario.delay_steps, scenario.sensing.active, self.compensate,
               *scenario.settle_indices, traces, trace_array, sums, diverged_index)
        return episode_batch(scenario, sums, diverged_index, trace_array if traces else None)


def run_episodes(scenario: Scenario, gains, traces: bool = False) -> EpisodeBatch:
    """Run ``EpisodeRunner(scenario).run(gains, traces)``."""
    return EpisodeRunner(scenario).run(gains, traces=traces)
