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
Benchmark the MuJoCo plant beside the core's kernel, in one process.

Run with ``.venv/bin/python bench/bench_mujoco.py``. Prints:

(a) raw MuJoCo steps/s of the generated MJCF (timestep 1 ms), one ``MjData``, and the share
    of a closed-loop episode's time spent outside ``mj_step`` (the Python loop, the PID);
(b) closed-loop episodes/s on ``--plant mujoco`` for 16 stable candidates (default preset,
    circle), on 1 and on 2 threads (one ``MjData`` each; MuJoCo releases the GIL);
(c) the core kernel's episodes/s on the same 16 candidates, serial and threaded, and the
    ratio. Every figure is the best of ``REPEATS`` runs.
"""

from __future__ import annotations

import os
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.physics import episode_runner
from diffdrive_pid.physics.mujoco_plant import MujocoModel, MujocoPlant
import mujoco
import numpy as np

CANDIDATES = 16
REPEATS = 3
ROBUST_GAINS = np.array([5.506, 2.259, 0.698, 1.852, 5.854, 0.154])


def best_time(function) -> float:
    """Return the shortest wall time of ``REPEATS`` calls."""
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    """Print the figures."""
    scenario = load_scenario()
    print(f'machine: {os.cpu_count()} CPUs, mujoco {mujoco.__version__}')
    model = MujocoModel(scenario)
    plant = MujocoPlant(model)
    steps = scenario.n_steps * model.steps

    def raw() -> None:
        plant.reset(tuple(scenario.initial_state_vector()))
        for _ in range(scenario.n_steps):
            mujoco.mj_step(model.model, plant.data, nstep=model.steps)

    raw_time = best_time(raw)
    print(f'(a) raw mj_step: {steps / raw_time:,.0f} steps/s ({steps} steps in '
          f'{raw_time * 1e3:.1f} ms, one episode of physics)')
    rng = np.random.default_rng(0)
    candidates = ROBUST_GAINS * (1.0 + 0.2 * rng.uniform(-1.0, 1.0, (CANDIDATES, 6)))
    rates = {}
    for threads in (1, 2):
        runner = episode_runner(scenario, 'mujoco', threads=threads)
        runner.run(candidates[:threads])  # build the plants
        seconds = best_time(lambda: runner.run(candidates))
        rates[threads] = CANDIDATES / seconds
        print(f'(b) --plant mujoco, {threads} thread{"s" if threads > 1 else ""}: '
              f'{rates[threads]:,.1f} episodes/s ({seconds * 1e3 / CANDIDATES:.1f} ms each)')
    share = 1.0 - raw_time / (1.0 / rates[1])
    print(f'    outside mj_step (Python loop, PID, metrics): {share:.0%} of an episode; '
          f'2 threads / 1 thread: {rates[2] / rates[1]:.2f}x')
    core = EpisodeRunner(scenario)
    core.run(candidates)
    serial = CANDIDATES / best_time(lambda: core.run(candidates, parallel=False))
    threaded = CANDIDATES / best_time(lambda: core.run(candidates, parallel=True))
    print(f'(c) core kernel, same candidates: {serial:,.0f} episodes/s serial, '
          f'{threaded:,.0f} threaded; MuJoCo is {serial / rates[1]:,.0f}x slower than the '
          'serial kernel')


if __name__ == '__main__':
    main()
