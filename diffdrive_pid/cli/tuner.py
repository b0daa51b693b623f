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

import contextlib
from dataclasses import asdict, replace
from pathlib import Path
import sys
from typing import Any

from diffdrive_pid.cli import tuner_parser
from diffdrive_pid.cli.common import ArgumentParser, fail, print_error, ros_args_split, run_main
from diffdrive_pid.cli.live import finish_live, start_live, tuning_view
from diffdrive_pid.cli.tuner_output import (ProgressPrinter, report, report_checks,
                                            required_margins, result_has_gains, robust_results,
                                            start_line)
from diffdrive_pid.cli.tuner_parser import (check_options, graph_list, NO_WARM_START,
                                            parameter_defaults, running_nodes)
from diffdrive_pid.core.errors import RunFailure, UsageError
from diffdrive_pid.core.report_format import format_gains
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.core.scenario_set import load_scenario_set
from diffdrive_pid.physics import episode_runner
from diffdrive_pid.tuning.backends import Backend
from diffdrive_pid.tuning.optimizers import StopOptimization
from diffdrive_pid.tuning.runs import (algorithm_settings, default_output_dir, ITERATION_KEYS,
                                       prepare_run_dir, release_output_dir, summary, TuningRun,
                                       write_results)
from diffdrive_pid.tuning.search import (fit_warm_start, full_gains, lateral_search,
                                         SearchSpace)
from diffdrive_pid.tuning.stop import StopSignals

EXIT_FAILED = 1


def build_parser() -> ArgumentParser:
    """Return the command-line parser of ``tuner`` (``tuner_parser``, with this docstring)."""
    return tuner_parser.build_parser(__doc__)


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
        extra, certificate_files = after_search(backend, result, best, recording, scenario,
                                                scenario_set, options)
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
    return exit_status(result, data, stop)


def after_search(backend: Backend, result, best, recording, scenario, scenario_set,
                 options: dict[str, Any]) -> tuple[dict, dict[str, str]]:
    """
    Return the summary's entries after the search (``extra``) and the certificate files.

    The plant, the files written, the backend's summary, the best gains' margins and held-out
    check (``robust_results``) and, with ``--certify``, the certificate; a step that fails
    marks ``result`` failed (``failed_after_search``) and the finished search is still written.
    """
    extra = {'plant': options['plant'],
             'gains_file': 'gains.yaml' if result_has_gains(result) else None,
             'mcap_file': recording.path.name if recording is not None else None,
             **backend.summary()}
    if result_has_gains(result) and result.status != 'failed':
        try:
            extra.update(robust_results(backend, result.best_x, scenario, scenario_set,
                                        options))
        except Exception as error:  # the finished search is still written
            failed_after_search(result, "the best gains' margins and held-out check", error)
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
    return extra, certificate_files


def exit_status(result, data: dict, stop: StopSignals) -> int:
    """Return the run's exit status: the signal's, 1 failed or not certified (said), else 0."""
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
