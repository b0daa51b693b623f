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
``tuner``: tuning of the six PID gains (and ``k_lat``) by scoring episodes (GA, ABC, ...).

    tuner --algo ga|abc|cmaes|de|pso|neldermead|random [--trajectory circle|sine]
          [--config FILE] [--preset NAME] [--algo-config FILE]
          [--scenarios SET.yaml [--aggregate mean|worst|cvar:ALPHA]]
          [--min-phase-margin DEG] [--min-delay-margin S]
          [--seed N] [--backend model|graph [--graph inprocess | --set-best]]
          [--graphs NS,...|K] [--simulator-node NAME] [--controller-node NAME]
          [--trajectory-node NAME] [--plant model|mujoco]
          [--cluster none|ray [--ray-address auto|HOST:PORT]] [--iterations N]
          [--population N] [--evaluations N] [--warm-start K K K K K K [K_LAT] | rule]
          [--tune-lateral | --no-tune-lateral]
          [--output DIR [--overwrite]] [--record | --no-record]
          [--live [PORT] [--live-hold S] [--live-optional]] [--ros-args ...]

GA (Table 2) and ABC (Table 4) run the paper's iteration budgets unless ``--evaluations N``
is given; the library algorithms (CMA-ES, differential evolution, particle swarm, Nelder-Mead,
random search) default to 4,120 episodes, ABC's budget. Every algorithm scores exactly ``N``
candidates with ``--evaluations N``. ``--warm-start`` is a start point for any of them (the
first member or sample, the CMA-ES mean, the Nelder-Mead start); ``--warm-start rule`` starts
from the no-search rule of ``core.rule`` (pole placement on the linearised loops, within the
bounds and the required margins).

``--tune-lateral`` searches the lateral gain ``k_lat`` (MODEL.md, "Converging to the path") as
a seventh variable in its own bounds, [0, 20] 1/m (or a set's ``bounds.lateral_gain``, which
turns the search on by default; ``--no-tune-lateral`` turns it off); otherwise ``k_lat`` is
the scenario's ``controller.lateral_gain``. A warm start of seven gains needs the search.

With ``--scenarios`` the cost is the aggregate over the set's training scenarios, and the best
gains are checked on its held-out sample at the end (``holdout`` in summary.json, always on
the tuning's plant): the check passes (``holdout.passed``) only when every held-out episode is
``tracked``, and the tuner says in one line how many were not and how they ended.
``--plant mujoco`` scores every episode on MuJoCo instead of the core's model
(``diffdrive_pid.physics``; with ``--backend graph --graph inprocess`` the graph's
simulator is ``mujoco_simulator``). ``--cluster ray`` scores each batch as Ray tasks (a local
Ray instance sized to this machine, or the cluster at ``--ray-address``); the results are the
same bit for bit. ``--min-phase-margin`` / ``--min-delay-margin`` rank
every candidate whose linearised loops miss them below every candidate that meets them.

``--live [PORT]`` serves a live view of the search to Foxglove on ``ws://127.0.0.1:PORT``
(8765; ``experiments.live``): the convergence, the best gains' episode (path against the
reference, wheel torques) as they improve; ``--live-hold S`` keeps it up S s after the run;
a port it cannot serve is exit 2 unless ``--live-optional``. It changes no result.

On a running graph (``--backend graph`` without ``--graph inprocess``) the controller gets
the gains it had back at the end, or the best ones with ``--set-best``. Its nodes, if started
renamed (``-r __node:=sim2``), are named with ``--simulator-node``, ``--controller-node`` and
``--trajectory-node`` (relative to the graph's namespace, or absolute with one graph).

Every option is also a ROS parameter of the ``tuner`` node (``--ros-args -p seed:=3``).
Writes ``gains.yaml`` (a controller parameter file, ``lateral_gain`` included),
``summary.json`` (``best_gains``: the seven gains ``gain_names``, ``search``: the variables
and their bounds; the best record with its ``outcome``) and, with
``--record``, ``run.mcap`` into the output folder (default
``runs/<date-time>-<algo>-<shape>-seed<N>``). A folder that already holds a run's files is
refused unless ``--overwrite``, which removes them before the run starts; a folder another run
is writing to (its lock, ``tuning.runs.lock_output_dir``) is refused, naming its pid.
``--certify`` certifies the best gains at the end (``certify``'s checks on the run's set, or
``robust_default``, on the run's plant; ``certificate.json``, ``.md`` and ``.html``): gains
that fail, or of an interrupted run, are written as ``gains.uncertified.yaml`` with the
failed checks in its header, never as ``gains.yaml``. ``--backend graph --safe --safe-start
FILE`` tunes safely on the live graph instead of searching (``cli/safe_tuning.py``).
Exit status: 0 done, 2 bad input, 1 a graph fault ended the run, a step after the search
failed (the search is written, ``failed`` with the step's error), the gains failed
``--certify`` or stdout's reader went away (the run goes on, its output dropped), 128 + n
stopped by signal n: 130 SIGINT, 143 SIGTERM, 129 SIGHUP, 131 SIGQUIT, 138/140 SIGUSR1/2
(``tuning.stop``; the best result so far is written either way).
"""

from __future__ import annotations

import argparse
import contextlib
from dataclasses import asdict, replace
import math
from pathlib import Path
import sys
from typing import Any

from diffdrive_pid.cli.common import (add_node_arguments, add_preset_option, ArgumentParser,
                                      fail, print_error, ros_args_split, run_main)
from diffdrive_pid.cli.live import add_live_arguments, finish_live, start_live, tuning_view
from diffdrive_pid.cli.tuner_output import (ProgressPrinter, report, report_checks,
                                            required_margins, result_has_gains, robust_results,
                                            start_line)
from diffdrive_pid.core.errors import RunFailure, UsageError
from diffdrive_pid.core.report_format import format_gains
from diffdrive_pid.core.scenario import load_scenario, MAX_SEED, quote
from diffdrive_pid.core.scenario_set import load_scenario_set, parse_aggregate
from diffdrive_pid.physics import check_plant, episode_runner
from diffdrive_pid.tuning.backends import Backend
from diffdrive_pid.tuning.cluster import add_cluster_arguments, check_cluster
from diffdrive_pid.tuning.optimizers import ALGORITHMS, StopOptimization
from diffdrive_pid.tuning.runs import (algorithm_settings, BACKENDS, default_output_dir,
                                       ITERATION_KEYS, prepare_run_dir, release_output_dir,
                                       summary, TuningRun, write_results)
from diffdrive_pid.tuning.search import (fit_warm_start, full_gains, lateral_search,
                                         SearchSpace)
from diffdrive_pid.tuning.stop import StopSignals

EXIT_FAILED = 1
MAX_GRAPHS = 64
TUNE_LATERAL = {None: -1, False: 0, True: 1}  # --[no-]tune-lateral -> the tune_lateral parameter
# The warm_start parameter when there is none: a double array (an empty list would be a byte
# array to rclpy, which no -p warm_start:=[...] could then set); -1 as for the other options.
NO_WARM_START = (-1.0,)
RULE_WARM_START = 'rule'  # --warm-start rule: the gains of core.rule


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``tuner``."""
    parser = ArgumentParser(prog='tuner', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=__doc__.split('\n\n', 2)[2])
    parser.add_argument('--algo', default='', metavar='|'.join(ALGORITHMS),
                        help='optimizer: ga (Table 2), abc (Table 4), cmaes, de, pso, '
                             'neldermead or random (required but with --safe)')
    parser.add_argument('--trajectory', default='', metavar='SHAPE',
                        help="reference shape: circle | sine (default: the scenario's, circle)")
    parser.add_argument('--config', default='', metavar='FILE',
                        help='scenario YAML merged over the preset')
    add_preset_option(parser)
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
    add_node_arguments(parser)
    parser.add_argument('--plant', default='model', metavar='model|mujoco',
                        help="the robot the episodes run on: the core's model (default) or MuJoCo")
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
                        help="start point kp1 ki1 kd1 kp2 ki2 kd2 [k_lat], or 'rule': the gains "
                             'of the linearised-loop rule (core.rule) (default: none)')
    parser.add_argument('--tune-lateral', action=argparse.BooleanOptionalAction, default=None,
                        help='search k_lat too (a 7th variable, bounds [0, 20] 1/m or the '
                             "set's bounds.lateral_gain) (default: as the set says, else no)")
    parser.add_argument('--output', default='', metavar='DIR', help='output folder (default: '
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
    parser.add_argument('--certify', action='store_true',
                        help='certify the best gains at the end (certify: margins, held-out '
                             'outcomes, effort); gains that fail go to gains.uncertified.yaml')
    parser.add_argument('--safe', action='store_true',
                        help='--backend graph: safe tuning from certified gains (--safe-start), '
                             'a trust region checked on the model (cli/safe_tuning.py)')
    parser.add_argument('--safe-start', default='', metavar='GAINS_FILE',
                        help='--safe: the certified gains to start from')
    parser.add_argument('--safe-budget', type=int, default=30, metavar='N',
                        help='--safe: live episodes, the start included (default: 30)')
    parser.add_argument('--max-cross-track', type=float, default=0.1, metavar='M',
                        help='--safe: a live episode beyond this cross-track error (m) is a '
                             'violation (default: 0.1)')
    add_live_arguments(parser, 'the search (convergence, best episode)')
    parser.add_argument('--quiet', action='store_true', help='print only the result')
    return parser


def parameter_defaults(args: argparse.Namespace) -> dict[str, Any]:
    """Return the node parameters, with the command line's values as their defaults."""
    return {'algo': args.algo, 'trajectory': args.trajectory, 'config': args.config,
            'preset': args.preset, 'algo_config': args.algo_config, 'seed': args.seed,
            'backend': args.backend, 'graph': args.graph, 'graphs': args.graphs,
            'simulator_node': args.simulator_node, 'controller_node': args.controller_node,
            'trajectory_node': args.trajectory_node, 'plant': args.plant,
            'cluster': args.cluster, 'ray_address': args.ray_address,
            'iterations': args.iterations,
            'population': args.population, 'evaluations': args.evaluations,
            'warm_start': warm_start_gains(args.warm_start),
            'warm_start_rule': args.warm_start == [RULE_WARM_START],
            'output': args.output, 'overwrite': args.overwrite, 'record': args.record,
            'set_best': args.set_best, 'certify': args.certify, 'safe': args.safe,
            'safe_start': args.safe_start, 'safe_budget': args.safe_budget,
            'max_cross_track': args.max_cross_track,
            'scenarios': args.scenarios, 'aggregate': args.aggregate,
            'min_phase_margin': args.min_phase_margin,
            'min_delay_margin': args.min_delay_margin,
            'tune_lateral': TUNE_LATERAL[args.tune_lateral]}


def warm_start_gains(words: list[str] | None) -> list[float]:
    """
    Return the ``warm_start`` parameter of ``--warm-start`` (``NO_WARM_START`` if none or rule).

    Raises ``UsageError`` unless ``words`` is six or seven numbers (``k_lat`` last) or
    ``rule``.
    """
    if words is None or words == [RULE_WARM_START]:
        return list(NO_WARM_START)
    if len(words) not in (6, 7):
        raise UsageError(f'argument --warm-start: expected 6 arguments (kp1 ki1 kd1 kp2 ki2 '
                         f'kd2) or 7 (and k_lat) or {RULE_WARM_START}, got {len(words)}')
    try:
        return [float(word) for word in words]
    except ValueError:
        raise UsageError(f'argument --warm-start: expected six numbers or {RULE_WARM_START} '
                         f'(or seven, k_lat last), got {" ".join(words)[:60]}') from None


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
    running_nodes(options)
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
    if warm != list(NO_WARM_START) and (len(warm) not in (6, 7) or not all(
            isinstance(g, (int, float)) and math.isfinite(g) for g in warm)):
        raise UsageError(f'--warm-start needs six finite gains (kp1 ki1 kd1 kp2 ki2 kd2) or '
                         f'seven (and k_lat), got {warm}'[:200])
    if len(warm) == 7 and warm[6] < 0:
        raise UsageError(f'--warm-start: k_lat must be >= 0, got {warm[6]:g}')
    if options['tune_lateral'] not in (-1, 0, 1) or isinstance(options['tune_lateral'], bool):
        raise UsageError('tune_lateral must be -1 (as the set says), 0 (no) or 1 (search k_lat), '
                         f'got {options["tune_lateral"]!r}'[:200])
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


def tune(argv: list[str]) -> int:
    """Parse, tune, write the results; returns the exit status."""
    ours, ros_args = ros_args_split(argv)
    parser = build_parser()
    args = parser.parse_args(ours)
    if not args.algo:
        if not args.safe:
            parser.error('the following arguments are required: --algo')
        args.algo = 'abc'  # --safe: the bounds of its settings, not its search
    check_options(parameter_defaults(args))
    if args.live is not None and args.safe:
        raise UsageError('--live does not apply to --safe (it shows a search)')
    # From here to the exit a signal only sets a flag: during start-up it stops the run before
    # any work, after the results are written it changes neither them nor the exit status.
    with StopSignals(final=True) as stop:
        from diffdrive_pid.experiments.live import tuning_server
        live = start_live(args, tuning_server)  # a port it cannot serve: exit 2 before any work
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
            status = tune_with_node(node, options, quiet=args.quiet, stop=stop, live=live)
            finish_live(live, args, stop)
            return status
        finally:
            if live is not None:
                live.close()
            if node is not None:
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()


def build_backend(options: dict[str, Any], scenario, space: SearchSpace, node,
                  stop: StopSignals, scenario_set=None) -> Backend:
    """
    Return the chosen backend over its problem: one scenario, or a set (``RobustProblem``).

    ``space`` gives the problem's per-dimension bounds (six gains, or seven with ``k_lat``).
    """
    from diffdrive_pid.tuning.robust import MarginConstraints
    constraints = MarginConstraints(**required_margins(options, scenario_set))
    single = scenario_set is None and not constraints.active
    lower, upper = space.bounds()
    if options['backend'] == 'graph':
        from diffdrive_pid.ros.graph_problem import GraphBackend, GraphProblem
        namespaces, count = graph_list(options)
        graph = GraphProblem(node, scenario, lower, upper, stop=stop,
                             inprocess=options['graph'] == 'inprocess', plant=options['plant'],
                             namespaces=namespaces, count=count,
                             abort_cross_track=options.get('abort_cross_track'),
                             nodes=running_nodes(options))
        problem = graph if single else robust_problem(
            options, scenario, space, scenario_set, constraints, graph.views(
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
    return Backend(model_problem(options, scenario, space, scenario_set, constraints, remote),
                   cluster=remote)


def model_problem(options: dict[str, Any], scenario, space: SearchSpace, scenario_set,
                  constraints, remote):
    """Return the in-process (or Ray) problem: one scenario's, or a set's robust one."""
    from diffdrive_pid.tuning.problem import TrackingProblem
    plant = options['plant']
    single = scenario_set is None and not constraints.active
    lower, upper = space.bounds()
    if single and remote is not None:
        return TrackingProblem(scenario, lower, upper, remote.runner(0))
    scenarios = scenario_set.training if scenario_set is not None else [scenario]
    problems = [TrackingProblem(s, lower, upper, episode_runner(s, plant)) for s in scenarios]
    if single:
        return problems[0]
    return robust_problem(options, scenario, space, scenario_set, constraints, problems,
                          remote)


def robust_problem(options: dict[str, Any], scenario, space: SearchSpace, scenario_set,
                   constraints, problems, remote=None):
    """Return the ``RobustProblem`` over per-scenario ``problems`` (a set, or margins)."""
    from diffdrive_pid.tuning.robust import fast_runner, RobustProblem
    labels = scenario_set.training_labels if scenario_set is not None else [
        scenario.trajectory.shape]
    nominal = scenario_set.nominal if scenario_set is not None else [scenario]
    scenarios = scenario_set.training if scenario_set is not None else [scenario]
    local = options['backend'] == 'model' and options['plant'] == 'model' and remote is None
    fast = fast_runner(scenarios) if local else None
    lower, upper = space.bounds()
    return RobustProblem(problems, labels, options['aggregate'], lower, upper, constraints,
                         nominal, fast, remote)


def graph_list(options: dict[str, Any]) -> tuple[list[str], int]:
    """
    Return ``--graphs`` as (namespaces of running graphs, number of in-process graphs).

    With ``--graph inprocess`` it is a count K (default 1); otherwise namespaces such as
    ``/robot1,/robot2`` (default: the one graph under the root names).
    """
    text = options['graphs'].strip()
    if text.isdigit() and options['graph'] != 'inprocess':
        needed = '--graph inprocess' if options['backend'] == 'graph' else \
            '--backend graph --graph inprocess'
        raise UsageError(f'--graphs {text}: a count of graphs needs {needed} (running graphs '
                         'are named by namespace, like /robot1,/robot2)')
    if text and options['backend'] != 'graph':
        raise UsageError('--graphs needs --backend graph (running graphs by namespace, or a '
                         'count with --graph inprocess)')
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


def running_nodes(options: dict[str, Any]) -> dict[str, str]:
    """
    Return the running graph's node names by role (``--simulator-node`` ...), checked.

    Only a running graph's (``--backend graph`` without ``--graph inprocess``); an absolute
    name only with one graph (``--graphs`` names several namespaces).
    """
    from diffdrive_pid.records.names import NODES
    from diffdrive_pid.ros.messages import node_names
    nodes = node_names({role: options[f'{role}_node'] for role in NODES})
    renamed = [role for role, name in nodes.items() if name != role]
    if renamed and (options['backend'] != 'graph' or options['graph'] == 'inprocess'):
        raise UsageError(f'--{renamed[0]}-node names a node of a running graph: it needs '
                         '--backend graph without --graph inprocess')
    absolute = [role for role in renamed if nodes[role].startswith('/')]
    if absolute and len(graph_list(options)[0]) > 1:
        raise UsageError(f'--{absolute[0]}-node {nodes[absolute[0]]}: with --graphs, node '
                         "names are relative to each graph's namespace")
    return nodes


def _ros_name(token: str) -> bool:
    """Tell whether ``token`` is a valid ROS name token (a letter or _, then word chars)."""
    return bool(token) and (token[0].isalpha() or token[0] == '_') and all(
        c.isalnum() or c == '_' for c in token) and token.isascii()


def tune_with_node(node, options: dict[str, Any], quiet: bool = False,
                   stop: StopSignals | None = None, live=None) -> int:
    """
    Run the tuning described by the node's parameters (``stop``: the caller's signals).

    ``live``: an ``experiments.live.LiveServer`` that shows the search (``--live``), or None.
    """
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
    space = SearchSpace(settings.lower, settings.upper, lateral_search(
        options['tune_lateral'], scenario_set.lateral_bounds if scenario_set else None))
    if options['warm_start_rule']:
        settings = rule_warm_start(settings, space, scenario, scenario_set, options, quiet)
    elif settings.warm_start:
        settings = replace(settings, warm_start=fit_warm_start(
            settings.warm_start, space, scenario.controller.lateral_gain, '--warm-start'))
    name = scenario_set.name if scenario_set is not None else scenario.trajectory.shape
    output = prepare_run_dir(options['output']
                             or default_output_dir(algorithm, name, f'seed{options["seed"]}'),
                             options['overwrite'])  # locked until the run ends
    try:
        with contextlib.ExitStack() as stack:
            if stop is None:
                stop = stack.enter_context(StopSignals())
            if options['safe']:
                from diffdrive_pid.cli.safe_tuning import run_safe
                return run_safe(node, options, settings, scenario_set, output, stop)
            return run_tuning(node, options, algorithm, (settings, space), scenario, output,
                              stop, quiet, scenario_set, live)
    finally:
        release_output_dir(output)


def rule_warm_start(settings, space: SearchSpace, scenario, scenario_set,
                    options: dict[str, Any], quiet: bool):
    """
    Return ``settings`` warm-started at the gains of ``core.rule``.

    On the set's nominal paths (``set_rule_gains``) or the one scenario, within the settings'
    bounds, with a phase margin of at least ``RULE_PHASE_MARGIN`` and the required margins;
    fitted to ``space`` (``search.fit_warm_start``: with ``k_lat`` searched and a rule of six
    gains, the scenario's ``k_lat`` is the start's; a rule's ``k_lat`` is dropped when
    ``k_lat`` is not searched).
    """
    from diffdrive_pid.tuning.rule import (LATERAL_BANDWIDTH_FRACTION, rule_gains, rule_line,
                                           RULE_PHASE_MARGIN, set_rule_gains)
    # k_lat searched: the rule's own k_lat starts it; else the rule for the scenario's k_lat
    fraction = LATERAL_BANDWIDTH_FRACTION if space.tunes_lateral else None
    if scenario_set is not None:
        rule = set_rule_gains(scenario_set, settings.lower, settings.upper,
                              lateral_fraction=fraction)
    else:
        required = required_margins(options)
        rule = rule_gains([scenario], settings.lower, settings.upper,
                          max(RULE_PHASE_MARGIN, required['min_phase_margin']),
                          required['min_delay_margin'], lateral_fraction=fraction)
    if not quiet:
        print(f"warm start: the rule's gains {format_gains(rule.gains)} ({rule_line(rule)})",
              flush=True)
    settings = replace(settings, warm_start=fit_warm_start(
        rule.gains, space, scenario.controller.lateral_gain, "the rule's warm start",
        drop_lateral=True))
    settings.check()
    return settings


def run_tuning(node, options: dict[str, Any], algorithm: str, search, scenario, output: Path,
               stop: StopSignals, quiet: bool, scenario_set=None, live=None) -> int:
    """
    Search, write the results, report; ``stop`` is set by SIGINT or SIGTERM.

    ``search`` is ``(settings, space)``: the algorithm's settings and the ``SearchSpace``.
    Progress, ``summary.json``, ``gains.yaml`` and the recording carry the seven gains the
    controller runs with (``search.full_gains``); ``live`` (a ``LiveServer``) shows the search.
    """
    settings, space = search
    try:
        backend = build_backend(options, scenario, space, node, stop, scenario_set)
    except StopOptimization as stopped:  # a signal before the graph was up: no result at all
        print(f'tuner: {stopped.message} before the search started: nothing written',
              file=sys.stderr, flush=True)
        return stop.exit_status
    lateral = scenario.controller.lateral_gain  # k_lat when it is not searched
    recording = result = None
    try:
        run = TuningRun(algorithm, settings, options['seed'], backend.problem, stop)
        if options['record']:
            from diffdrive_pid.ros.run_recording import RunRecording
            recording = RunRecording(node, output / 'run.mcap', scenario, algorithm=algorithm,
                                     settings=asdict(settings), seed=run.seed,
                                     backend=options['backend'])

        def progress(record, best_x, elapsed) -> None:
            gains = None if best_x is None else full_gains(best_x, lateral)
            message = node.publish_progress(record, gains, elapsed)
            if recording is not None:
                recording.progress(message)

        run.progress.append(progress)
        view = add_watchers(run, options, scenario, scenario_set, space, quiet, live)
        result = run.run()
        if view is not None:
            view.finish(result.status)
        best = full_gains(result.best_x, lateral)
        metrics = final_metrics(backend, result, recording, scenario, options['plant'])
        if recording is not None and not close_recording(
                recording, best if result_has_gains(result) else None, result.status):
            recording = None  # finished first: summary.json names it only if it is whole
        extra = {'plant': options['plant'],
                 'gains_file': 'gains.yaml' if result_has_gains(result) else None,
                 'mcap_file': recording.path.name if recording is not None else None,
                 **backend.summary()}
        if result_has_gains(result) and result.status != 'failed':
            try:
                extra.update(robust_results(backend, result.best_x, scenario, scenario_set,
                                            options))
            except Exception as error:  # the finished search is still written
                failed_after_search(result, "the best gains' margins and held-out check",
                                    error)
        certificate_files = {}
        if options['certify'] and result_has_gains(result):
            try:
                certificate, certificate_files = certify_result(best, scenario_set, options,
                                                                result.status)
            except Exception as error:
                failed_after_search(result, 'the certification', error)
                certificate = {'verdict': 'not certified', 'failed': [result.message]}
            extra['certificate'] = certificate
            if certificate['verdict'] != 'pass':
                extra['gains_file'] = 'gains.uncertified.yaml'
        data = summary(run, result, scenario, options['backend'], metrics, extra)
        write_results(output, best, data, scenario.to_dict()['controller'], certificate_files)
    finally:
        finished = result is not None and result_has_gains(result)
        if recording is not None:  # after a failure: finish it, a write error only warns
            close_recording(recording, full_gains(result.best_x, lateral) if finished else None,
                            result.status if result is not None else 'failed')
        if options['set_best'] and finished:
            backend.put_back(result.best_x)
        backend.close()
    report(output, result, metrics, quiet, recording, best, data)
    report_checks(data)
    if result.status == 'interrupted':
        return stop.exit_status
    if result.status == 'failed':
        print_error(result.message)
        return EXIT_FAILED
    certificate = data.get('certificate')
    if certificate is not None and certificate['verdict'] != 'pass':
        for line in certificate['failed']:
            print_error(f'not certified: {line}')
        return EXIT_FAILED
    return 0


def add_watchers(run: TuningRun, options: dict[str, Any], scenario, scenario_set,
                 space: SearchSpace, quiet: bool, live):
    """
    Print the start line and add the progress printer (unless ``quiet``) to ``run``.

    With ``live`` (a ``LiveServer``) the live view is added last (it sees each iteration after
    the printer) and returned, to be finished with the run's status; else ``None``.
    """
    if not quiet:
        total = getattr(run.settings, ITERATION_KEYS.get(run.algorithm, ''), 0)
        print(start_line(options, run.algorithm, scenario, scenario_set, run.optimizer.budget,
                         total, space), flush=True)
        scenarios = len(scenario_set.training) if scenario_set is not None else 1
        run.progress.append(ProgressPrinter(total, scenarios, run.optimizer.budget))
    view = tuning_view(live, scenario, options['plant'], scenario.controller.lateral_gain)
    if view is not None:
        run.progress.append(view)
    return view


def certify_result(gains, scenario_set, options: dict[str, Any], status: str
                   ) -> tuple[dict, dict[str, str]]:
    """
    Certify the run's best gains on its set (``robust_default`` without one).

    Returns the summary's ``certificate`` entry and the certificate files. An interrupted run
    is not certified: its gains are the best so far, kept as uncertified.
    """
    from diffdrive_pid.experiments.certification import (certificate_files, certify,
                                                         DEFAULT_SET, load_thresholds)
    if status == 'interrupted':
        why = 'the run was interrupted before its gains could be certified'
        return {'verdict': 'not certified', 'failed': [why]}, {}
    from diffdrive_pid.core.scenario_set import load_scenario_set, resolve_set_path
    set_file = resolve_set_path(options['scenarios'] or DEFAULT_SET)
    if scenario_set is None:
        scenario_set = load_scenario_set(set_file)
    certificate = certify(gains, scenario_set, set_file, load_thresholds(None),
                          options['plant'], 'gains.yaml')
    entry = {'verdict': certificate['verdict'], 'failed': certificate['failed'],
             'file': 'certificate.json'}
    return entry, certificate_files(certificate)


def failed_after_search(result, step: str, error: Exception) -> None:
    """
    Mark the finished ``result`` ``failed`` by ``error`` in ``step``, after the search.

    The search's best, cost and history stay: the run writes them with this message, then
    says it on stderr and exits 1. A stopped run stays ``interrupted``, the failure added.
    """
    text = ' '.join(str(error).split())[:300] or type(error).__name__
    failure = f'after the search, {step} failed: {type(error).__name__}: {text}'
    if result.status == 'interrupted':  # the exit says the signal; the summary says both
        result.message = f'{result.message}; {failure}'
    else:
        result.status, result.message = 'failed', failure


def close_recording(recording, gains, status: str) -> bool:
    """Close the run's recording with its best ``gains``; False (and a warning) if it failed."""
    try:
        recording.close(gains, status)
        return True
    except RunFailure as error:
        print(f'tuner: warning: {error}', file=sys.stderr, flush=True)
        return False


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
                client, executor = own
                recording.episode(client, executor, result.best_x)
            else:
                from diffdrive_pid.ros.graph import InProcessGraph
                from diffdrive_pid.ros.graph_problem import INPROCESS_NAMESPACE
                with InProcessGraph(scenario, quiet=True, namespace=INPROCESS_NAMESPACE,
                                    plant=plant) as graph:
                    graph.add_node(recording.node)
                    client = graph.client()
                    client.wait_for_graph()
                    recording.episode(client, graph.executor, result.best_x)
                    client.close()
        return metrics
    except Exception as error:  # a graph fault after the search still writes the results
        result.status, result.message = 'failed', f'final episode: {error}'
        return None


def main() -> int:
    """Entry point of ``tuner``."""
    return run_main(lambda: tune(sys.argv[1:]))


__all__ = ['build_parser', 'fail', 'main', 'tune']
