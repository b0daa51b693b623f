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
``replay FILE.mcap``: the metrics, figures or messages of a recording (``records.replay``).

``--layout foxglove|plotjuggler`` prints where that viewer's layout is installed and how to
open ``FILE`` with it, warns about what the layout shows that ``FILE`` does not hold (an older
recording without the PID state topics, say), and exits 0 without scoring the episode
(``records.layouts``).

Everything but ``--republish`` runs without rclpy: ``ros.replay`` is imported only for it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import sys
from typing import Any, Callable, Sequence

from diffdrive_pid.cli.common import ArgumentParser, ros_args_split, run_main
from diffdrive_pid.core.errors import RunFailure, UsageError
from diffdrive_pid.core.metrics import DIVERGED_COST
from diffdrive_pid.core.report_format import format_metrics_table
from diffdrive_pid.records import replay as replay_module
from diffdrive_pid.records.layouts import check_layout, how_to_open, layout_file, LAYOUTS
from diffdrive_pid.records.reader import RecordReader
from diffdrive_pid.records.recorded_samples import read_samples
from diffdrive_pid.records.replay import (EpisodeExtractor, progress_curve, PROGRESS_TOPIC,
                                          RecordedEpisode, replay_record)
from diffdrive_pid.tuning.runs import prepare_output_dir
from diffdrive_pid.tuning.stop import StopSignals


def parse_args(argv: Sequence[str]) -> Any:
    """Parse the ``replay`` command line."""
    parser = ArgumentParser(prog='replay',
                            description=replay_module.__doc__.split('\n\n')[0].strip())
    parser.add_argument('file', help='a ROS 2 MCAP file (from recorder, tuner --record, ...)')
    parser.add_argument('--plot', metavar='DIR', help='write the figures (PNG) into DIR')
    parser.add_argument('--json', action='store_true', help='print the metrics as one JSON '
                        'object')
    parser.add_argument('--republish', action='store_true',
                        help='play the messages back on their topics (with /clock)')
    parser.add_argument('--rate', type=float, default=1.0, help='--republish speed factor')
    parser.add_argument('--wait-for-subscribers', action='store_true',
                        help='--republish: first wait (up to 10 s) for a subscriber on every '
                        'topic')
    parser.add_argument('--layout', choices=tuple(LAYOUTS), metavar='VIEWER',
                        help=f'print where the {" | ".join(LAYOUTS)} layout is and how to '
                        'open FILE with it (and what of it FILE does not hold), then exit')
    args = parser.parse_args(argv)
    if not (args.rate > 0 and math.isfinite(args.rate)):
        parser.error(f'--rate must be a positive number, got {args.rate}')
    if args.layout and (args.json or args.plot or args.republish):
        parser.error('--layout prints how to view FILE and exits: give it without --json, '
                     '--plot and --republish')
    return args


def show_layout(name: str, reader: RecordReader, recording: str) -> int:
    """Print the layout's path, how to open ``recording`` with it and what it lacks; exit 0."""
    layout = layout_file(name)
    if not reader.known:
        reader.scan()  # a file cut by a kill: its channels and counts are known after one pass
    print(f'{name} layout: {layout}')
    for line in how_to_open(name, layout, recording):
        print(line)
    for problem in check_layout(name, layout, reader):
        warn(f'the layout shows what {recording} does not hold: {problem}')
    return 0


def warn(message: str) -> None:
    """Print a warning line on stderr."""
    print(f'replay: warning: {message}', file=sys.stderr)


def ros_republish() -> Callable[..., int]:
    """Return ``ros.replay.republish``; a one-line ``UsageError`` when rclpy is missing."""
    try:
        from diffdrive_pid.ros.replay import republish
    except ImportError as error:
        raise UsageError(f'--republish needs ROS 2 (rclpy): {error}') from None
    return republish


def replay(argv: Sequence[str], ros_args: Sequence[str]) -> int:
    """Run ``replay``; returns the exit status."""
    args = parse_args(argv)
    if args.plot:
        prepare_output_dir(args.plot)  # an unwritable folder fails before any output
    reader = RecordReader(args.file)
    if args.layout:
        return show_layout(args.layout, reader, args.file)
    status = 0
    if args.republish:
        republish = ros_republish()
        if not reader.known:
            reader.scan()  # a file without its end: its channels are known after one pass
        if reader.warning:
            warn(reader.warning)
        with StopSignals() as stop:
            status = republish(reader, args.rate, args.wait_for_subscribers, stop, ros_args)
        if status or not (args.json or args.plot):
            return status
    recording = read_samples(reader)  # the one pass over the file
    if reader.warning and not args.republish:
        warn(reader.warning)
    extractor = EpisodeExtractor(recording)
    episode = extractor.last_complete()
    for message in extractor.warnings:
        warn(message)
    record = replay_record(episode, args.file)
    if args.json:
        print(json.dumps(record, allow_nan=False))
    else:
        title = (f'{args.file}: episode {episode.index} of {episode.count}, {episode.samples} '
                 f'samples, dt = {episode.dt:g} s, t_end = {episode.t_end:g} s '
                 f'(from {episode.timing_source})')
        print(format_metrics_table(episode.metrics, title))
    if args.plot:
        try:
            written = write_plots(extractor, episode, args.plot)
        except OSError as error:  # e.g. a full disk: each figure is whole or absent
            raise RunFailure(f'cannot write the figures to {args.plot}: '
                             f'{error.strerror or error}') from None
        for path in written:
            print(f'replay: wrote {path}', file=sys.stderr)
    return status


def write_plots(extractor: EpisodeExtractor, episode: RecordedEpisode,
                directory: str | Path) -> list[Path]:
    """Write the path, error, torque and (if recorded) convergence PNGs into ``directory``."""
    from diffdrive_pid.experiments import plots  # matplotlib: only when figures are asked for
    directory = Path(directory)
    traces = episode.traces
    label = f'episode {episode.index}'
    path = extractor.recording.path_points
    reference = ((path[:, 0], path[:, 1]) if path is not None
                 else (traces['x_d'], traces['y_d']))
    written = [plots.path_figure(directory / 'path.png', reference,
                                 {'robot': (traces['x'], traces['y'])},
                                 title=f'Path and reference ({label})')]
    for key, symbol, unit, name in (('e_x', 'e_x', 'm', 'error_x.png'),
                                    ('e_y', 'e_y', 'm', 'error_y.png'),
                                    ('e_theta', r'e_\theta', 'rad', 'error_theta.png')):
        written.append(plots.error_figure(directory / name, {label: (traces['t'], traces[key])},
                                          ylabel=f'${symbol}$ [{unit}]',
                                          title=f'${symbol}$ against time ({label})'))
    if episode.torques is not None and episode.torques[0].size:
        t, right, left = episode.torques
        written.append(plots.torque_figure(directory / 'wheel_torques.png', t, right, left,
                                           title=f'Wheel torques ({label})'))
    if extractor.recording.count(PROGRESS_TOPIC):
        curve = progress_curve(extractor.recording)
        if curve['evaluations'].size:
            written.append(plots.convergence_figure(
                directory / 'convergence.png',
                {'best so far': (curve['evaluations'], curve['best_cost'])},
                cap=DIVERGED_COST, title='Tuner convergence'))
    return written


def main() -> int:
    """Run the ``replay`` executable."""
    argv, ros_args = ros_args_split(sys.argv[1:])
    return run_main(lambda: replay(argv, ros_args))
