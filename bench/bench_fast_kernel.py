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
Benchmark the vectorised batch kernel (``core.fast_episode``) against today's (``core.episode``).

Run with ``.venv/bin/python bench/bench_fast_kernel.py``. Every figure is the best of several
runs, the kernels interleaved so that they see the same machine load:

(a) a batch of 1,000 stable candidates on ``default``: ``EpisodeRunner.run`` threaded and
    serial, ``FastRunner.run`` threaded and serial;
(b) the same on ``realistic`` (every deployable switch on);
(c) a robust-style batch: 16 scenarios (circle and sine, masses within +-20 %) x 40
    candidates, one ``FastRunner`` call against one ``EpisodeRunner`` per scenario;
(d) the robust paper-budget run (ABC, Table 4, seed 0, on
    ``config/scenario_sets/robust_default.yaml``: 16 training scenarios, its bounds and margin
    constraints), with the fast kernel and with today's (one ``EpisodeRunner`` per scenario):
    wall time and episodes/s, the margins included (ABC's sequential variant asks for one
    candidate at a time: 16 episodes a call, a quarter of one block);
(e) the largest relative MSE difference to today's kernel, and the goals: >= 200,000
    episodes/s at batch 1,000 on ``default``, and ``realistic`` >= 80 % of that;
(f) every switch on (``realistic``: pose and yaw noise, one sample of delay, the torque limit
    with back-calculation anti-windup, the filtered derivative; and ``reference_time`` delay
    compensation, the line of sight ``k_lat`` = 2) against every switch off (``default``), the
    batch of (a), interleaved with (a) and (b) in one process: the ratio of the fast kernel's
    rates (issue 18's goal: >= 85 %).
"""

from __future__ import annotations

import os
import sys
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.fast_episode import BLOCK, FastRunner
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
import numba
import numpy as np

BATCH = 1000
ROUNDS = 5  # interleaved rounds; each takes the best of REPEATS runs of every kernel
REPEATS = 3
ROBUST_CANDIDATES = 40
ROBUST_MASSES = np.linspace(0.8, 1.2, 8)
EPISODES_PER_SECOND_GOAL = 200_000.0
SWITCHES_GOAL = 0.8
ALL_SWITCHES_GOAL = 0.85
ALL_SWITCHES = {'controller': {'delay_compensation': 'reference_time', 'lateral_gain': 2.0}}
STABLE_GAINS = np.array([158.51, 30.15, 3.4, 51.19, 196.89, 0.65])


def stable_candidates(n: int, seed: int = 0) -> np.ndarray:
    """Return ``n`` gain vectors within +-20 % of a stable set: full 501-sample episodes."""
    rng = np.random.default_rng(seed)
    return STABLE_GAINS * (1.0 + 0.2 * rng.uniform(-1.0, 1.0, (n, 6)))


def every_switch_on():
    """Return ``realistic`` with ``ALL_SWITCHES`` too: (f)'s every switch on."""
    return scenario_from_dict(merge(load_scenario('realistic').to_dict(), ALL_SWITCHES))


def best_rates(functions: dict, episodes: int) -> dict[str, float]:
    """Return episodes/s of each ``function()`` (``episodes`` each), best of interleaved runs."""
    for function in functions.values():
        function()  # compile or load from the cache
    best = dict.fromkeys(functions, float('inf'))
    for _ in range(ROUNDS):
        for name, function in functions.items():
            for _ in range(REPEATS):
                start = time.perf_counter()
                function()
                best[name] = min(best[name], time.perf_counter() - start)
    return {name: episodes / seconds for name, seconds in best.items()}


def kernels(scenario, gains: np.ndarray) -> dict:
    """Return today's and the fast kernel, threaded and serial, on one scenario."""
    plain = EpisodeRunner(scenario)
    fast = FastRunner(scenario)
    return {'today threaded': lambda: plain.run(gains, parallel=True),
            'today serial': lambda: plain.run(gains, parallel=False),
            'fast threaded': lambda: fast.run(gains, parallel=True),
            'fast serial': lambda: fast.run(gains, parallel=False)}


def largest_difference(scenarios: list, gains: np.ndarray) -> float:
    """Return the largest relative MSE difference between the kernels (finite episodes)."""
    fast = FastRunner(scenarios).run(gains)
    largest = 0.0
    for s, scenario in enumerate(scenarios):
        plain = EpisodeRunner(scenario).run(gains).metrics
        both = ~plain['diverged'] & ~fast['diverged'][:, s]
        if both.any():
            largest = max(largest, float(np.max(np.abs(fast['mse'][both, s] / plain['mse'][both]
                                                       - 1.0))))
    return largest


def print_rates(label: str, rates: dict[str, float], diverged: float) -> None:
    """Print one batch's rates and the fast kernel's speed-ups."""
    print(f'{label} ({diverged:.0%} diverged):')
    for name, rate in rates.items():
        print(f'    {name:16s} {rate:10,.0f} episodes/s')
    print(f'    fast / today: threaded x{rates["fast threaded"] / rates["today threaded"]:.2f}, '
          f'serial x{rates["fast serial"] / rates["today serial"]:.2f}')


def robust_scenarios() -> list:
    """Return the 16 scenarios of (c): both paths, eight masses within +-20 %."""
    base = load_scenario('default')
    return [scenario_from_dict(merge(base.to_dict(), {'trajectory': {'shape': shape},
                                                      'robot': {'m': base.robot.m * factor}}))
            for shape in ('circle', 'sine') for factor in ROBUST_MASSES]


def print_robust_run() -> None:
    """Print (d): the robust paper-budget ABC run with either kernel (a warm-up run first)."""
    from diffdrive_pid.tuning.robust import RobustProblem
    from diffdrive_pid.core.scenario_set import load_scenario_set
    from diffdrive_pid.tuning.runs import algorithm_settings, TuningRun
    scenario_set = load_scenario_set('robust_default')
    print(f'(d) robust paper-budget run: ABC seed 0 on robust_default '
          f'({len(scenario_set.training)} training scenarios, bounds {scenario_set.bounds}, '
          f'constraints {scenario_set.constraints}):')
    from diffdrive_pid.tuning import margins
    for label, fast in (('fast kernel', True), ("today's kernel", False)):
        margins.single_loop_margins.cache_clear()  # each run computes its own margins
        margins.single_loop_pole_modulus.cache_clear()
        problem = RobustProblem.for_set(scenario_set)
        if not fast:
            problem.fast_runner = None
        problem.evaluate(stable_candidates(2))  # compiled or loaded before the clock starts
        run = TuningRun('abc', algorithm_settings('abc'), 0, problem)
        result = run.run()
        episodes = result.evaluations * len(scenario_set.training)
        print(f'    {label:15s} {result.evaluations} evaluations = {episodes:,} episodes in '
              f'{run.wall_time:6.2f} s: {episodes / run.wall_time:9,.0f} episodes/s, best '
              f'cost {result.best_cost:.4e}')


def verdict(ok: bool) -> str:
    """Return PASS or FAIL."""
    return 'PASS' if ok else 'FAIL'


def main() -> int:
    """Print every figure and the verdict against each goal."""
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'numba {numba.__version__}, {os.cpu_count()} CPUs, {numba.get_num_threads()} numba '
          f'threads, BLOCK {BLOCK}, load average {load:.2f} at start; best of {ROUNDS} '
          f'interleaved rounds of {REPEATS} runs')
    gains = stable_candidates(BATCH)
    presets = {'default': '(a) default', 'realistic': '(b) realistic (every deployable switch on)',
               'all': '(f) every switch on (realistic, reference_time, k_lat 2)'}
    chosen = {'default': load_scenario('default'), 'realistic': load_scenario('realistic'),
              'all': every_switch_on()}
    functions = {}
    for preset in presets:  # all interleaved: the 80 % and 85 % compare them
        for name, function in kernels(chosen[preset], gains).items():
            functions[preset, name] = function
    every = best_rates(functions, BATCH)
    rates = {preset: {name: every[preset, name] for _, name in functions if _ == preset}
             for preset in presets}
    for preset, label in presets.items():
        diverged = FastRunner(chosen[preset]).run(gains)['diverged'].mean()
        print_rates(f'{label}, batch of {BATCH:,} stable candidates', rates[preset], diverged)

    scenarios = robust_scenarios()
    robust_gains = stable_candidates(ROBUST_CANDIDATES, seed=1)
    plains = [EpisodeRunner(scenario) for scenario in scenarios]
    fast = FastRunner(scenarios)
    episodes = len(scenarios) * ROBUST_CANDIDATES
    robust = best_rates({
        'today threaded': lambda: [p.run(robust_gains, parallel=True) for p in plains],
        'today serial': lambda: [p.run(robust_gains, parallel=False) for p in plains],
        'fast threaded': lambda: fast.run(robust_gains, parallel=True),
        'fast serial': lambda: fast.run(robust_gains, parallel=False)}, episodes)
    blocks = -(-episodes // BLOCK)
    print_rates(f'(c) robust-style: {len(scenarios)} scenarios x {ROBUST_CANDIDATES} '
                f'candidates in one call ({episodes} pairs in {blocks} blocks of {BLOCK})',
                robust, fast.run(robust_gains)['diverged'].mean())

    print_robust_run()
    difference = max(largest_difference([load_scenario()], gains[:200]),
                     largest_difference(scenarios, robust_gains))
    fast_default = rates['default']['fast threaded']
    fast_realistic = rates['realistic']['fast threaded']
    switches = fast_realistic / fast_default
    print(f"(e) largest relative MSE difference to today's kernel: {difference:.1e}")
    print(f'    {verdict(fast_default >= EPISODES_PER_SECOND_GOAL)} >= '
          f'{EPISODES_PER_SECOND_GOAL:,.0f} episodes/s at batch {BATCH:,} (default, threaded): '
          f'{fast_default:,.0f}')
    print(f'    {verdict(switches >= SWITCHES_GOAL)} realistic >= {SWITCHES_GOAL:.0%} of default '
          f'(fast, threaded): {fast_realistic:,.0f} / {fast_default:,.0f} = {switches:.1%}')
    print_all_switches(rates['all'], rates['default'])
    return 0


def print_all_switches(on: dict[str, float], off: dict[str, float]) -> None:
    """Print (f): the fast kernel with every switch on against them off, and the verdict."""
    threaded = on['fast threaded'] / off['fast threaded']
    serial = on['fast serial'] / off['fast serial']
    print(f'(f) every switch on / every switch off (fast kernel): threaded '
          f"{on['fast threaded']:,.0f} / {off['fast threaded']:,.0f} = {threaded:.1%}, serial "
          f"{on['fast serial']:,.0f} / {off['fast serial']:,.0f} = {serial:.1%}")
    print(f'    {verdict(threaded >= ALL_SWITCHES_GOAL)} every switch on >= '
          f'{ALL_SWITCHES_GOAL:.0%} of every switch off (fast, threaded): {threaded:.1%}')


if __name__ == '__main__':
    sys.exit(main())
