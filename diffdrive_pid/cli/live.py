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
The ``--live [PORT]``, ``--live-hold S`` and ``--live-optional`` options (``tuner``, ``episode``).

``--live`` starts a Foxglove WebSocket server on ``127.0.0.1`` (``experiments.live``; port
8765 by default, 0 for any free one) and says where in one line on stderr. A port out of range,
or one that cannot be bound (in use, not allowed), is one line and exit status 2 before any
work, unless ``--live-optional``: then a warning, and the run goes on without the view.
``--live-hold S`` keeps the server up S seconds after the run (a signal ends the wait early
and changes neither the results nor the exit status).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
from typing import Any, Callable

from diffdrive_pid.cli.common import print_warning
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.experiments.live import DEFAULT_LIVE_PORT, LiveUnavailable


def add_live_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """Add ``--live [PORT]``, ``--live-hold S`` and ``--live-optional`` (``what``: the view)."""
    parser.add_argument('--live', nargs='?', type=int, const=DEFAULT_LIVE_PORT, default=None,
                        metavar='PORT',
                        help=f'a live view of {what} for Foxglove: a WebSocket server on '
                             f'ws://127.0.0.1:PORT (default port {DEFAULT_LIVE_PORT}; 0: any free '
                             'port) (default: off)')
    parser.add_argument('--live-hold', type=float, default=0.0, metavar='S',
                        help='with --live: keep serving S seconds after the run (Ctrl-C ends '
                             'it) (default: 0)')
    parser.add_argument('--live-optional', action='store_true',
                        help='with --live: a port that cannot be bound is a warning and the run '
                             'goes on without the view (default: exit 2)')


def start_live(args: argparse.Namespace, start: Callable[[int], Any]) -> Any:
    """
    Return the live server of ``--live`` (``start(port)``), or ``None`` without ``--live``.

    Raises ``UsageError`` for a bad ``--live-*`` option or a port that cannot be served (but
    with ``--live-optional``: a warning, and ``None``).
    """
    if args.live is None:
        if args.live_hold or args.live_optional:
            raise UsageError('--live-hold and --live-optional need --live')
        return None
    if not math.isfinite(args.live_hold) or args.live_hold < 0:
        raise UsageError(f'--live-hold must be a number of seconds >= 0, got {args.live_hold}')
    try:
        server = start(args.live)
    except LiveUnavailable as error:
        if not args.live_optional:
            raise
        print_warning(f'{error}; going on without the live view (--live-optional)')
        return None
    print(f'{Path(sys.argv[0]).name}: live view on {server.url} (Foxglove: Open connection)',
          file=sys.stderr, flush=True)
    return server


def finish_live(server: Any, args: argparse.Namespace, stop: Any) -> None:
    """Hold the live server ``--live-hold`` seconds (until ``stop.requested``), then close it."""
    if server is None:
        return
    try:
        if args.live_hold > 0 and not stop.requested:
            print(f'{Path(sys.argv[0]).name}: live view held on {server.url} for '
                  f'{args.live_hold:g} s (Ctrl-C ends it)', file=sys.stderr, flush=True)
            server.hold(args.live_hold, stop)
    finally:
        server.close()


def tuning_view(server: Any, scenario, plant: str, lateral_gain: float) -> Any:
    """
    Return the tuner's progress callback that shows the search on ``server`` (or ``None``).

    The best gains' episode runs on ``scenario`` (a set's first training scenario) on
    ``plant``; six gains with ``lateral_gain``.
    """
    if server is None:
        return None
    from diffdrive_pid.experiments.live import episode_traces, TuningLiveView
    return TuningLiveView(server, episode_traces(scenario, plant, lateral_gain),
                          scenario.robot.tau_max, lateral_gain)


class EpisodeView:
    """
    ``episode``'s samples on a live server as they come (``ros.live_feed.EpisodeFeed``).

    ``ready`` waits (spinning the episode's executor) until the feed's topics are matched;
    ``finish`` takes the samples still in flight and publishes the whole episode.
    """

    def __init__(self, server: Any, node, nodes: dict | None = None) -> None:
        from diffdrive_pid.experiments.live import (EPISODE_PATH_TOPIC, EPISODE_TRACE_TOPIC,
                                                    publish_episode)
        from diffdrive_pid.ros.live_feed import EpisodeFeed
        self.topics = (EPISODE_TRACE_TOPIC, EPISODE_PATH_TOPIC)
        self.server = server
        self.publish = publish_episode
        self.feed = EpisodeFeed(node, lambda traces: publish_episode(
            server, self.topics, traces, None, status='running'), nodes=nodes)

    def ready(self, executor, timeout: float) -> None:
        """Spin until the three topics have publishers (at most ``timeout`` s)."""
        self.feed.spin_until(executor, self.feed.matched, timeout)

    def finish(self, executor, scenario, status: str, **extra: Any) -> None:
        """Publish the whole episode of ``scenario`` (``status``, ``extra``: its outcome)."""
        if executor is not None and scenario is not None:
            self.feed.settle(executor, scenario.n_steps + 1)
        self.feed.close()
        self.publish(self.server, self.topics, self.feed.traces(),
                     None if scenario is None else scenario.robot.tau_max, status=status,
                     **extra)


def episode_view(server: Any, node, nodes: dict | None = None) -> EpisodeView | None:
    """
    Return the ``EpisodeView`` of ``node`` on ``server``, or ``None`` without a server.

    ``nodes``: the graph's node names by role, where renamed (``EpisodeClient``).
    """
    return None if server is None else EpisodeView(server, node, nodes)
