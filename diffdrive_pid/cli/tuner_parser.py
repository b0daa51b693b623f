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
The ``tuner`` command line: its parser, the node parameters it gives, and their checks.

``build_parser`` adds the options in the order ``--help`` lists them, a group per helper;
``parameter_defaults`` turns the parsed line into the ``tuner`` node's parameters and
``check_options`` refuses, before any work, what no run can use (``UsageError``, exit 2),
``graph_list`` and ``running_nodes`` among it. ``cli.tuner`` re-exports them.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from diffdrive_pid.cli.common import add_node_arguments, add_preset_option, ArgumentParser
from diffdrive_pid.cli.live import add_live_arguments
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.scenario import MAX_SEED, quote
from diffdrive_pid.core.scenario_set import parse_aggregate
from diffdrive_pid.physics import check_plant
from diffdrive_pid.tuning.cluster import add_cluster_arguments, check_cluster
from diffdrive_pid.tuning.optimizers import ALGORITHMS
from diffdrive_pid.tuning.runs import BACKENDS

MAX_GRAPHS = 64
TUNE_LATERAL = {None: -1, False: 0, True: 1}  # --[no-]tune-lateral -> the tune_lateral parameter
# The warm_start parameter when there is none: a double array (an empty list would be a byte
# array to rclpy, which no -p warm_start:=[...] could then set); -1 as for the other options.
NO_WARM_START = (-1.0,)
RULE_WARM_START = 'rule'  # --warm-start rule: the gains of core.rule


def build_parser(doc: str) -> ArgumentParser:
    """
    Return the command-line parser of ``tuner``.

    ``doc`` is ``cli.tuner``'s module docstring: its first paragraph is the description, the
    paragraphs from its third on are the epilog.
    """
    parser = ArgumentParser(prog='tuner', description=doc.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=doc.split('\n\n', 2)[2])
    add_problem_arguments(parser)
    add_graph_arguments(parser)
    add_search_arguments(parser)
    add_output_arguments(parser)
    add_robust_arguments(parser)
    add_safe_arguments(parser)
    add_live_arguments(parser, 'the search (convergence, best episode)')
    parser.add_argument('--quiet', action='store_true', help='print only the result')
    return parser


def add_problem_arguments(parser: ArgumentParser) -> None:
    """Add the algorithm, the scenario (path, files, preset) and the seed."""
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


def add_graph_arguments(parser: ArgumentParser) -> None:
    """Add where episodes run: the backend, graphs, renamed nodes, plant, cluster."""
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


def add_search_arguments(parser: ArgumentParser) -> None:
    """Add the search's budget, warm start and ``--[no-]tune-lateral``."""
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


def add_output_arguments(parser: ArgumentParser) -> None:
    """Add the output folder, ``--set-best``, ``--overwrite`` and ``--record``."""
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


def add_robust_arguments(parser: ArgumentParser) -> None:
    """Add robust tuning: the scenario set, its aggregate, the margins, ``--certify``."""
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


def add_safe_arguments(parser: ArgumentParser) -> None:
    """Add safe tuning on a live graph (``cli/safe_tuning.py``)."""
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
