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

"""An in-process graph under a namespace keeps every name to itself, ``/clock`` included."""

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario
from diffdrive_pid.ros.graph import InProcessGraph
from graph_helpers import assert_same_metrics, GAINS
from nav_msgs.msg import Odometry
import rclpy
from rosgraph_msgs.msg import Clock


def test_namespaced_graph_publishes_nothing_on_the_global_names():
    rclpy.init()
    try:
        watcher = rclpy.create_node('watcher')
        counts = {}

        def count(topic, message_type):
            counts[topic] = 0

            def callback(_message):
                counts[topic] += 1
            watcher.create_subscription(message_type, topic, callback, 1000)

        for prefix in ('', '/isolated'):
            count(f'{prefix}/odom', Odometry)
            count(f'{prefix}/clock', Clock)
        scenario = load_scenario(shape='sine')
        with InProcessGraph(scenario, namespace='/isolated', quiet=True) as graph:
            graph.add_node(watcher)
            client = graph.client()
            client.wait_for_graph()
            record = client.run(GAINS['tuned'])
            for _ in range(40):
                graph.spin_once(0.01)
            topics = {name for name, _ in watcher.get_topic_names_and_types()}
            client.close()
        assert_same_metrics(record, EpisodeRunner(scenario).run([GAINS['tuned']]).record(0))
        assert counts['/isolated/odom'] == 501 and counts['/isolated/clock'] >= 501
        assert counts['/odom'] == 0 and counts['/clock'] == 0
        assert {'/isolated/wheel_torques', '/isolated/reference'} <= topics
        assert not {'/wheel_torques', '/reference', '/tracking_error'} & topics
        watcher.destroy_node()
    finally:
        if rclpy.ok():
            rclpy.shutdown()
