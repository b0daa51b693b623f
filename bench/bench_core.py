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
Benchmark the ROS-free core: first-call cost, episodes per second, optimizer wall time.

Run with ``.venv/bin/python bench/bench_core.py``. Prints, and checks against the goals of
the core issue (>= 20,000 episodes/s at batch 1,000; a paper-budget ABC and GA run each
under 1 s warm):

(a) the first-call cost in a fresh subprocess: importing ``diffdrive_pid.core.episode`` and
    running the first episode (serial kernel) and the first batch (threaded kernel), with an
    empty numba cache (cold: compiles) and with the cache that run filled (warm: loads);
(b) episodes/s for a batch of 1,000 stable candidates, best of several runs, with the
    threaded and the serial kernel;
(c) the same episode run by the Python functions behind the core's jitted ones
    (``.py_func``, callees swapped for their ``.py_func`` too: the same formulas, no numba),
    and the speed-up;
(d) the wall time of one paper-budget ABC run and GA run on each path, warm;
(e) the deployable-controller switches: the same batch with every switch off (``default``)
    and on (``realistic``: torque limits, back-calculation, derivative filter, noise, one
    sample of delay), side by side in this process (goal: on >= 80 % of off).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import types

from diffdrive_pid.core import episode
from diffdrive_pid.core.metrics import finalize, SUM_SIZE
from diffdrive_pid.core.numba_cache import jit_all
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.tuning.optimizers import ABC, GA
from diffdrive_pid.tuning.problem import TrackingProblem
import numba
from numba.core.registry import CPUDispatcher
import numpy as np

BATCH = 1000
REPEATS = 7
PYTHON_EPISODES = 3
EPISODES_PER_SECOND_GOAL = 20_000.0
OPTIMIZER_SECONDS_GOAL = 1.0
SWITCHES_GOAL = 0.8
STABLE_GAINS = np.array([158.51, 30.15, 3.4, 51.19, 196.89, 0.65])

FIRST_CALL = """
import json, time
start = time.perf_counter()
from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario
import numpy as np
imported = time.perf_counter()
runner = EpisodeRunner(load_scenario())
gains = np.array([158.51, 30.15, 3.4, 51.19, 196.89, 0.65])
runner.run(gains)
single = time.perf_counter()
runner.run(np.tile(gains, (1000, 1)))
batch = time.perf_counter()
print(json.dumps({'import': imported - start, 'first_episode': single - imported,
                  'first_batch': batch - single}))
"""


def first_call(cache_dir: str) -> dict:
    """Run ``FIRST_CALL`` in a fresh interpreter with ``NUMBA_CACHE_DIR=cache_dir``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    start = time.perf_counter()
    output = subprocess.run([sys.executable, '-c', FIRST_CALL], env=env, check=True,
                            capture_output=True, text=True).stdout
    figures = json.loads(output.strip().splitlines()[-1])
    figures['process'] = time.perf_counter() - start
    return figures


def print_first_call() -> None:
    """Print (a): cold (empty cache) and warm (the cache the cold run wrote) first calls."""
    print('(a) first call in a fresh process [s]: import core.episode | first episode '
          '(serial kernel) | first batch of 1,000 (threaded kernel) | whole process')
    with tempfile.TemporaryDirectory(prefix='numba_cache_') as cache_dir:
        for label in ('cold (empty NUMBA_CACHE_DIR)', 'warm (cache filled by the cold run)'):
            f = first_call(cache_dir)
            print(f'    {label:38s} {f["import"]:7.3f} | {f["first_episode"]:7.3f} | '
                  f'{f["first_batch"]:7.3f} | {f["process"]:7.3f}')


def stable_candidates(n: int, seed: int = 0) -> np.ndarray:
    """Return ``n`` gain vectors within +-20 % of a stable set: full 501-sample episodes."""
    rng = np.random.default_rng(seed)
    return STABLE_GAINS * (1.0 + 0.2 * rng.uniform(-1.0, 1.0, (n, 6)))


def best_rate(function, episodes: int, repeats: int = REPEATS) -> float:
    """Return episodes/s of ``function()`` (which runs ``episodes`` episodes), best of runs."""
    function()
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return episodes / best


def pure_python(dispatcher, done: dict | None = None):
    """Return the Python function behind ``dispatcher`` with every jitted callee swapped too."""
    jit_all()  # the core's kernels as numba dispatchers in their modules' globals
    done = {} if done is None else done
    if dispatcher in done:
        return done[dispatcher]
    function = dispatcher.py_func
    namespace = dict(function.__globals__)
    clone = types.FunctionType(function.__code__, namespace, function.__name__,
                               function.__defaults__, function.__closure__)
    done[dispatcher] = clone
    for name, value in function.__globals__.items():
        if isinstance(value, CPUDispatcher):
            namespace[name] = pure_python(value, done)
    return clone


def python_episodes(runner: episode.EpisodeRunner, gains: np.ndarray) -> dict:
    """Run the episodes with the core's own functions interpreted by Python (no numba)."""
    scenario = runner.scenario
    jit_all()
    run_one = pure_python(episode._episode)
    n = gains.shape[0]
    sums = np.zeros((n, SUM_SIZE))
    diverged_index = np.empty(n, dtype=np.int64)
    traces = np.full((1, 1, 12), np.nan)
    initial = [float(value) for value in runner.initial]
    for i in range(n):
        run_one(i, gains, runner.ref_x.tolist(), runner.ref_y.tolist(),
                runner.ref_theta.tolist(), initial, runner.params, scenario.control_dt,
                scenario.sampling.substeps, runner.mode, scenario.n_steps, runner.settings,
                scenario.robot.tau_max, scenario.saturation_limit, runner.noise,
                scenario.delay_steps, scenario.sensing.active, False, traces, sums,
                diverged_index)
    return finalize(sums, diverged_index, scenario.n_steps + 1, scenario.sampling.dt,
                    scenario.trajectory.t_end)


def print_throughput(runner: episode.EpisodeRunner) -> float:
    """Print (b) and (c); return the episodes/s of the default (threaded) batch path."""
    gains = stable_candidates(BATCH)
    diverged = runner.run(gains).metrics['diverged'].mean()
    parallel = best_rate(lambda: runner.run(gains, parallel=True), BATCH)
    serial = best_rate(lambda: runner.run(gains, parallel=False), BATCH)
    print(f'(b) batch of {BATCH:,} stable candidates ({diverged:.0%} diverged, 501 samples '
          f'each), best of {REPEATS}:')
    print(f'    threaded kernel ({numba.get_num_threads()} threads): {parallel:10,.0f} '
          'episodes/s')
    print(f'    serial kernel:               {serial:10,.0f} episodes/s')
    random = np.random.default_rng(1).uniform(0.0, 200.0, (BATCH, 6))
    random_diverged = runner.run(random).metrics['diverged'].mean()
    random_rate = best_rate(lambda: runner.run(random), BATCH)
    print(f'    (for scale: {BATCH:,} uniform random gains in [0, 200], {random_diverged:.0%} '
          f'diverged early, threaded: {random_rate:,.0f} episodes/s)')

    few = gains[:PYTHON_EPISODES]
    interpreted = python_episodes(runner, few)
    python_rate = best_rate(lambda: python_episodes(runner, few), PYTHON_EPISODES, repeats=3)
    compiled = runner.run(few).metrics
    difference = np.max(np.abs(interpreted['mse'] / compiled['mse'] - 1.0))
    print(f"(c) the same episode as plain Python (the core's .py_func, {PYTHON_EPISODES} "
          f'episodes, best of 3): {python_rate:,.2f} episodes/s; max relative MSE '
          f'difference to the jitted kernel {difference:.1e}')
    print(f'    speed-up: serial kernel {serial / python_rate:,.0f}x, threaded kernel '
          f'{parallel / python_rate:,.0f}x')
    return parallel


def print_optimizer_times() -> dict[str, float]:
    """Print (d): paper-budget runs of each optimizer, warm; return the slowest best times."""
    print('(d) paper-budget runs (Tables 2 and 4 defaults), preset default, seed 0, warm, '
          'best of 3:')
    slowest = {}
    for shape in ('circle', 'sine'):
        problem = TrackingProblem(load_scenario(shape=shape))
        for cls in (ABC, GA):
            cls(seed=0).minimize(problem)  # warm-up
            times = []
            for _ in range(3):
                start = time.perf_counter()
                result = cls(seed=0).minimize(problem)
                times.append(time.perf_counter() - start)
            slowest[cls.__name__] = max(slowest.get(cls.__name__, 0.0), min(times))
            print(f'    {shape:6s} {cls.__name__:3s} {result.evaluations:5d} evaluations, best '
                  f'MSE {result.best_cost:.3e}, wall {min(times):.3f} s')
    return slowest


def print_switches() -> float:
    """Print (e): every deployable switch off and on, interleaved runs; return on / off."""
    gains = stable_candidates(BATCH)
    runners = {'off (default)': episode.EpisodeRunner(load_scenario('default')),
               'on (realistic)': episode.EpisodeRunner(load_scenario('realistic'))}
    rates = dict.fromkeys(runners, 0.0)
    for _ in range(3):  # interleaved, so both see the same machine load
        for name, runner in runners.items():
            rates[name] = max(rates[name], best_rate(lambda: runner.run(gains), BATCH,
                                                     repeats=3))
    print(f'(e) deployable switches, batch of {BATCH:,} (threaded), best of 9 interleaved:')
    for name, runner in runners.items():
        diverged = runner.run(gains).metrics['diverged'].mean()
        print(f'    switches {name:15s} {rates[name]:10,.0f} episodes/s ({diverged:.0%} '
              'diverged)')
    ratio = rates['on (realistic)'] / rates['off (default)']
    print(f'    on / off: {ratio:.1%}')
    return ratio


def verdict(ok: bool) -> str:
    """Return PASS or FAIL."""
    return 'PASS' if ok else 'FAIL'


def main() -> int:
    """Print every figure and the verdict against each goal."""
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'numba {numba.__version__}, {os.cpu_count()} CPUs, {numba.get_num_threads()} numba '
          f'threads, load average {load:.2f} at start')
    print_first_call()
    scenario = load_scenario()
    rate = print_throughput(episode.EpisodeRunner(scenario))
    times = print_optimizer_times()
    switches = print_switches()
    print('(f) goals:')
    print(f'    {verdict(rate >= EPISODES_PER_SECOND_GOAL)} >= {EPISODES_PER_SECOND_GOAL:,.0f} '
          f'episodes/s at batch {BATCH:,}: {rate:,.0f}')
    for name, seconds in times.items():
        print(f'    {verdict(seconds < OPTIMIZER_SECONDS_GOAL)} {name} run < '
              f'{OPTIMIZER_SECONDS_GOAL:g} s warm (slower path): {seconds:.3f} s')
    print(f'    {verdict(switches >= SWITCHES_GOAL)} every switch on >= {SWITCHES_GOAL:.0%} of '
          f'every switch off: {switches:.1%}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
