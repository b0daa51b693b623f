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
Compile the core's numba kernels into their on-disk cache, once, at set-up.

``bootstrap.sh`` runs ``python -m diffdrive_pid.core.warm_up`` after installing the package, so
that no later process (the main job, the tests, a user's first ``tuner``) compiles: it loads
every kernel from the cache (``core.numba_cache``). The kernels are compiled by running each
public entry point once on the default scenario, as a user would, in every variant that has a
kernel of its own (serial and threaded, with and without traces, the vectorised kernel, the
Python plant loop, the metrics of sampled traces, the batch model). The two groups of kernels
compile in two processes (numba compiles on one core; the vectorised kernel is most of the
time). Running it again with a warm cache loads and returns in a few seconds.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
import time

import numpy as np


GROUPS = ('vectorised', 'episode')  # compiled in two processes: the first is most of the time


def compile_kernels(group: str) -> list[str]:
    """Run every kernel of one group once; return the names of the entry points run."""
    from diffdrive_pid.core.control import cross_track_error, PidPair
    from diffdrive_pid.core.episode import EpisodeRunner, PARALLEL_THRESHOLD
    from diffdrive_pid.core.fast_episode import FastRunner
    from diffdrive_pid.core.metrics import metrics_from_traces
    from diffdrive_pid.core.model import derivative_batch, rk4_step_batch
    from diffdrive_pid.core.plant import ModelPlant, PlantEpisodeRunner
    from diffdrive_pid.core.scenario import load_scenario

    if group not in GROUPS:
        raise ValueError(f'unknown kernel group {group!r}: one of {", ".join(GROUPS)}')
    scenario = load_scenario()
    gains = np.array([[5.0, 1.0, 0.5, 5.0, 1.0, 0.1]])
    many = np.repeat(gains, PARALLEL_THRESHOLD, axis=0)
    if group == 'vectorised':
        FastRunner([scenario]).run(many, parallel=True)
        FastRunner([scenario]).run(gains, parallel=False)
        return ['FastRunner (threaded)', 'FastRunner (serial)']
    runner = EpisodeRunner(scenario)
    batch = runner.run(gains, traces=True, parallel=False)
    runner.run(many, parallel=True)
    PlantEpisodeRunner(scenario, ModelPlant).run(gains)
    pair = PidPair(gains[0], h=scenario.control_dt, controller=scenario.controller)
    pair.step(*pair.controller_errors(0.0, 0.0, 0.0, 0.1, 0.1, 0.1))
    pair.step_detail(0.0, 0.0)
    cross_track_error(0.0, 0.0, 0.0)
    pair.errors(0.0, 0.0, 0.0, 0.1, 0.1, 0.1)
    traces = {key: trace[0] for key, trace in batch.traces.items()}
    torques = np.column_stack([traces['tau_right'], traces['tau_left']])
    metrics_from_traces(traces['e_x'], traces['e_y'], traces['e_theta'], traces['theta'],
                        scenario.sampling.dt, scenario.trajectory.t_end,
                        distance_error=traces['e_d'], torques=torques)
    states, no_torques = np.zeros((2, 5)), np.zeros((2, 2))
    derivative_batch(states, no_torques, scenario.robot.packed())
    rk4_step_batch(states, no_torques, scenario.robot.packed(), scenario.control_dt)
    return ['EpisodeRunner (serial, traces)', 'EpisodeRunner (threaded)', 'PlantEpisodeRunner',
            'PidPair (the controller node)', 'metrics_from_traces',
            'derivative_batch, rk4_step_batch']


def main() -> None:
    """Compile (or load) both groups of kernels, in two processes; say how long it took."""
    start = time.monotonic()
    with ProcessPoolExecutor(max_workers=len(GROUPS)) as pool:
        names = [name for names in pool.map(compile_kernels, GROUPS) for name in names]
    print(f'numba kernels ready ({len(names)} entry points) in {time.monotonic() - start:.1f} s')


if __name__ == '__main__':
    main()
