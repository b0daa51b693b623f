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
Lockstep steps per second through the node graph, beside a ping-pong ceiling.

    python bench/bench_graph.py [--episodes N] [--executor events|single] [--no-cross]

In the same run, on the same executor type: (1) a two-node ping-pong per message type a step
uses (round trips/s, microseconds per hop); (2) the ceiling those hops allow for one lockstep
step, which delivers /clock once, /odom twice (controller, collector), /reference once and a
Float64MultiArray twice (/wheel_torques, /tracking_error); (3) episodes through the graph in
one process (InProcessGraph + EpisodeClient on one executor) and (4) across processes (the
three nodes as `python -m diffdrive_pid <node>`, the client here). A step is one sample of the
default circle (501 per episode); an episode's time includes setting the gains and both resets.
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time

os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 80))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='bench_graph_log_'))

from diffdrive_pid.core.scenario import load_scenario  # noqa: E402
from diffdrive_pid.ros import messages  # noqa: E402
from diffdrive_pid.ros.graph import EpisodeClient, InProcessGraph  # noqa: E402
from diffdrive_pid.ros.node_support import EXECUTOR_ENV, make_executor  # noqa: E402

from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
import rclpy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

GAINS = [158.51, 30.15, 3.4, 51.19, 196.89, 0.65]
STEP_DELIVERIES = {'Clock': 1, 'Odometry': 2, 'PoseStamped': 1, 'Float64MultiArray': 2}


def sample_messages() -> dict:
    """Return one message of each type a step sends, filled as the graph fills them."""
    return {
        'Clock': (Clock, messages.clock_message(12_340_000)),
        'Odometry': (Odometry, messages.OdometryWriter().message(
            12_340_000, 0.1, 0.2, 0.3, 1.0, 1.2)),
        'PoseStamped': (PoseStamped, messages.PoseWriter().message(12_340_000, 0.1, 0.2, 0.3)),
        'Float64MultiArray': (Float64MultiArray, messages.labelled_array(
            messages.ERROR_LABELS, (1e-3, 2e-3, 3e-3, 4e-3), 12_340_000)),
    }


def ping_pong(message_type, message, seconds: float) -> float:
    """Return round trips/s between two nodes on one executor, re-sending ``message``."""
    executor = make_executor()
    a, b = rclpy.create_node('bench_ping'), rclpy.create_node('bench_pong')
    ping = a.create_publisher(message_type, 'bench_ping', messages.CONTROL_QOS)
    pong = b.create_publisher(message_type, 'bench_pong', messages.CONTROL_QOS)
    count = [0]

    def on_pong(msg):
        count[0] += 1
        ping.publish(message)

    b.create_subscription(message_type, 'bench_ping', pong.publish, messages.CONTROL_QOS)
    a.create_subscription(message_type, 'bench_pong', on_pong, messages.CONTROL_QOS)
    executor.add_node(a)
    executor.add_node(b)
    deadline = time.monotonic() + 10
    while (ping.get_subscription_count() < 1 or pong.get_subscription_count() < 1) and \
            time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    ping.publish(message)
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        executor.spin_once(timeout_sec=0.1)
    rate = count[0] / (time.perf_counter() - start)
    for node in (a, b):
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    return rate


def time_episodes(client: EpisodeClient, episodes: int) -> tuple[float, float]:
    """Return (mean, best) wall seconds of ``episodes`` episodes after one warm-up."""
    client.run(GAINS)
    times = []
    for _ in range(episodes):
        start = time.perf_counter()
        record = client.run(GAINS)
        times.append(time.perf_counter() - start)
        assert not record['diverged']
    return sum(times) / len(times), min(times)


def cross_process(scenario, episodes: int) -> tuple[float, float]:
    """Time episodes with the three nodes in their own processes."""
    processes = [subprocess.Popen([sys.executable, '-m', 'diffdrive_pid', name]
                                  + (['--no-autostart'] if name == 'simulator' else []),
                                  env=os.environ.copy(), start_new_session=True)
                 for name in ('simulator', 'controller', 'trajectory')]
    node = rclpy.create_node('bench_client')
    client = EpisodeClient(node, scenario)
    try:
        client.wait_for_graph(timeout=30.0)
        return time_episodes(client, episodes)
    finally:
        client.close()
        node.destroy_node()
        for process in processes:
            try:
                os.killpg(process.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
        for process in processes:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)


def main() -> int:
    """Print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--episodes', type=int, default=10)
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    parser.add_argument('--seconds', type=float, default=1.5, help='per ping-pong type')
    parser.add_argument('--no-cross', action='store_true', help='skip the cross-process part')
    args = parser.parse_args()
    os.environ[EXECUTOR_ENV] = args.executor
    rclpy.init()
    scenario = load_scenario('default', None, 'circle')
    steps = scenario.n_steps + 1
    executor_name = type(make_executor()).__name__
    print(f'executor: {executor_name} ({EXECUTOR_ENV}={args.executor}), '
          f'{steps} steps per episode')

    hop_us = {}
    for name, (message_type, message) in sample_messages().items():
        rate = ping_pong(message_type, message, args.seconds)
        hop_us[name] = 1e6 / (2 * rate)
        print(f'ping-pong {name:<18} {rate:9.0f} round trips/s  {hop_us[name]:6.1f} us/hop')
    step_us = sum(hop_us[name] * count for name, count in STEP_DELIVERIES.items())
    ceiling = 1e6 / step_us
    print(f'ceiling for one step ({sum(STEP_DELIVERIES.values())} deliveries): '
          f'{step_us:.1f} us -> {ceiling:.0f} steps/s')

    with InProcessGraph(scenario) as graph:
        client = graph.client()
        client.wait_for_graph()
        mean, best = time_episodes(client, args.episodes)
    print(f'in one process: episode {mean:.3f} s (best {best:.3f} s) -> {steps / mean:.0f} '
          f'steps/s ({steps / mean / ceiling:.0%} of the ceiling)')
    if not args.no_cross:
        mean, best = cross_process(scenario, args.episodes)
        print(f'across processes: episode {mean:.3f} s (best {best:.3f} s) -> '
              f'{steps / mean:.0f} steps/s')
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
