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
``tuner --backend graph --safe``: safe tuning on a live graph (``tuning.safe``).

Starts from the certified gains of ``--safe-start FILE`` (refused without a passing
certificate beside it), runs at most ``--safe-budget`` episodes on the running graph (or
``--graph inprocess``, e.g. ``--plant mujoco`` as a stand-in robot, with ``--config`` the
robot's scenario), proposes only gains that meet the margins (phase 30 deg, delay one sample)
on the model and lie in the trust region of gains already run without a violation; the model
that predicts is the ``--scenarios`` set's (``identified_set.yaml`` of ``identify``), else the
scenario's. An episode that is not ``tracked`` or leaves ``--max-cross-track`` is a violation;
one that leaves it is ended there (``/controller/stop`` holds zero effort until the next
episode). After a violation the search shrinks and goes back to the best certified gains: a
safe improvement is certified before it becomes the best. At the end the best gains are
certified again (``certify``'s checks on the set, or ``robust_default``): they are written as
``gains.yaml`` only if they pass; otherwise ``gains.yaml`` holds the certified start again, and
the summary says so. ``summary.json`` lists every live episode (gains, cross-track RMS and
maximum, outcome, violation, why an improvement was not certified, where one was aborted,
trust radius).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from diffdrive_pid.cli.common import print_warning
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.gains import gains_from_parameter_file
from diffdrive_pid.tuning.runs import write_results
from diffdrive_pid.tuning.search import fit_warm_start, SearchSpace

EXIT_NOT_IMPROVED = 0


def run_safe(node, options: dict[str, Any], settings, scenario_set, output: Path,
             stop) -> int:
    """Run the safe search on the live graph; write the certified result; return the status."""
    from diffdrive_pid.core.scenario import load_scenario
    from diffdrive_pid.experiments.certification import (certificate_files,
                                                         certification_problem, certify,
                                                         DEFAULT_SET, load_thresholds)
    from diffdrive_pid.core.scenario_set import load_scenario_set, resolve_set_path
    from diffdrive_pid.tuning.optimizers import StopOptimization
    from diffdrive_pid.tuning.robust import margin_deficit, MarginConstraints
    from diffdrive_pid.tuning.safe import safe_search, SafeSettings
    from diffdrive_pid.tuning.search import LATERAL_GAIN_BOUNDS
    if options['backend'] != 'graph':
        raise UsageError('--safe runs on a live graph: add --backend graph')
    if not options['safe_start']:
        raise UsageError('--safe needs --safe-start GAINS_FILE: certified gains to start from')
    start = gains_from_parameter_file(options['safe_start'])
    problem = certification_problem(start, options['safe_start'])
    if problem:
        raise UsageError(f'--safe-start {options["safe_start"]} is not certified ({problem}): '
                         'safe tuning starts only from certified gains')
    live_scenario = load_scenario(options['preset'], options['config'] or None,
                                  options['trajectory'] or None)
    lateral = tuple(scenario_set.lateral_bounds) if scenario_set is not None and \
        scenario_set.lateral_bounds else LATERAL_GAIN_BOUNDS
    space = SearchSpace(settings.lower, settings.upper, lateral)  # k_lat is searched too
    start = list(fit_warm_start(start, space, live_scenario.controller.lateral_gain,
                                '--safe-start'))
    safe = SafeSettings(budget=options['safe_budget'], max_cross_track=options['max_cross_track'],
                        seed=options['seed']).checked()
    nominal = scenario_set.nominal if scenario_set is not None else [live_scenario]
    constraints = MarginConstraints(30.0, min(s.sampling.dt for s in nominal))
    from diffdrive_pid.cli.tuner import build_backend
    live_backend = build_backend(dict(options, min_phase_margin=0.0, min_delay_margin=0.0,
                                      abort_cross_track=safe.max_cross_track),
                                 live_scenario, space, node, stop, None)
    model_backend = build_backend(dict(options, backend='model', plant='model'),
                                  scenario_set.training[0] if scenario_set else live_scenario,
                                  space, node, stop, scenario_set)
    lower, upper = space.bounds()
    modelled = scenario_set.training if scenario_set is not None else [live_scenario]
    set_file = resolve_set_path(options['scenarios'] or DEFAULT_SET)
    certify_set = scenario_set or load_scenario_set(set_file)
    thresholds = load_thresholds(None)

    def certified(gains) -> str:
        certificate = certify(gains, certify_set, set_file, thresholds, 'model', 'gains.yaml')
        return '' if certificate['verdict'] == 'pass' else '; '.join(certificate['failed'])
    try:
        result = safe_search(start, lambda gains: live_backend.problem.episode(gains),
                             model_backend.problem.evaluate,
                             lambda gains: margin_deficit(nominal, gains, constraints), safe,
                             lower, upper, stopped=lambda: stop.requested,
                             predicted_violation=ModelCheck(modelled, start,
                                                            safe.max_cross_track),
                             certified=certified)
    except StopOptimization as stopped:
        raise UsageError(f'--safe: the graph failed: {stopped.message}') from None
    finally:
        live_backend.close()
        model_backend.close()
    certificate = certify(result.best, certify_set, set_file, thresholds, 'model',
                          'gains.yaml')
    kept = result.best
    if certificate['verdict'] != 'pass':
        print_warning('the best safe gains failed certification ('
                      + '; '.join(certificate['failed']) + '): gains.yaml keeps the start')
        kept = start
        certificate = certify(kept, certify_set, set_file, thresholds, 'model', 'gains.yaml')
    data = safe_summary(result, start, kept, certificate, options)
    write_results(output, kept, data, live_scenario.to_dict()['controller'],
                  certificate_files(certificate))
    first = result.episodes[0].record.get('cross_track_rms')
    print(f'safe tuning: {len(result.episodes)} live episodes, {result.violations} '
          f'violations; cross-track RMS {millimetres(first)} at the start, '
          f'{millimetres(result.best_score)} at the best ({result.status}); '
          f'certificate: {certificate["verdict"]} -> {output}/gains.yaml')
    if result.status == 'unsafe_start':
        print_warning(result.message)
    return stop.exit_status if result.status == 'interrupted' else EXIT_NOT_IMPROVED


def millimetres(metres: float | None) -> str:
    """Return ``metres`` as millimetres for a line of text (``-`` when not measured)."""
    return f'{1e3 * metres:.2f} mm' if metres is not None and math.isfinite(metres) else '-'


class ModelCheck:
    """
    The model's verdict on a candidate, before it runs live.

    Safe when every scenario is ``tracked`` and no further off the path than
    ``PREDICTED_SHARE`` of the live bound, or than the certified start is there (a scenario
    that starts off the path is off it at first whatever the gains).
    """

    def __init__(self, scenarios, start, max_cross_track: float) -> None:
        from diffdrive_pid.tuning.safe import PREDICTED_SHARE
        from diffdrive_pid.core.episode import EpisodeRunner
        self.scenarios = scenarios
        self.runners = {id(s): EpisodeRunner(s) for s in scenarios}  # built once, not per call
        self.allowed = [max(PREDICTED_SHARE * max_cross_track, record['cross_track_max'] or 0.0)
                        for record in self.records(start)]

    def records(self, gains) -> list[dict]:
        """Return the model's record of ``gains`` on each scenario."""
        from diffdrive_pid.tuning.robust import evaluate_scenarios
        return evaluate_scenarios(self.scenarios, gains, lambda s: self.runners[id(s)])

    def __call__(self, gains) -> str:
        """Return why the model expects ``gains`` to violate, or ``''``."""
        from diffdrive_pid.tuning.safe import violation_of
        for record, allowed in zip(self.records(gains), self.allowed):
            problem = violation_of(record, allowed)
            if problem:
                return problem
        return ''


def safe_summary(result, start, kept, certificate: dict, options: dict[str, Any]) -> dict:
    """Return ``summary.json`` of a safe search."""
    from diffdrive_pid.core.control import ALL_GAIN_NAMES
    episodes = [{'gains': episode.gains, 'violation': episode.violation,
                 'uncertified': episode.uncertified,
                 'predicted_cost': episode.predicted, 'radius': episode.radius,
                 **{key: episode.record.get(key) for key in (
                     'outcome', 'cross_track_rms', 'cross_track_max', 'mse', 'aborted')}}
                for episode in result.episodes]
    start_rms = result.episodes[0].record.get('cross_track_rms')
    return {'algorithm': 'safe', 'status': result.status, 'message': result.message,
            'gain_names': list(ALL_GAIN_NAMES), 'best_gains': [float(g) for g in kept],
            'start_gains': start, 'best_safe_gains': result.best,
            'gains_file': 'gains.yaml', 'live_episodes': len(result.episodes),
            'violations': result.violations,
            'cross_track_rms_start': start_rms, 'cross_track_rms_best': result.best_score,
            'improvement': (1 - result.best_score / start_rms) if start_rms else None,
            'certificate': {'verdict': certificate['verdict'], 'failed': certificate['failed'],
                            'file': 'certificate.json'},
            'settings': {'budget': options['safe_budget'],
                         'max_cross_track': options['max_cross_track'],
                         'seed': options['seed'], 'plant': options['plant']},
            'episodes': episodes}
