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
``evaluate``: one closed-loop episode on the core model, as a table or one JSON object.

    evaluate --gains KP1 KI1 KD1 KP2 KI2 KD2 [K_LAT] [--trajectory circle|sine]
             [--config FILE] [--preset NAME] [--plant model|mujoco] [--json]
    evaluate --paper-gains ga|abc ...     # Table 3 / Table 5
    evaluate --gains-file gains.yaml ...  # a controller parameter file (tuner output)
    evaluate --rule-gains ...             # the no-search rule of core.rule (margin-based)
    evaluate ... --scenarios SET.yaml [--holdout] [--aggregate mean|worst|cvar:ALPHA]

A seventh gain is the lateral gain ``k_lat`` (1/m; MODEL.md, "Converging to the path"); with
six, ``k_lat`` is the scenario's ``controller.lateral_gain`` (a gains file with
``lateral_gain`` gives seven). One episode prints the MSE, cross-track and effort tables, its
outcome (``tracked | lost | limit_cycle | diverged``) and the margins of both linearised loops
(``core.margins``; in ``--json`` under ``margins``). With ``--scenarios`` every training
scenario of the set (or, with ``--holdout``, every held-out one) is run: one row each, then
the aggregate and the held-out style summary (outcome fractions, MSE and cross-track
quantiles, peak torque);
``--cluster ray`` runs them as Ray tasks, one per scenario (the same records).
``--plant mujoco`` runs the episodes on MuJoCo (``diffdrive_pid.physics``) instead of the
core's model; the margins are always the model's linearised loops.
``--rule-gains`` takes the gains of ``core.rule`` (pole placement on the linearised loops, the
fastest bandwidth with a 45 deg phase margin) for the scenario, or for a set's nominal paths
within its bounds and delay margin, and prints the rule's bandwidths and margins first.
"""

from __future__ import annotations

import argparse
import json
import sys

from diffdrive_pid.cli.common import add_preset_option, ArgumentParser, run_main
from diffdrive_pid.core.errors import RunFailure, UsageError
from diffdrive_pid.core.gains import check_gains, gains_from_parameter_file, paper_gains
from diffdrive_pid.core.report_format import format_gains, format_metrics_table
from diffdrive_pid.core.scenario import load_scenario

LATERAL_GAIN_INDEX = 6  # k_lat, the seventh entry of a gains vector


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--trajectory``, ``--config`` and ``--preset``."""
    parser.add_argument('--trajectory', metavar='SHAPE',
                        help="reference shape: circle | sine (default: the scenario's)")
    parser.add_argument('--config', metavar='FILE', help='scenario YAML merged over the preset')
    add_preset_option(parser)


def add_gains_arguments(parser: argparse.ArgumentParser, rule: bool = False) -> None:
    """Add the exclusive ``--gains``, ``--paper-gains``, ``--gains-file`` (``--rule-gains``)."""
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument('--gains', nargs='+', metavar='K',
                       help='six gains: kp1 ki1 kd1 kp2 ki2 kd2 (velocity, then azimuth), '
                            "and optionally k_lat (1/m; default: the scenario's "
                            'controller.lateral_gain)')
    group.add_argument('--paper-gains', choices=('ga', 'abc'),
                       help='the published gains of Table 3 (ga) or Table 5 (abc)')
    group.add_argument('--gains-file', metavar='FILE',
                       help="a controller parameter file, e.g. a tuner's gains.yaml")
    if rule:
        group.add_argument('--rule-gains', action='store_true',
                           help='the no-search rule: pole placement on the linearised loops, '
                                'the fastest bandwidth with a 45 deg phase margin')


def gains_from_arguments(args: argparse.Namespace) -> list[float]:
    """Return the 6 or 7 gains of ``--gains``, ``--paper-gains`` or ``--gains-file``."""
    if args.paper_gains:
        return paper_gains(args.paper_gains)
    if args.gains_file:
        return gains_from_parameter_file(args.gains_file)
    return check_gains(args.gains, '--gains')


def scenario_from_arguments(args: argparse.Namespace):
    """Return the scenario named by ``--preset``, ``--config`` and ``--trajectory``."""
    return load_scenario(args.preset, args.config, args.trajectory)


def switches_line(scenario) -> str:
    """One line naming the deployable switches of ``scenario`` (MODEL.md), or that none is on."""
    controller, sensing, robot = scenario.controller, scenario.sensing, scenario.robot
    parts = []
    if robot.tau_max:
        parts.append(f'tau_max {robot.tau_max:g} N m')
    if controller.torque_limit:
        parts.append(f'torque_limit {controller.torque_limit:g} N m')
    if controller.antiwindup_strategy != 'none':
        parts.append(controller.antiwindup_strategy)
    if controller.derivative_filter_time_constant:
        parts.append(f'Tf {controller.derivative_filter_time_constant:g} s')
    if controller.lateral_gain:
        parts.append(f'lateral_gain {controller.lateral_gain:g} 1/m')
    if controller.delay_compensation != 'none':
        parts.append(f'delay_compensation {controller.delay_compensation}')
    if sensing.pose_noise_stddev or sensing.yaw_noise_stddev:
        parts.append(f'noise {sensing.pose_noise_stddev:g} m / {sensing.yaw_noise_stddev:g} rad '
                     f'(seed {sensing.seed})')
    if sensing.delay_samples:
        parts.append(f'delay {sensing.delay_samples} sample'
                     f'{"s" if sensing.delay_samples > 1 else ""}')
    if scenario.cost.effort_weight or scenario.cost.smoothness_weight:
        parts.append(f'effort weights {scenario.cost.effort_weight:g} / '
                     f'{scenario.cost.smoothness_weight:g}')
    return 'switches: ' + (', '.join(parts) if parts else "none (the paper's ideal loop)")


def episode_report(scenario, gains, record: dict, plant: str = 'model') -> str:
    """
    Return the table ``evaluate`` and ``episode`` print (``plant`` named unless the model).

    The gains line shows ``k_lat`` when there is one: a seventh gain, or the scenario's
    ``controller.lateral_gain`` when it is not 0.
    """
    on = '' if plant == 'model' else f' on {plant}'
    shown = list(gains)
    if len(shown) == LATERAL_GAIN_INDEX and scenario.controller.lateral_gain:
        shown.append(scenario.controller.lateral_gain)
    title = (f'{scenario.trajectory.shape}{on}, distance_error={scenario.distance_error}, '
             f'{scenario.n_steps + 1} samples of {scenario.sampling.dt:g} s\n'
             f'  {switches_line(scenario)}\n'
             f'  gains: {format_gains(shown)}')
    return format_metrics_table(record, title)


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``evaluate``."""
    parser = ArgumentParser(prog='evaluate', description=__doc__.split('\n\n')[0].strip(),
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    add_gains_arguments(parser, rule=True)
    add_scenario_arguments(parser)
    parser.add_argument('--scenarios', metavar='FILE',
                        help='a scenario set YAML (or a name in config/scenario_sets): one '
                             'episode per scenario')
    parser.add_argument('--holdout', action='store_true',
                        help="with --scenarios: the set's held-out scenarios")
    parser.add_argument('--aggregate', default='mean', metavar='mean|worst|cvar:ALPHA',
                        help='with --scenarios: how the costs fold into one (default: mean)')
    parser.add_argument('--plant', default='model', metavar='model|mujoco',
                        help="the robot: the core's model (default) or MuJoCo")
    from diffdrive_pid.tuning.cluster import add_cluster_arguments
    add_cluster_arguments(parser, 'with --scenarios, one task per scenario')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    return parser


def evaluate(argv: list[str] | None = None) -> int:
    """Parse, run the episodes on the core, print the result."""
    args = build_parser().parse_args(argv)
    from diffdrive_pid.tuning.cluster import check_cluster
    from diffdrive_pid.physics import check_plant, episode_runner
    check_plant(args.plant)
    check_cluster(args.cluster, args.ray_address)
    if args.cluster != 'none' and not args.scenarios:
        raise UsageError('--cluster ray needs --scenarios (one episode is not worth a cluster)')
    if args.scenarios:
        return evaluate_set(args)
    if args.holdout:
        raise UsageError('--holdout needs --scenarios')
    scenario = scenario_from_arguments(args)
    rule = None
    if args.rule_gains:
        from diffdrive_pid.tuning.rule import rule_gains
        rule = rule_gains([scenario])
        gains = list(rule.gains)
    else:
        gains = gains_from_arguments(args)
    record = episode_runner(scenario, args.plant).run([gains]).record(0)
    print_record(record, scenario, gains, args.json, args.plant, rule)
    return 0


def rule_fields(rule) -> dict:
    """Return the ``--json`` keys of the rule's result: ``rule`` (or nothing without it)."""
    if rule is None:
        return {}
    return {'rule': {'gains': list(rule.gains), 'bandwidth_rad_s': rule.bandwidth_rad_s,
                     'phase_margin_deg': rule.phase_margin_deg,
                     'delay_margin_s': rule.delay_margin_s}}


def print_rule(rule) -> None:
    """Print the rule's bandwidths and margins (nothing without a rule)."""
    if rule is not None:
        from diffdrive_pid.tuning.rule import rule_line
        print(f'rule gains (pole placement, linearised loops): {rule_line(rule)}')


def evaluate_set(args: argparse.Namespace) -> int:
    """Run the gains on every scenario of a set; print the table (or JSON) and the summary."""
    from diffdrive_pid.core.metrics import record_cost
    from diffdrive_pid.tuning.robust import evaluate_scenarios, labelled_results
    from diffdrive_pid.core.holdout import holdout_line, path_lines, set_summary
    from diffdrive_pid.core.scenario_set import load_scenario_set, parse_aggregate
    if args.trajectory:
        raise UsageError('--trajectory and --scenarios do not mix: the set names its paths')
    how = parse_aggregate(args.aggregate)
    scenario_set = load_scenario_set(args.scenarios,
                                     None if args.preset == 'default' else args.preset,
                                     args.config)
    rule = None
    if args.rule_gains:
        from diffdrive_pid.tuning.rule import set_rule_gains
        rule = set_rule_gains(scenario_set)
    gains = list(rule.gains) if rule is not None else gains_from_arguments(args)
    which = 'holdout' if args.holdout else 'training'
    scenarios = scenario_set.holdout if args.holdout else scenario_set.training
    if not scenarios:
        raise UsageError(f'{scenario_set.source}: the set has no held-out scenarios')
    labels = scenario_set.holdout_labels if args.holdout else scenario_set.training_labels
    overrides = (scenario_set.holdout_overrides if args.holdout
                 else scenario_set.training_overrides)
    if args.cluster == 'ray':
        from diffdrive_pid.tuning.cluster import RayCluster, RayEvaluator
        from diffdrive_pid.tuning.optimizers import StopOptimization
        cluster = RayCluster(args.ray_address)
        try:
            records = RayEvaluator(cluster, scenarios, args.plant).records(gains)
        except StopOptimization as error:
            raise RunFailure(error.message) from None
        finally:
            cluster.close()
    else:
        from diffdrive_pid.physics import runner_factory
        records = evaluate_scenarios(scenarios, gains, runner_factory(args.plant))
    costs = [record_cost(record, scenario.trajectory.t_end)
             for record, scenario in zip(records, scenarios)]
    aggregate_cost = float(how([costs])[0])
    summary = set_summary(records, scenario_set.holdout_paths if args.holdout
                          else scenario_set.training_paths)
    if args.json:
        print(json.dumps({'set': scenario_set.name, 'which': which, 'plant': args.plant,
                          'gains': gains,
                          'aggregate': str(how), 'aggregate_cost': aggregate_cost,
                          'summary': summary,
                          'results': labelled_results(labels, overrides, records),
                          **rule_fields(rule)}))
        return 0
    print_rule(rule)
    print(f'scenario set {scenario_set.name}, {len(scenarios)} {which} scenarios\n'
          f'  gains: {format_gains(gains)}')
    print(format_set_table(labels, records))
    print(f'  aggregate {how}: {aggregate_cost:.4e}')
    print(f'  {holdout_line(summary)}')
    for line in path_lines(summary):
        print(f'    {line}')
    return 0


def format_set_table(labels, records) -> str:
    """
    Return one row per scenario: MSE or divergence, cross-track RMS, outcome, effort.

    The effort columns are the peak torque, the torque total variation and the saturated
    fraction.
    """
    width = max([len('scenario')] + [len(label) for label in labels])
    lines = [f'  {"#":>3}  {"scenario":<{width}}  {"MSE":>11}  {"XT RMS [mm]":>11}  '
             f'{"outcome":>11}  {"peak [N m]":>10}  {"TV [N m]":>9}  {"saturated":>9}']
    for index, (label, record) in enumerate(zip(labels, records)):
        mse = (f'div {record["t_diverged"]:.2f} s' if record['diverged']
               else f'{record["mse"]:.4e}')
        peak, cross = record['peak_torque'], record.get('cross_track_rms')
        lines.append(f'  {index:>3}  {label:<{width}}  {mse:>11}  '
                     f'{"n/a" if cross is None else format(1e3 * cross, ".4g"):>11}  '
                     f'{record.get("outcome") or "n/a":>11}  '
                     f'{"n/a" if peak is None else format(peak, ".4f"):>10}  '
                     f'{record["torque_total_variation"]:>9.3g}  '
                     f'{record["saturated_fraction"] or 0.0:>9.3f}')
    return '\n'.join(lines)


def format_margins_table(margins: dict) -> str:
    """Return the margins of both linearised loops (``core.margins``) as a table."""
    def cell(value, form, scale=1.0):
        return 'inf' if value is None else format(value * scale, form)
    lines = ['  margins (linearised sampled loops)  gain  phase [deg]  delay [ms]  crossover '
             '[rad/s]  stable']
    for loop, values in margins.items():
        lines.append(f'  {loop:<34}{cell(values["gain_margin"], ".3g"):>6}  '
                     f'{cell(values["phase_margin_deg"], ".1f"):>11}  '
                     f'{cell(values["delay_margin_s"], ".2f", 1e3):>10}  '
                     f'{cell(values["crossover_rad_s"], ".3g"):>17}  '
                     f'{"yes" if values["stable"] else "NO"}')
    return '\n'.join(lines)


def print_record(record: dict, scenario, gains, as_json: bool, plant: str = 'model',
                 rule=None) -> None:
    """
    Print an episode's metrics and margins: one JSON object, or the tables.

    What ``evaluate`` and ``episode`` print. Both carry ``cross_track_rms``,
    ``cross_track_max`` and ``outcome`` beside the MSEs (the record's own keys) and the margins
    of both linearised loops of ``scenario`` with ``gains`` (``tuning.margins``; in JSON under
    ``margins``); the table's gains line shows ``k_lat`` when there is one. ``rule``: the
    rule's result (``tuning.rule``), printed first (JSON: under ``rule``).
    """
    from diffdrive_pid.tuning.margins import loop_margins, margins_record
    margins = margins_record(loop_margins(scenario, gains))
    if as_json:
        print(json.dumps(dict(record, margins=margins, **rule_fields(rule))))
        return
    print_rule(rule)
    print(episode_report(scenario, gains, record, plant))
    print(format_margins_table(margins))


def main() -> int:
    """Entry point of ``evaluate``."""
    return run_main(lambda: evaluate(sys.argv[1:]))


__all__ = ['add_gains_arguments', 'add_scenario_arguments', 'episode_report', 'evaluate',
           'gains_from_arguments', 'main', 'print_record', 'scenario_from_arguments',
           'UsageError']
