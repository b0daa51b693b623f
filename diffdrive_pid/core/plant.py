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
Plants as objects, and the closed-loop episode over any plant, one control step at a time.

A plant has ``reset(state) -> state`` and ``step(tau_right, tau_left) -> state`` (one control
step ``h`` with the torques held; ``state = (x, y, theta, omega_R, omega_L)``, ``theta``
continuous). ``ModelPlant`` is the core's RK4 model (what the ``simulator`` node steps);
``diffdrive_pid.physics.MujocoPlant`` is MuJoCo. ``PlantEpisodeRunner`` runs the episode of
``core.episode`` in Python over such a plant with the batch kernel's own control step
(``control.controller_step``: errors, sensing, PID pair, mixing, limits), delay line
(``sensing.delay_line_advance``, through ``PoseSensor``), reference index and per-sample
scoring (``metrics.score_sample``), so a plant the
batch kernel cannot call is scored the same way; over ``ModelPlant`` it gives the kernel's
numbers (tested to 1e-12).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Protocol

from diffdrive_pid.core.control import (ALL_GAIN_NAMES, controller_step, distance_error_mode,
                                        MEMORY_START)
from diffdrive_pid.core.episode import _RECORDED, episode_batch, EpisodeBatch
from diffdrive_pid.core.gains import gains_matrix
from diffdrive_pid.core.metrics import accumulate_torques, score_sample, SUM_SIZE
from diffdrive_pid.core.model import rk4_step
from diffdrive_pid.core.references import reference
from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.core.sensing import compared_step, PoseSensor
import numpy as np

State = tuple[float, float, float, float, float]


class PlantStopped(Exception):
    """A plant that cannot take another step (a graph's episode ended, nothing answered)."""


class Plant(Protocol):
    """What the episode loop and the simulator nodes need of a plant."""

    def reset(self, state: State) -> State:
        """Put the robot in ``state`` (at rest on the floor); return the state it is in."""

    def step(self, tau_right: float, tau_left: float) -> State:
        """Hold the torques over one control step; return the new state (or ``PlantStopped``)."""


class ModelPlant:
    """The core's model of eq 8, one RK4 step of ``h`` per control step."""

    def __init__(self, scenario: Scenario) -> None:
        self.params = scenario.robot.packed()
        self.h = scenario.control_dt
        self.state: State = tuple(float(v) for v in scenario.initial_state_vector())
        rk4_step(*self.state, 0.0, 0.0, self.params, self.h)  # compiled before t = 0

    def reset(self, state: State) -> State:
        """Take ``state`` as it is."""
        self.state = tuple(float(v) for v in state)
        return self.state

    def step(self, tau_right: float, tau_left: float) -> State:
        """One RK4 step of ``h``."""
        self.state = rk4_step(*self.state, tau_right, tau_left, self.params, self.h)
        return self.state


class PlantEpisodeRunner:
    """
    ``EpisodeRunner``'s interface over a plant object: ``run(gains) -> EpisodeBatch``.

    ``make_plant(scenario)`` builds one plant per worker thread; ``threads`` episodes run at
    once (worth it when the plant releases the GIL, as MuJoCo does).
    """

    def __init__(self, scenario: Scenario, make_plant: Callable[[Scenario], Plant],
                 threads: int = 1) -> None:
        self.scenario = scenario
        ref = reference(scenario.trajectory, scenario.control_times())
        # floats and tuples of floats: what controller_step takes from Python at no cost
        self.ref_x, self.ref_y, self.ref_theta = (np.asarray(ref.x, dtype=float).tolist(),
                                                  np.asarray(ref.y, dtype=float).tolist(),
                                                  np.asarray(ref.theta, dtype=float).tolist())
        self.initial = tuple(float(v) for v in scenario.initial_state_vector())
        self.mode = distance_error_mode(scenario.distance_error)
        self.settings = tuple(float(v) for v in scenario.controller.packed())
        self.make_plant = make_plant
        self.threads = max(1, int(threads))
        self._plants = [make_plant(scenario)]

    def _plant(self, worker: int) -> Plant:
        while len(self._plants) <= worker:
            self._plants.append(self.make_plant(self.scenario))
        return self._plants[worker]

    def episode(self, gains, plant: Plant, traces: np.ndarray | None = None
                ) -> tuple[np.ndarray, int]:
        """
        Run one episode of ``gains`` on ``plant``: ``core.episode._episode`` step for step.

        Returns the metric sums and the diverged sample (-1: none); fills ``traces``
        (``N + 1, len(TRACE_KEYS) - 1``) if given. ``gains`` has 7 entries (``gains_matrix``).
        """
        scenario = self.scenario
        gains = tuple(float(g) for g in
                      np.asarray(gains, dtype=float).reshape(len(ALL_GAIN_NAMES)))
        h, substeps, n_steps, mode = (scenario.control_dt, scenario.sampling.substeps,
                                      scenario.n_steps, self.mode)
        tau_max, saturation_limit = scenario.robot.tau_max, scenario.saturation_limit
        settle_sample, settle_step = scenario.settle_indices
        sensing, compensate = scenario.sensing.active, scenario.compensates_delay
        delay = scenario.delay_steps
        sensor = PoseSensor(scenario) if sensing else None
        ref_x, ref_y, ref_theta, settings = self.ref_x, self.ref_y, self.ref_theta, self.settings
        memory = MEMORY_START
        sums = np.zeros(SUM_SIZE)
        state = plant.reset(self.initial)
        for k in range(n_steps + 1):
            for s in range(substeps):
                j = k * substeps + s
                x, y, theta = state[0], state[1], state[2]
                seen = state if sensor is None else sensor.measure(j, state)
                r = compared_step(j, delay, compensate)
                (error_x, error_y, error_theta, seen_distance_error, tau_right, tau_left,
                 memory) = controller_step(gains, memory, settings, tau_max, mode, h, x, y,
                                           theta, sensing or compensate, seen[0], seen[1],
                                           seen[2], ref_x[j], ref_y[j], ref_theta[j],
                                           ref_x[r], ref_y[r], ref_theta[r])
                if s == 0:
                    if traces is not None:
                        traces[k] = (x, y, theta, ref_x[j], ref_y[j], ref_theta[j], error_x,
                                     error_y, error_theta, seen_distance_error, tau_right,
                                     tau_left)
                    if score_sample(sums, error_x, error_y, error_theta, theta, ref_theta[j],
                                    seen_distance_error, k >= settle_sample):
                        return sums, k
                    if k == n_steps:
                        return sums, -1
                accumulate_torques(sums, tau_right, tau_left, saturation_limit,
                                   j >= settle_step)
                state = plant.step(tau_right, tau_left)
        return sums, -1

    def run(self, gains, traces: bool = False, parallel: bool | None = None) -> EpisodeBatch:
        """Run one episode per row of ``gains`` (N, 6 or 7); ``parallel`` False: one thread."""
        scenario = self.scenario
        gains = gains_matrix(gains, scenario.controller.lateral_gain)
        n = gains.shape[0]
        n_steps = scenario.n_steps
        trace_array = np.full((n, n_steps + 1, _RECORDED), np.nan) if traces else None
        sums = np.zeros((n, SUM_SIZE))
        diverged_index = np.full(n, -1, dtype=np.int64)
        workers = 1 if parallel is False else min(self.threads, n)

        def work(worker: int) -> None:
            plant = self._plant(worker)
            for i in range(worker, n, workers):
                sums[i], diverged_index[i] = self.episode(
                    gains[i], plant, None if trace_array is None else trace_array[i])

        if workers == 1:
            work(0)
        else:
            for worker in range(workers):
                self._plant(worker)  # built here, not in the threads
            with ThreadPoolExecutor(workers) as pool:
                list(pool.map(work, range(workers)))
        return episode_batch(scenario, sums, diverged_index, trace_array)
