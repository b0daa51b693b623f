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
One tuning run as the experiments do it, and its record; what the experiments share.

``run_optimizer`` runs one optimizer (any of ``ALGORITHMS``) with a seed on a problem, at the
budget and bounds of its settings, times it and returns a ``RunRecord``: the run record of the
paper's report, the optimizer study and the validation. ``scaled_masses`` makes the perturbed
plants the report and the study score gains on; ``SHAPES`` and ``NAMES`` are the paths and
the algorithms' names in the reports.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from diffdrive_pid.core.scenario import merge, Scenario, scenario_from_dict
from diffdrive_pid.tuning.runs import algorithm_settings, TuningRun

SHAPES = ('circle', 'sine')
NAMES = {'ga': 'GA', 'abc': 'ABC', 'cmaes': 'CMA-ES', 'de': 'DE', 'pso': 'PSO',
         'neldermead': 'Nelder-Mead', 'random': 'random', 'rule': 'rule (no search)'}
MASS_KEYS = ('mc', 'mw', 'm', 'Im', 'Iw', 'Ic')  # masses and inertias scaled together


@dataclass
class RunRecord:
    """
    One tuning run: its best gains and cost, the budget used, wall time and history.

    ``best_gains`` are the searched variables: six, or seven when the problem searches
    ``k_lat`` (``search.SearchSpace``). The study adds its checks of the best gains:
    ``stable`` (both linearised loops stable on every nominal scenario of the problem), the
    worse loop's ``phase_margin_deg`` (-inf: unstable) and ``delay_margin_s`` over those
    scenarios, ``checks`` (per perturbed or held-out sample: outcome counts, diverged
    fraction, median MSE and cross-track RMS) and ``node``; the paper's report leaves them
    unset (``None``, empty).
    """

    algorithm: str
    problem: str  # a path ('circle', 'sine') or a scenario set's name
    seed: int
    best_gains: list[float]
    best_cost: float
    evaluations: int
    wall_time_s: float
    history_evaluations: list[int]
    history_cost: list[float]
    stable: bool | None = None
    phase_margin_deg: float | None = None
    delay_margin_s: float | None = None
    checks: dict[str, dict[str, Any]] = field(default_factory=dict)
    node: str = ''  # the Ray node the run ran on (``--cluster ray``), else ''


def run_optimizer(algorithm: str, problem: Any, seed: int, settings: Any = None,
                  problem_name: str = '') -> RunRecord:
    """
    Run ``algorithm`` with ``seed`` on ``problem``, timed; return its ``RunRecord``.

    ``settings`` fix the budget and the bounds (default: ``config/<algorithm>.yaml``, for GA
    and ABC the paper's budget); ``problem_name`` is the record's ``problem``.
    """
    if settings is None:
        settings = algorithm_settings(algorithm)
    tuning = TuningRun(algorithm, settings, seed, problem)
    result = tuning.run()
    return RunRecord(algorithm, problem_name, tuning.seed, [float(g) for g in result.best_x],
                     float(result.best_cost), int(result.evaluations), tuning.wall_time,
                     [int(h.evaluations) for h in result.history],
                     [float(h.best_cost) for h in result.history])


def scaled_masses(scenario: Scenario, factor: float) -> Scenario:
    """Return ``scenario`` with every mass and inertia (``MASS_KEYS``, ``robot.I``) scaled."""
    data = scenario.to_dict()
    robot = {key: data['robot'][key] * factor for key in MASS_KEYS}
    if 'I' in data['robot']:
        robot['I'] = data['robot']['I'] * factor
    return scenario_from_dict(merge(data, {'robot': robot}))


__all__ = ['MASS_KEYS', 'NAMES', 'run_optimizer', 'RunRecord', 'scaled_masses', 'SHAPES']
