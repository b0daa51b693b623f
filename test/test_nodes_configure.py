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

"""A running graph takes a whole new scenario from the client, and runs under sim time."""

import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.ros.graph import InProcessGraph
from graph_helpers import assert_same_metrics, GAINS
import pytest
import rclpy
from rclpy.logging import LoggingSeverity
from rclpy.parameter import Parameter


@pytest.fixture
def ros():
    rclpy.init()
    yield
    if rclpy.ok():
        rclpy.shutdown()


def test_configure_pushes_a_scenario_with_another_t_end_and_dt(ros):
    short = scenario_from_dict(merge(load_scenario().to_dict(),
                                     {'trajectory': {'t_end': 0.3}, 'sampling': {'dt': 0.03}}))
    with InProcessGraph(load_scenario(), quiet=True) as graph:
        client = graph.client()
        client.wait_for_graph()
        client.configure(short)  # every node validates t_end / dt as a whole
        record = client.run(GAINS['modest'])
        assert len(client.last_traces['t']) == 11
        client.close()
    assert_same_metrics(record, EpisodeRunner(short).run([GAINS['modest']]).record(0))


def test_simulator_with_use_sim_time_still_steps(ros):
    scenario = load_scenario(shape='sine')
    with InProcessGraph(scenario, quiet=True, autostart=True) as graph:
        for node in graph.nodes:
            node.set_parameters([Parameter('use_sim_time', value=True)])
        deadline = time.monotonic() + 20.0
        while graph.simulator.episode < 1 or graph.simulator.running:
            assert time.monotonic() < deadline, 'the simulator never ran its first episode'
            graph.spin_once(0.05)  # its wall timers start episode 1 once all are matched
        client = graph.client()
        client.wait_for_graph()
        record = client.run(GAINS['tuned'])
        client.close()
    assert_same_metrics(record, EpisodeRunner(scenario).run([GAINS['tuned']]).record(0))


def test_a_quiet_graph_gives_the_log_levels_back(ros):
    with InProcessGraph(load_scenario(), quiet=True) as graph:
        assert graph.controller.get_logger().get_effective_level() == LoggingSeverity.ERROR
    node = rclpy.create_node('controller')  # levels belong to the name, process-wide
    try:
        assert node.get_logger().get_effective_level() < LoggingSeverity.WARN
    finally:
        node.destroy_node()
