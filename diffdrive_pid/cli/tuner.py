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
``tuner``: tuning of the six PID gains by resetting and scoring episodes (GA, ABC, ...).

    tuner --algo ga|abc|cmaes|de|pso|neldermead|random [--trajectory circle|sine]
          [--config FILE] [--preset NAME] [--algo-config FILE]
          [--scenarios SET.yaml [--aggregate mean|worst|cvar:ALPHA]]
          [--min-phase-margin DEG] [--min-delay-margin S]
          [--seed N] [--backend model|graph [--graph inprocess | --set-best]]
          [--graphs NS,...|K] [--plant model|mujoco]
          [--cluster none|ray [--ray-address auto|HOST:PORT]] [--iterations N]
          [--population N] [--evaluations N] [--warm-start K K K K K K | rule]
          [--output DIR [--overwrite]] [--record | --no-record] [--ros-args ...]

GA (Table 2) and ABC (Table 4) run the paper's iteration budgets unless ``--evaluations N``
is given; the library algorithms (CMA-ES, differential evolution, particle swarm, Nelder-Mead,
random search) default to 4,120 episodes, ABC's budget. Every algorithm scores exactly ``N``
candidates with ``--evaluations N``. ``--warm-start`` is a start point for any of them (the
first member or sample, the CMA-ES mean, the Nelder-Mead start); ``--warm-start rule`` starts
from the no-search rule of ``core.rule`` (pole placement on the linearised loops, within the
bounds and the required margins).

With ``--scenarios`` the cost is the aggregate over the set's training scenarios, and the best
gains are checked on its held-out sample at the end (``holdout`` in summary.json, always on
the tuning's plant). ``--plant mujoco`` scores every episode on MuJoCo instead of the core's
model (``diffdrive_pid.physics``; with ``--backend graph --graph inprocess`` the graph's
simulator is ``mujoco_simulator``). ``--cluster ray`` scores each batch as Ray tasks (a local
Ray instance sized to this machine, or the cluster at ``--ray-address``); the results are the
same bit for bit. ``--min-phase-margin`` / ``--min-delay-margin`` rank
every candidate whose linearised loops miss them below every candidate that meets them.

On a running graph (``--backend graph`` without ``--graph inprocess``) the controller gets
the gains it had back at the end, or the best ones with ``--set-best``.

Every option is also a ROS parameter of the ``tuner`` node (``--ros-args -p seed:=3``).
Writes ``gains.yaml`` (a controller parameter file), ``summary.json`` and, with
``--record``, ``run.mcap`` into the output folder (default
``runs/<date-time>-<algo>-<shape>-seed<N>``). A folder that already holds a run's files is
refused unless ``--overwrite``, which removes them before the run starts.
Exit status: 0 done, 2 bad input, 1 a graph fault ended the run, 130/143 stopped by
SIGINT/SIGTERM (the best result so far is written either way).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, replace
import math
from pathlib import Path
import sys
from typing import Any

from diffdrive_pid.cli.common import ArgumentParser, fail, print_error, ros_args_split, run_main
from diffdrive_pid.core.errors import RunFailure, UsageError
from diffdrive_pid.core.metrics import DIVERGED_COST
from diffdrive_pid.core.report_format import format_gains, format_metrics_table
from diffdrive_pid.core.scenario import load_scenario, MAX_SEED, quote
from diffdrive_pid.core.scenario_set import (holdout_line, holdout_summary, load_scenario_set,
                                             parse_aggregate)
from diffdrive_pid.physics import check_plant, episode_runner, runner_factory
from diffdrive_pid.tuning.backends import Backend
from diffdrive_pid.tuning.cluster import add_cluster_arguments, check_cluster
from diffdrive_pid.tuning.margins import python_control
from diffdrive_pid.tuning.optimizers import ALGORITHMS, StopOptimization
from diffdrive_pid.tuning.robust import CONSTRAINED_COST
from diffdrive_pid.tuning.runs import (algorithm_settings, BACKENDS, default_output_dir,
                                       ITERATION_KEYS, prepare_run_dir, summary, TuningRun,
                                       write_results)
from diffdrive_pid.tuning.stop import StopSignals
import numpy as np

EXIT_FAILED = 1
MAX_GRAPHS = 64
PRINT_EVERY = 10
# The warm_start parameter when there is none: a double array (an empty list would be a byte
# array to rclpy, which no -p warm_start:=[...] could then set); -1 as for the other options.
NO_WARM_START = (-1.0,)
RULE_WARM_START = 'rule'  # --warm-start rule: the gains of core.rule


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``tuner``."""
    parser = ArgumentParser(prog='tuner', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=__doc__.split('\n\n', 2)[2])
    parser.add_argument('--algo', required=True, metavar='|'.join(ALGORITHMS),
                        help='optimizer: ga (Table 2), abc (Table 4), cmaes, de, pso, '
                             'neldermead or random')
    parser.add_argument('--trajectory', default='', metavar='SHAPE',
                        help="reference shape: circle | sine (default: the scenario's, circle)")
    parser.add_argument('--config', default='', metavar='FILE',
                        help='scenario YAML merged over the preset')
    parser.add_argument('--preset', default='default', help='scenario preset (default: default)')
    parser.add_argument('--algo-config', default='', metavar='FILE',
                        help='algorithm settings YAML (default: config/<algo>.yaml)')
    parser.add_argument('--seed', type=int, default=0, help='random seed (default: 0)')
    parser.add_argument('--backend', default='model', metavar='model|graph',
                        help='model: batches on the in-process core (default); graph: '
                             'episodes on the ROS node graph')
    parser.add_argument('--graph', default='', metavar='inprocess',
                        help='with --backend graph: start the three nodes in this process')
    parser.add_argument('--graphs', default='', metavar='NS1,NS2,...|K',
                        help='with --backend graph: score each batch on these running graphs '
                             '(namespaces) at once; with --graph inprocess: start K graphs')
    parser.add_argument('--plant', default='model', metavar='model|mujoco',
                        help="the robot the episodes run on: the core's model (default) or "
                             'MuJoCo')
    add_cluster_arguments(parser, "run each batch's episodes")
    parser.add_argument('--iterations', type=int, default=-1,
                        help="generations (ga) or cycles (abc) (default -1: the table's 100)")
    parser.add_argument('--population', type=int, default=-1,
                        help='population (ga), colony size (abc), popsize (cmaes, de, pso) or '
                             "batch size (random) (default -1: the settings file's)")
    parser.add_argument('--evaluations', type=int, default=-1, metavar='N',
                        help='budget in episodes, used exactly (default -1: the settings '
                             "file's; 0: the algorithm's default, the table's iterations for "
                             'ga and abc, 4120 for the others)')
    parser.add_argument('--warm-start', nargs='+', default=None, metavar='K',
                        help="start point kp1 ki1 kd1 kp2 ki2 kd2, or 'rule': the gains of the "
                             'linearised-loop rule (core.rule) (default: none)')
    parser.add_argument('--output', default='', metavar='DIR',
                        help='output folder (default: '
                             'runs/<date-time>-<algo>-<trajectory>-seed<N>)')
    parser.add_argument('--set-best', action='store_true',
                        help='with --backend graph on a running graph: leave the best gains on '
                             'the controller (default: put back the gains it had)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace the run already in --output (its files are removed '
                             'first); without it such a folder is refused')
    parser.add_argument('--record', action=argparse.BooleanOptionalAction, default=False,
                        help='also write run.mcap: progress, run parameters and the best '
                             "gains' episode through the node graph (default: off)")
    parser.add_argument('--scenarios', default='', metavar='FILE',
                        help='scenario set YAML (or a name in config/scenario_sets): tune one '
                             'cost over its training scenarios, check the held-out ones')
    parser.add_argument('--aggregate', default='mean', metavar='mean|worst|cvar:ALPHA',
                        help='how --scenarios costs fold into one (default: mean)')
    parser.add_argument('--min-phase-margin', type=float, default=-1.0, metavar='DEG',
                        help='required phase margin of both linearised loops (default -1: the '
                             "set's constraints.min_phase_margin, else none; 0: none)")
    parser.add_argument('--min-delay-margin', type=float, default=-1.0, metavar='S',
                        help='required delay margin of both loops, on top of the modelled '
                             "sensing delay (default -1: the set's, else none; 0: none)")
    parser.add_argument('--quiet', action='store_true', help='print only the result')
    return parser


def parameter_defaults(args: argparse.Namespace) -> dict[str, Any]:
    """Return the node parameters, with the command line's values as their defaults."""
    return {'algo': args.algo, 'trajectory': args.trajectory, 'config': args.config,
            'preset': args.preset, 'algo_config': args.algo_config, 'seed': args.seed,
            'backend': args.backend, 'graph': args.graph, 'graphs': args.graphs,
            'plant': args.plant,
            'cluster': args.cluster, 'ray_address': args.ray_address,
            'iterations': args.iterations,
            'population': args.population, 'evaluations': args.evaluations,
            'warm_start': warm_start_gains(args.warm_start),
            'warm_start_rule': args.warm_start == [RULE_WARM_START],
            'output': args.output, 'overwrite': args.overwrite, 'record': args.record,
            'set_best': args.set_best,
            'scenarios': args.scenarios, 'aggregate': args.aggregate,
            'min_phase_margin': args.min_phase_margin,
            'min_delay_margin': args.min_delay_margin}


def warm_start_gains(words: list[str] | None) -> list[float]:
    """
    Return the ``warm_start`` parameter of ``--warm-start`` (``NO_WARM_START`` if none or rule).

    Raises ``UsageError`` unless ``words`` is six numbers or ``rule``.
    """
    if words is None or words == [RULE_WARM_START]:
        return list(NO_WARM_START)
    if len(words) != 6:
        raise UsageError(f'argument --warm-start: expected 6 arguments (kp1 ki1 kd1 kp2 ki2 '
                         f'kd2) or {RULE_WARM_START}, got {len(words)}')
    try:
        return [float(word) for word in words]
    except ValueError:
        raise UsageError(f'argument --warm-start: expected six numbers or {RULE_WARM_START}, '
                         f'got {" ".join(words)[:60]}') from None


def check_options(options: dict[str, Any]) -> None:
    """Raise ``UsageError`` for an option no run can use (before any work is done)."""
    if options['algo'] not in ALGORITHMS:
        raise UsageError(f'unknown algorithm {options["algo"]!r} '
                         f'(known: {", ".join(ALGORITHMS)})')
    if options['backend'] not in BACKENDS:
        raise UsageError(f'unknown backend {options["backend"]!r} (known: {", ".join(BACKENDS)})')
    if options['graph'] not in ('', 'inprocess'):
        raise UsageError(f'unknown --graph {options["graph"]!r} (known: inprocess)')
    if options['graph'] and options['backend'] != 'graph':
        raise UsageError('--graph inprocess needs --backend graph')
    graph_list(options)
    check_plant(options['plant'])
    if options['plant'] != 'model' and options['backend'] == 'graph' and not options['graph']:
        raise UsageError('--plant with --backend graph needs --graph inprocess (a running '
                         "graph's plant is whichever simulator node it runs)")
    check_cluster(options['cluster'], options['ray_address'])
    if options['cluster'] != 'none' and options['backend'] != 'model':
        raise UsageError('--cluster ray needs --backend model (a graph backend runs its '
                         'episodes on its node graph)')
    if options['seed'] < 0:
        raise UsageError(f'--seed must be >= 0, got {options["seed"]}')
    if options['seed'] > MAX_SEED:  # a ROS integer parameter is 64 bits
        raise UsageError(f'--seed must be < 2^63, got {quote(options["seed"])}')
    if options['evaluations'] < -1:
        raise UsageError("--evaluations must be >= 0 (or -1: the settings file's), got "
                         f'{options["evaluations"]}')
    warm = list(options['warm_start'])
    if warm != list(NO_WARM_START) and (len(warm) != 6 or not all(
            isinstance(g, (int, float)) and math.isfinite(g) for g in warm)):
        raise UsageError(f'--warm-start needs six finite gains (kp1 ki1 kd1 kp2 ki2 kd2), '
                         f'got {warm}')
    parse_aggregate(options['aggregate'])
    for name in ('min_phase_margin', 'min_delay_margin'):
        value = options[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value) or (value < 0 and value != -1):
            raise UsageError(f'--{name.replace("_", "-")} must be a number >= 0 (or -1: the '
                             f"set's), got {value!r}")
    if options['scenarios'] and options['trajectory']:
        raise UsageError('--trajectory and --scenarios do not mix: the set names its paths')
    if options['warm_start_rule'] and warm != list(NO_WARM_START):
        raise UsageError('warm_start and warm_start_rule do not mix: give six gains or rule')


class ProgressPrinter:
    """Print a progress line every ``PRINT_EVERY`` iterations and at the last one."""

    def __init__(self, total_iterations: int, episodes_per_evaluation: int = 1,
                 budget: int = 0) -> None:
        self.total = total_iterations
        self.episodes_per_evaluation = episodes_per_evaluation  # scenarios in a set
        self.budget = budget  # evaluations; 0: the iterations end the run
        self.next_line = 0  # with a budget: the evaluations due for the next line
        self.last = (0, 0.0)  # evaluations and elapsed seconds at the previous line

    def due(self, record) -> bool:
        """
        Return True if ``record`` gets a line.

        Every ``PRINT_EVERY``-th iteration and the last; with a budget, the first iteration
        and each tenth of the budget instead (iterations differ in size between algorithms).
        """
        if not self.budget:
            return not record.iteration % PRINT_EVERY or record.iteration == self.total
        if record.evaluations < self.next_line and record.evaluations < self.budget:
            return False
        step = max(1, self.budget // PRINT_EVERY)
        self.next_line = (record.evaluations // step + 1) * step
        return True

    def __call__(self, record, best_x, elapsed: float) -> None:
        """Print the line of ``record`` if it is due; the rate is since the previous line."""
        if not self.due(record):
            return
        evaluations, seconds = record.evaluations - self.last[0], elapsed - self.last[1]
        self.last = (record.evaluations, elapsed)
        rate = (evaluations * self.episodes_per_evaluation / seconds if seconds > 0
                else float('nan'))
        if record.best_cost >= CONSTRAINED_COST:
            best = '(margins not met)'
        elif record.best_cost >= DIVERGED_COST:
            best = '   (all diverged)'
        else:
            best = f'{record.best_cost:.4e}'
        if self.budget:
            where = (f'iteration {record.iteration:4d}  evaluations '
                     f'{record.evaluations:6d}/{self.budget}')
        else:
            where = (f'iteration {record.iteration:4d}/{self.total}  evaluations '
                     f'{record.evaluations:6d}')
        print(f'{where}  best cost {best}  {rate:8.0f} episodes/s', flush=True)


def tune(argv: list[str]) -> int:
    """Parse, tune, write the results; returns the exit status."""
    ours, ros_args = ros_args_split(argv)
    args = build_parser().parse_args(ours)
    check_options(parameter_defaults(args))
    # From here to the exit a signal only sets a flag: during start-up it stops the run before
    # any work, after the results are written it changes neither them nor the exit status.
    with StopSignals(final=True) as stop:
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        from diffdrive_pid.ros.node_support import namespace_clock_remap
        rclpy.init(args=['tuner'] + namespace_clock_remap(ros_args),
                   signal_handler_options=SignalHandlerOptions.NO)
        node = None
        try:
            from diffdrive_pid.ros.tuner import TunerNode
            node = TunerNode(parameter_defaults(args))
            options = node.settings()
            check_options(options)
            return tune_with_node(node, options, quiet=args.quiet, stop=stop)
        finally:
            if node is not None:
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()


def build_backend(options: dict[str, Any], scenario, settings, node, stop: StopSignals,
                  scenario_set=None) -> Backend:
    """Return the chosen backend over its problem: one scenario, or a set (``RobustProblem``)."""
    from diffdrive_pid.tuning.robust import MarginConstraints
    constraints = MarginConstraints(**required_margins(options, scenario_set))
    single = scenario_set is None and not constraints.active
    if options['backend'] == 'graph':
        from diffdrive_pid.ros.graph_problem import GraphBackend, GraphProblem
        namespaces, count = graph_list(options)
        graph = GraphProblem(node, scenario, settings.lower, settings.upper, stop=stop,
                             inprocess=options['graph'] == 'inprocess', plant=options['plant'],
                             namespaces=namespaces, count=count)
        problem = graph if single else robust_problem(
            options, scenario, settings, scenario_set, constraints, graph.views(
                scenario_set.training if scenario_set is not None else [scenario]))
        return GraphBackend(problem, graph)
    remote = None
    if options['cluster'] == 'ray':
        from diffdrive_pid.tuning.cluster import RayCluster, RayEvaluator
        from diffdrive_pid.tuning.robust import fast_runner
        scenarios = scenario_set.training if scenario_set is not None else [scenario]
        vectorised = options['plant'] == 'model' and fast_runner(scenarios) is not None
        remote = RayEvaluator(RayCluster(options['ray_address']), scenarios, options['plant'],
                              vectorised=vectorised, stop=stop)
    return Backend(model_problem(options, scenario, settings, scenario_set, constraints, remote),
                   cluster=remote)


def model_problem(options: dict[str, Any], scenario, settings, scenario_set, constraints,
                  remote):
    """Return the in-process (or Ray) problem: one scenario's, or a set's robust one."""
    from diffdrive_pid.tuning.problem import TrackingProblem
    plant = options['plant']
    single = scenario_set is None and not constraints.active
    if single and remote is not None:
        return TrackingProblem(scenario, settings.lower, settings.upper, remote.runner(0))
    scenarios = scenario_set.training if scenario_set is not None else [scenario]
    problems = [TrackingProblem(s, settings.lower, settings.upper, episode_runner(s, plant))
                for s in scenarios]
    if single:
        return problems[0]
    return robust_problem(options, scenario, settings, scenario_set, constraints, problems,
                          remote)


def robust_problem(options: dict[str, Any], scenario, settings, scenario_set, constraints,
                   problems, remote=None):
    """Return the ``RobustProblem`` over per-scenario ``problems`` (a set, or margins)."""
    from diffdrive_pid.tuning.robust import fast_runner, RobustProblem
    labels = scenario_set.training_labels if scenario_set is not None else [
        scenario.trajectory.shape]
    nominal = scenario_set.nominal if scenario_set is not None else [scenario]
    scenarios = scenario_set.training if scenario_set is not None else [scenario]
    local = options['backend'] == 'model' and options['plant'] == 'model' and remote is None
    fast = fast_runner(scenarios) if local else None
    return RobustProblem(problems, labels, options['aggregate'], settings.lower, settings.upper,
                         constraints, nominal, fast, remote)


def graph_list(options: dict[str, Any]) -> tuple[list[str], int]:
    """
    Return ``--graphs`` as (namespaces of running graphs, number of in-process graphs).

    With ``--graph inprocess`` it is a count K (default 1); otherwise namespaces such as
    ``/robot1,/robot2`` (default: the one graph under the root names).
    """
    text = options['graphs'].strip()
    if text and options['backend'] != 'graph':
        raise UsageError('--graphs needs --backend graph')
    if options['graph'] == 'inprocess':
        if not text:
            return [], 1
        if not text.isdigit() or not 1 <= int(text) <= MAX_GRAPHS:
            raise UsageError(f'--graphs with --graph inprocess must be a count from 1 to '
                             f'{MAX_GRAPHS}, got {quote(text)}')
        return [], int(text)
    namespaces = [name.strip() for name in text.split(',')] if text else []
    for name in namespaces:
        if not name.startswith('/') or not all(_ros_name(part) for part in name[1:].split('/')):
            raise UsageError(f'--graphs: {quote(name)} is not a ROS namespace (like /robot1)')
    if len(set(namespaces)) != len(namespaces):
        raise UsageError('--graphs names a namespace twice')
    return namespaces, 1


def _ros_name(token: str) -> bool:
    """Tell whether ``token`` is a valid ROS name token (a letter or _, then word chars)."""
    return bool(token) and (token[0].isalpha() or token[0] == '_') and all(
        c.isalnum() or c == '_' for c in token) and token.isascii()


def required_margins(options: dict[str, Any], scenario_set=None) -> dict[str, float]:
    """Return the margin constraints: the options', or (for -1) the set's, else none."""
    given = scenario_set.constraints if scenario_set is not None else {}
    return {name: float(given.get(name, 0.0) if options[name] == -1 else options[name])
            for name in ('min_phase_margin', 'min_delay_margin')}


def tune_with_node(node, options: dict[str, Any], quiet: bool = False,
                   stop: StopSignals | None = None) -> int:
    """Run the tuning described by the node's parameters (``stop``: the caller's signals)."""
    algorithm = options['algo']
    warm_start = list(options['warm_start'])
    settings = algorithm_settings(
        algorithm, options['algo_config'] or None,
        None if options['iterations'] == -1 else options['iterations'],
        None if options['population'] == -1 else options['population'],
        None if options['evaluations'] == -1 else options['evaluations'],
        None if warm_start == list(NO_WARM_START) else warm_start)
    scenario_set = None
    if options['scenarios']:
        scenario_set = load_scenario_set(
            options['scenarios'], None if options['preset'] == 'default' else options['preset'],
            options['config'] or None)
        scenario = scenario_set.training[0]
        if scenario_set.bounds is not None and not options['algo_config']:
            settings = replace(settings, lower=scenario_set.bounds[0],
                               upper=scenario_set.bounds[1])
            settings.check()  # a warm start must lie within the set's bounds too
    else:
        scenario = load_scenario(options['preset'], options['config'] or None,
                                 options['trajectory'] or None)
    if options['warm_start_rule']:
        settings = rule_warm_start(settings, scenario, scenario_set, options, quiet)
    name = scenario_set.name if scenario_set is not None else scenario.trajectory.shape
    output = prepare_run_dir(options['output']
                             or default_output_dir(algorithm, name, f'seed{options["seed"]}'),
                             options['overwrite'])
    if stop is not None:
        return run_tuning(node, options, algorithm, settings, scenario, output, stop, quiet,
                          scenario_set)
    with StopSignals() as stop:
        return run_tuning(node, options, algorithm, settings, scenario, output, stop, quiet,
                          scenario_set)


def rule_warm_start(settings, scenario, scenario_set, options: dict[str, Any], quiet: bool):
    """
    Return ``settings`` warm-started at the gains of ``core.rule``.

    On the set's nominal paths (``set_rule_gains``) or the one scenario, within the settings'
    bounds, with a phase margin of at least ``RULE_PHASE_MARGIN`` and the required margins.
    """
    from diffdrive_pid.tuning.rule import rule_gains, rule_line, RULE_PHASE_MARGIN, set_rule_gains
    # The search is over the six PID gains with k_lat the scenario's: the rule's six for it.
    if scenario_set is not None:
        rule = set_rule_gains(scenario_set, settings.lower, settings.upper,
                              lateral_fraction=None)
    else:
        required = required_margins(options)
        rule = rule_gains([scenario], settings.lower, settings.upper,
                          max(RULE_PHASE_MARGIN, required['min_phase_margin']),
                          required['min_delay_margin'], lateral_fraction=None)
    if not quiet:
        print(f"warm start: the rule's gains {format_gains(rule.pid_gains)} "
              f'({rule_line(rule)})', flush=True)
    settings = replace(settings, warm_start=tuple(rule.pid_gains))
    settings.check()
    return settings


def run_tuning(node, options: dict[str, Any], algorithm: str, settings, scenario, output: Path,
               stop: StopSignals, quiet: bool, scenario_set=None) -> int:
    """Search, write the results, report; ``stop`` is set by SIGINT or SIGTERM."""
    try:
        backend = build_backend(options, scenario, settings, node, stop, scenario_set)
    except StopOptimization as stopped:  # a signal before the graph was up: no result at all
        print(f'tuner: {stopped.message} before the search started: nothing written',
              file=sys.stderr, flush=True)
        return stop.exit_status
    problem = backend.problem
    python_control()  # now, not in the margins after a signal (2 s on a quiet machine)
    recording = None
    result = None
    try:
        run = TuningRun(algorithm, settings, options['seed'], problem, stop)
        if options['record']:
            from diffdrive_pid.ros.run_recording import RunRecording
            recording = RunRecording(node, output / 'run.mcap', scenario, algorithm=algorithm,
                                     settings=asdict(settings), seed=run.seed,
                                     backend=options['backend'])
        budget = run.optimizer.budget
        total = getattr(settings, ITERATION_KEYS.get(algorithm, ''), 0)

        def progress(record, best_x, elapsed) -> None:
            message = node.publish_progress(record, best_x, elapsed)
            if recording is not None:
                recording.progress(message)

        run.progress.append(progress)
        if not quiet:
            print(start_line(options, algorithm, scenario, scenario_set, budget, total),
                  flush=True)
            scenarios = len(scenario_set.training) if scenario_set is not None else 1
            run.progress.append(ProgressPrinter(total, scenarios, budget))
        result = run.run()
        metrics = final_metrics(backend, result, recording, scenario, options['plant'])
        mcap_file = None
        if recording is not None:  # finished first: summary.json names it only if it is whole
            try:
                recording.close(result.best_x if result_has_gains(result) else None,
                                result.status)
                mcap_file = recording.path.name
            except RunFailure as error:
                print(f'tuner: warning: {error}', file=sys.stderr, flush=True)
                recording = None
        extra = {'plant': options['plant'],
                 'gains_file': 'gains.yaml' if result_has_gains(result) else None,
                 'mcap_file': mcap_file, **backend.summary()}
        if result_has_gains(result) and result.status != 'failed':
            extra.update(robust_results(backend, result.best_x, scenario, scenario_set,
                                        options))
        data = summary(run, result, scenario, options['backend'], metrics, extra)
        write_results(output, result.best_x, data, scenario.to_dict()['controller'])
    finally:
        finished = result is not None and result_has_gains(result)
        if recording is not None:  # after a failure: finish it, a write error only warns
            try:
                recording.close(result.best_x if finished else None,
                                result.status if result is not None else 'failed')
            except RunFailure as error:
                print(f'tuner: warning: {error}', file=sys.stderr, flush=True)
        if options['set_best'] and finished:
            backend.put_back(result.best_x)
        backend.close()
    report(output, result, metrics, quiet, recording)
    report_checks(data)
    if result.status == 'interrupted':
        return stop.exit_status
    if result.status == 'failed':
        print_error(result.message)
        return EXIT_FAILED
    return 0


def start_line(options: dict[str, Any], algorithm: str, scenario, scenario_set,
               budget: int, total: int) -> str:
    """Return the line the tuner prints as the search starts: what, with what, how long."""
    what = (f'scenario set {scenario_set.name} ({len(scenario_set.training)} training '
            f'scenarios, aggregate {options["aggregate"]})' if scenario_set is not None
            else scenario.trajectory.shape)
    length = f'{budget} evaluations' if budget else f'{total} iterations'
    on = '' if options['plant'] == 'model' else f', {options["plant"]} plant'
    if options['cluster'] != 'none':
        on += f', {options["cluster"]} cluster'
    return (f'tuning {what} with {algorithm} ({options["backend"]} '
            f'backend{on}), seed {options["seed"]}, {length}')


def report_checks(data: dict) -> None:
    """Print what ``summary.json`` says beyond the gains: graph notes, held-out, margins."""
    notes = data.get('graph_notes')
    if notes:
        print(f'tuner: warning: {notes["episodes"]} episode notes from the graph (summary.json '
              f'graph_notes), first: {notes["notes"][0]}', file=sys.stderr, flush=True)
    if data.get('holdout') is not None:
        print(f'held-out check: {holdout_line(data["holdout"])}', flush=True)
    if data.get('margins') is not None:
        print(f'margins: {margins_line(data["margins"])}', flush=True)


def robust_results(backend: Backend, gains, scenario, scenario_set,
                   options: dict[str, Any]) -> dict:
    """
    Return the summary's robust-tuning keys for the best ``gains``.

    ``margins``: both loops' margins about each nominal path (``core.margins``); with a set,
    ``scenario_set``, ``aggregate``, ``training`` (the record on each training scenario, from
    the problem's backend) and ``holdout`` (the records on the held-out sample, on the core's
    model or with ``--plant mujoco`` on MuJoCo, with their ``holdout_summary``).
    """
    from diffdrive_pid.tuning.margins import loop_margins, margins_record
    from diffdrive_pid.tuning.robust import evaluate_scenarios, labelled_results
    nominal = scenario_set.nominal if scenario_set is not None else [scenario]
    out: dict[str, Any] = {
        'margins': {s.trajectory.shape: margins_record(loop_margins(s, gains)) for s in nominal},
        'constraints': required_margins(options, scenario_set)}
    if scenario_set is None:
        return out
    problem = backend.problem
    training = problem.scenario_records(gains)
    remote = backend.cluster
    if remote is not None and scenario_set.holdout:
        from diffdrive_pid.tuning.cluster import RayEvaluator
        holdout = RayEvaluator(remote.cluster, scenario_set.holdout, options['plant']).records(
            gains)
    else:
        holdout = evaluate_scenarios(scenario_set.holdout, gains,
                                     runner_factory(options['plant']))
    out.update({
        'scenario_set': {'name': scenario_set.name, 'source': scenario_set.source,
                         'preset': scenario_set.preset},
        'aggregate': str(problem.aggregate),
        'training': labelled_results(scenario_set.training_labels,
                                     scenario_set.training_overrides, training),
        'training_summary': holdout_summary(training),
        'holdout': None if not holdout else dict(
            holdout_summary(holdout), backend=options['plant'],
            results=labelled_results(scenario_set.holdout_labels,
                                     scenario_set.holdout_overrides, holdout))})
    return out


def margins_line(margins: dict) -> str:
    """Return one line of the worst phase and delay margin per nominal path."""
    from diffdrive_pid.tuning.margins import min_margins
    parts = []
    for shape, record in margins.items():
        phase, delay = min_margins(record)
        if phase == -math.inf:
            parts.append(f'{shape}: a linearised loop is unstable')
        else:
            parts.append(f'{shape}: phase {phase:.1f} deg, delay {delay * 1e3:.1f} ms')
    return '; '.join(parts) + ' (worse loop, linearised)'


def result_has_gains(result) -> bool:
    """Return True if the run scored at least one candidate."""
    return bool(np.all(np.isfinite(result.best_x)))


def final_metrics(backend: Backend, result, recording, scenario,
                  plant: str = 'model') -> dict | None:
    """
    Return the best gains' metrics from the problem's own backend (or ``None``).

    With a recording, that final episode runs through the node graph while it is recorded:
    the graph backend's own graph, or, for the model backend, one started in this process.
    A stopped run skips the recorded episode so that it ends at once.
    """
    if not result_has_gains(result) or result.status == 'failed':
        return None
    try:
        metrics = backend.problem.metrics(result.best_x)
        if recording is not None and result.status != 'interrupted':
            own = backend.episode_client()
            if own is not None:
                client, executor, namespace = own
                recording.episode(client, executor, result.best_x, namespace)
            else:
                from diffdrive_pid.ros.graph import InProcessGraph
                from diffdrive_pid.ros.graph_problem import INPROCESS_NAMESPACE
                with InProcessGraph(scenario, quiet=True, namespace=INPROCESS_NAMESPACE,
                                    plant=plant) as graph:
                    graph.add_node(recording.node)
                    client = graph.client()
                    client.wait_for_graph()
                    recording.episode(client, graph.executor, result.best_x, graph.namespace)
                    client.close()
        return metrics
    except Exception as error:  # a graph fault after the search still writes the results
        result.status, result.message = 'failed', f'final episode: {error}'
        return None


def report(output: Path, result, metrics: dict | None, quiet: bool, recording=None) -> None:
    """Print the best gains, their metrics and where the files went."""
    if result.status == 'interrupted':
        print(f'{result.message}: keeping the best of {result.evaluations} evaluations',
              flush=True)
    files = [f'{output}/summary.json']
    if result_has_gains(result):
        print(f'best gains after {result.evaluations} evaluations: '
              f'{format_gains(result.best_x)}')
        if metrics is not None:
            print(format_metrics_table(metrics))
            if metrics['diverged']:
                print('warning: every candidate diverged; gains.yaml holds the least bad '
                      'ones. The stable region is small (see docs/model.md): try more '
                      'iterations, another seed or narrower bounds (lower/upper in the '
                      'algorithm settings).', flush=True)
        files.insert(0, f'{output}/gains.yaml')
    if recording is not None:
        files.append(str(recording.path))
    print(f'results: {", ".join(files)}', flush=True)


def main() -> int:
    """Entry point of ``tuner``."""
    return run_main(lambda: tune(sys.argv[1:]))


__all__ = ['build_parser', 'fail', 'main', 'tune']
