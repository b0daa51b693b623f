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

"""Each node's inputs and outputs in one process: controller, simulator, trajectory, client."""

import math
import time

from diffdrive_pid.core.episode import EpisodeRunner
from diffdrive_pid.core.gains import certified_gains_file, gains_from_parameter_file
from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.graph import EpisodeClient, GraphError, InProcessGraph
from diffdrive_pid.ros.node_support import make_executor
from diffdrive_pid.ros.simulator import SimulatorNode
from diffdrive_pid.ros.trajectory import TrajectoryNode
from graph_helpers import assert_same_metrics, STABLE
from nav_msgs.msg import Odometry, Path
import numpy as np
import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile


@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


def test_real_time_episode_takes_wall_time_and_matches_lockstep(ros):
    """
    The shipped certified gains, as ``realtime_demo.py`` runs them.

    A held torque is extra delay: their margin (50 ms here) rides out a few; gains of the
    ideal loop (0.72 ms) diverged on a loaded machine.
    """
    data = merge(load_scenario().to_dict(), {'trajectory': {'t_end': 0.5}})
    scenario = scenario_from_dict(data)
    gains = gains_from_parameter_file(certified_gains_file())
    with InProcessGraph(scenario, mode='realtime') as graph:
        client = graph.client()
        client.wait_for_graph()
        start = time.monotonic()
        record = client.run(gains)
        elapsed = time.monotonic() - start
        end = client.last_episode['end']
    assert elapsed >= 0.49
    assert end is None or end['reason'] in ('completed', 'diverged')
    lockstep = EpisodeRunner(scenario).run([gains]).record(0)
    notes = client.last_episode['notes']
    # Every torque fresh: the same episode as lockstep; otherwise a held torque changed it.
    if end is not None and end['stale_torques'] == 0:
        assert_same_metrics(record, lockstep)
    elif end is None or end['stale_torques'] <= 0.1 * end['steps']:
        assert not record['diverged']
        assert record['mse'] < 1e-3  # a few held torques change the episode little
    else:
        # A starved machine (seen at -n 3 on 2 cores: MSE 0.805 m^2 against 3.2e-4 in
        # lockstep) ran it late: the record says so rather than passing it off as good.
        assert any(note.startswith('real time ran late: ') for note in notes), notes


class Probe:
    """A test node that plays the simulator and trajectory around a controller."""

    def __init__(self, executor) -> None:
        self.node = rclpy.create_node('probe')
        self.executor = executor
        executor.add_node(self.node)
        self.odom = self.node.create_publisher(Odometry, messages.ODOM_TOPIC,
                                               messages.STREAM_QOS)
        self.reference = self.node.create_publisher(messages.PoseStamped,
                                                    messages.REFERENCE_TOPIC,
                                                    messages.CONTROL_QOS)
        self.torques, self.errors, self.logs = [], [], []
        self.node.create_subscription(
            messages.Float64MultiArray, messages.TORQUE_TOPIC,
            lambda m: self.torques.append(messages.read_labelled_array(
                m, messages.TORQUE_LABELS)), messages.CONTROL_QOS)
        self.node.create_subscription(
            messages.Float64MultiArray, messages.ERROR_TOPIC,
            lambda m: self.errors.append(messages.read_labelled_array(
                m, messages.ERROR_LABELS)), messages.STREAM_QOS)
        from rcl_interfaces.msg import Log
        # /rosout is transient-local: a late match still delivers the lines logged before it
        rosout = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(Log, '/rosout', lambda m: self.logs.append(m), rosout)
        self.odometry = messages.OdometryWriter()
        self.pose = messages.PoseWriter()

    def spin_until(self, done, timeout=5.0) -> bool:
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        return done()

    def wait_matched(self) -> None:
        assert self.spin_until(lambda: self.odom.get_subscription_count() > 0
                               and self.reference.get_subscription_count() > 0
                               and self.node.count_publishers(messages.TORQUE_TOPIC) > 0)

    def sample(self, stamp, pose, reference):
        """Publish one step and return the torque message answering it."""
        count = len(self.torques)
        self.odom.publish(self.odometry.message(stamp, *pose, 0.0, 0.0))
        self.reference.publish(self.pose.message(stamp, *reference))
        assert self.spin_until(lambda: len(self.torques) > count), f'no answer for {stamp}'
        self.spin_until(lambda: False, timeout=0.02)  # let a duplicate show up, if any
        assert len(self.torques) == count + 1
        return self.torques[-1]

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture
def controller_and_probe(ros):
    from diffdrive_pid.ros.controller import ControllerNode
    executor = make_executor()
    controller = ControllerNode(load_scenario(), gains=STABLE['modest'])
    executor.add_node(controller)
    probe = Probe(executor)
    probe.wait_matched()
    yield controller, probe
    probe.close()
    executor.remove_node(controller)
    controller.destroy_node()
    executor.shutdown()


def set_parameter(probe, name, value):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    client = AsyncParameterClient(probe.node, 'controller')
    assert probe.spin_until(client.services_are_ready)
    future = client.set_parameters([Parameter(name, value=value)])
    assert probe.spin_until(future.done)
    return future.result().results[0]


def test_live_retuning_takes_effect_at_the_next_sample(controller_and_probe):
    from diffdrive_pid.core.control import PidPair
    controller, probe = controller_and_probe
    expected = PidPair(STABLE['modest'], 'along', 0.01)
    reference = (0.0, 0.0, 0.0)
    poses = [(0.0, 0.0, 0.0), (-0.02, 0.01, -0.05), (-0.03, 0.015, -0.08)]
    for k, pose in enumerate(poses):
        if k == 2:
            result = set_parameter(probe, 'azimuth.kp', 55.0)
            assert result.successful
            expected.gains[3] = 55.0
        stamp = messages.stamp_ns(k, 0.01)
        got_stamp, torques = probe.sample(stamp, pose, reference)
        errors = expected.errors(*pose, *reference)
        assert got_stamp == stamp
        assert torques == pytest.approx(expected.step(errors[3], errors[2]), rel=1e-12)
    assert controller.get_parameter('azimuth.kp').value == 55.0


@pytest.mark.parametrize('name, value, reason', [
    # the type and the range are rclpy's check of each parameter's descriptor
    ('velocity.kp', -1.0, 'velocity.kp out of range'),
    ('azimuth.kd', math.nan, 'out of range'),
    ('velocity.ki', math.inf, 'must be finite'),
    ('azimuth.ki', 'high', "expected 'Type.DOUBLE' got 'Type.STRING'"),
    ('distance_error', 'sideways', 'distance_error must be one of'),
    ('sampling.dt', -0.01, 'sampling.dt must be > 0'),
    ('torque_limit', -0.5, 'torque_limit'),
    ('torque_limit', -1, "expected 'Type.DOUBLE' got 'Type.INTEGER'"),
    ('antiwindup_strategy', 'clamp', 'controller.antiwindup_strategy must be one of'),
    ('tracking_time_constant', -1.0, 'tracking_time_constant'),
    ('derivative_filter_time_constant', math.nan, 'out of range'),
    ('lateral_gain', -1.0, 'lateral_gain out of range'),
    ('lateral_gain', math.nan, 'out of range'),
    ('delay_compensation', 'predict',
     'controller.delay_compensation must be one of none, reference_time'),
    ('sensing.delay_samples', 1.5, "expected 'Type.INTEGER' got 'Type.DOUBLE'"),
])
def test_invalid_parameters_are_rejected_with_a_reason(controller_and_probe, name, value,
                                                       reason):
    controller, probe = controller_and_probe
    before = controller.pair.gains.copy()
    result = set_parameter(probe, name, value)
    assert not result.successful
    assert reason in result.reason
    np.testing.assert_array_equal(controller.pair.gains, before)


def test_controller_switches_are_live_and_clamp_the_torques(controller_and_probe):
    from diffdrive_pid.core.control import ControllerParams, PidPair
    controller, probe = controller_and_probe
    for name, value in (('torque_limit', 0.2), ('antiwindup_strategy', 'back_calculation'),
                        ('derivative_filter_time_constant', 0.02)):
        assert set_parameter(probe, name, value).successful, name
    settings = ControllerParams(torque_limit=0.2, antiwindup_strategy='back_calculation',
                                derivative_filter_time_constant=0.02)
    assert controller.pair.controller == settings
    expected = PidPair(STABLE['modest'], h=0.01, controller=settings)
    reference = (0.0, 0.0, 0.0)
    for k, pose in enumerate([(0.0, 0.0, 0.0), (-0.02, 0.01, -0.05), (-0.03, 0.015, -0.08)]):
        _, torques = probe.sample(messages.stamp_ns(k, 0.01), pose, reference)
        errors = expected.errors(*pose, *reference)
        assert torques == pytest.approx(expected.step(errors[3], errors[2]), rel=1e-12)
        assert max(map(abs, torques)) <= 0.2
    assert max(map(abs, torques)) == 0.2  # the clamp was reached


def test_controller_parameters_have_real_descriptors(controller_and_probe):
    controller, _ = controller_and_probe
    descriptor = controller.describe_parameter('torque_limit')
    assert 'N m' in descriptor.description
    assert descriptor.floating_point_range[0].from_value == 0.0
    assert 'back_calculation' in controller.describe_parameter(
        'antiwindup_strategy').additional_constraints


def test_the_schema_rejects_what_the_descriptor_range_lets_through(controller_and_probe):
    """The on-set callback itself refuses a bad lateral gain with the schema's words."""
    from rclpy.parameter import Parameter
    controller, _ = controller_and_probe
    for value, words in ((-1.0, 'controller.lateral_gain must be >= 0, got -1.0'),
                         (math.nan, 'controller.lateral_gain must be finite, got nan')):
        result = controller._on_set_parameters([Parameter('lateral_gain', value=value)])
        assert not result.successful and words in result.reason, result.reason
    assert controller._on_set_parameters([Parameter('lateral_gain', value=2.0)]).successful


def test_the_controller_declares_the_new_switches_and_the_delay(controller_and_probe):
    controller, _ = controller_and_probe
    descriptor = controller.describe_parameter('lateral_gain')
    assert '1/m' in descriptor.description and 'k_lat' in descriptor.description
    assert descriptor.floating_point_range[0].from_value == 0.0
    assert 'reference_time' in controller.describe_parameter(
        'delay_compensation').additional_constraints
    assert controller.get_parameter('delay_compensation').value == 'none'
    assert controller.get_parameter('sensing.delay_samples').value == 0


def test_a_gains_file_with_lateral_gain_sets_the_seventh_gain(ros, tmp_path):
    import yaml
    from diffdrive_pid.core.gains import gains_from_parameter_file, gains_parameters
    from diffdrive_pid.ros.controller import ControllerNode, GAIN_PARAMETERS
    seven = [11.0, 1.5, 0.25, 7.0, 0.5, 0.125, 2.5]
    path = tmp_path / 'gains.yaml'
    path.write_text(yaml.safe_dump(gains_parameters(seven, {'distance_error': 'unsigned'})))
    assert gains_from_parameter_file(path) == seven
    node = ControllerNode(load_scenario(), cli_args=['--ros-args', '--params-file', str(path)])
    try:
        assert [node.get_parameter(p).value for p in GAIN_PARAMETERS] == seven[:6]
        assert node.get_parameter('lateral_gain').value == 2.5
        assert node.pair.controller.lateral_gain == 2.5
    finally:
        node.destroy_node()


def delayed_controller(ros, delay_samples: int, lateral_gain: float, compensation: str):
    """Return a controller node of such a scenario, its executor and a matched probe."""
    from diffdrive_pid.ros.controller import ControllerNode
    data = merge(load_scenario().to_dict(), {
        'sensing': {'delay_samples': delay_samples},
        'controller': {'lateral_gain': lateral_gain, 'delay_compensation': compensation}})
    scenario = scenario_from_dict(data)
    executor = make_executor()
    controller = ControllerNode(scenario, gains=STABLE['modest'])
    executor.add_node(controller)
    probe = Probe(executor)
    probe.wait_matched()
    return scenario, controller, executor, probe


@pytest.mark.parametrize('compensation', ['none', 'reference_time'])
def test_a_delayed_pose_meets_the_reference_of_its_own_step(ros, compensation):
    """reference_time: step j's pose meets step max(j - D, 0)'s reference, a new episode too."""
    from diffdrive_pid.core.control import PidPair
    scenario, controller, executor, probe = delayed_controller(ros, 2, 3.0, compensation)
    try:
        expected = PidPair(STABLE['modest'], h=0.01, controller=scenario.controller)
        lag = 2 if compensation == 'reference_time' else 0
        poses = [(0.01 * k - 0.02, 0.03 - 0.004 * k, 0.1 - 0.02 * k) for k in range(6)]
        references = [(0.012 * k, 0.002 * k * k, 0.05 * k) for k in range(6)]
        # an episode of 6 steps, then a new one whose reference starts elsewhere
        steps = list(range(6)) + list(range(4))
        shift = [0.0] * 6 + [0.5] * 4
        for n, (k, offset) in enumerate(zip(steps, shift)):
            if k == 0:
                expected.reset()
            start = n - k
            pose = poses[k]
            reference = tuple(v + offset for v in references[k])
            compared = tuple(v + shift[start] for v in references[max(k - lag, 0)])
            stamp = messages.stamp_ns(k, 0.01)
            got_stamp, torques = probe.sample(stamp, pose, reference)
            azimuth_error, distance_error = expected.controller_errors(*pose, *compared)
            assert got_stamp == stamp
            assert torques == pytest.approx(expected.step(distance_error, azimuth_error),
                                            rel=1e-12), (n, k)
            assert probe.spin_until(lambda: probe.errors and probe.errors[-1][0] == stamp)
            np.testing.assert_allclose(probe.errors[-1][1], expected.errors(*pose, *compared),
                                       rtol=0, atol=1e-12)
        assert expected.controller.lateral_gain == 3.0  # the line of sight was on
    finally:
        probe.close()
        executor.remove_node(controller)
        controller.destroy_node()
        executor.shutdown()


def test_repeated_stamp_is_answered_without_stepping_again(controller_and_probe):
    from diffdrive_pid.core.control import PidPair
    _, probe = controller_and_probe
    expected = PidPair(STABLE['modest'], 'along', 0.01)
    reference = (0.0, 0.0, 0.0)
    for k, pose in [(0, (0.0, 0.0, 0.0)), (1, (-0.02, 0.01, -0.05)),
                    (1, (-0.02, 0.01, -0.05)), (2, (-0.03, 0.02, -0.1))]:
        answer = probe.sample(messages.stamp_ns(k, 0.01), pose, reference)
        if k == 1 and answer == probe.torques[-2]:
            continue  # the repeat: the same message again
        errors = expected.errors(*pose, *reference)
        assert answer[1] == pytest.approx(expected.step(errors[3], errors[2]), rel=1e-12)
    assert probe.torques[1] == probe.torques[2]


def test_nan_odometry_is_answered_with_zero_torque(controller_and_probe):
    controller, probe = controller_and_probe
    probe.sample(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    stamp = messages.stamp_ns(1, 0.01)
    got_stamp, torques = probe.sample(stamp, (math.nan, 0.0, 0.0), (0.01, 0.0, 0.0))
    assert (got_stamp, torques) == (stamp, (0.0, 0.0))
    assert probe.spin_until(lambda: probe.errors and probe.errors[-1][0] == stamp)
    assert all(math.isnan(v) for v in probe.errors[-1][1])
    assert probe.spin_until(lambda: any('non-finite' in log.msg for log in probe.logs))
    # Still up: the next finite sample gets a real torque.
    _, torques = probe.sample(messages.stamp_ns(2, 0.01), (0.0, 0.0, 0.0), (0.02, 0.0, 0.1))
    assert torques != (0.0, 0.0)
    assert all(math.isfinite(t) for t in torques)


def test_malformed_torques_and_retries_leave_the_simulator_waiting(ros):
    executor = make_executor()
    simulator = SimulatorNode(load_scenario(), autostart=False, retry_timeout=0.05)
    executor.add_node(simulator)
    probe = rclpy.create_node('probe_odom')
    executor.add_node(probe)
    odom = []
    probe.create_subscription(Odometry, messages.ODOM_TOPIC, odom.append, messages.STREAM_QOS)
    torques = probe.create_publisher(messages.Float64MultiArray, messages.TORQUE_TOPIC,
                                     messages.CONTROL_QOS)
    deadline = time.monotonic() + 5
    while simulator.odom_publisher.get_subscription_count() < 1 or \
            torques.get_subscription_count() < 1:
        executor.spin_once(timeout_sec=0.02)
        assert time.monotonic() < deadline
    try:
        assert simulator.start_episode() == 1
        torques.publish(messages.labelled_array(('a', 'b', 'c'), (1, 2, 3), 0))  # malformed
        torques.publish(messages.labelled_array(messages.TORQUE_LABELS, (0, 0), 999))  # stale
        deadline = time.monotonic() + 2
        while len(odom) < 3 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert [messages.read_pose(m)[0] for m in odom[:3]] == [0, 0, 0]  # the retries
        assert simulator.step == 0
        msg = odom[0]
        assert (msg.header.frame_id, msg.child_frame_id) == ('odom', 'base_link')
        assert msg.twist.twist.linear.x == pytest.approx(1.0)  # matched: v = 1 m/s
        assert msg.twist.twist.angular.z == pytest.approx(2 * math.pi / 5)
        torques.publish(messages.labelled_array(messages.TORQUE_LABELS, (0, 0), 0))
        deadline = time.monotonic() + 2
        while simulator.step == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert simulator.step == 1
    finally:
        for node in (simulator, probe):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()


def test_reference_path_is_latched_for_late_subscribers(ros):
    executor = make_executor()
    trajectory = TrajectoryNode(load_scenario('default', None, 'sine'))
    executor.add_node(trajectory)
    late = rclpy.create_node('late_viewer')
    executor.add_node(late)
    paths = []
    late.create_subscription(Path, messages.PATH_TOPIC, paths.append, messages.LATCHED_QOS)
    try:
        deadline = time.monotonic() + 5
        while not paths and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert len(paths) == 1
        path = paths[0]
        assert len(path.poses) == 501 and path.header.frame_id == 'odom'
        last = path.poses[-1]
        assert messages.ns_from_time(last.header.stamp) == 5_000_000_000
        assert last.pose.position.x == pytest.approx(5.0)
    finally:
        for node in (trajectory, late):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()


def test_wait_for_graph_names_the_missing_nodes(ros):
    node = rclpy.create_node('lonely_client')
    client = EpisodeClient(node, load_scenario())
    try:
        start = time.monotonic()
        with pytest.raises(GraphError, match='no /simulator, /controller, /trajectory nodes'):
            client.wait_for_graph(timeout=0.5)
        assert time.monotonic() - start < 3
    finally:
        client.close()
        node.destroy_node()


def test_collection_skips_the_previous_episode_and_takes_the_simulators_divergence():
    from diffdrive_pid.records.episode_samples import EpisodeSamples
    scenario = load_scenario()
    collection = EpisodeSamples(scenario)
    dt = scenario.sampling.dt

    def sample(k, error_x, theta=0.0):
        stamp = messages.stamp_ns(k, dt)
        collection.add_truth(stamp, 0.0, 0.0, theta)
        collection.add_reference(stamp, error_x, 0.0, theta)
        collection.add_distance_error(stamp, error_x)

    sample(300, 50.0)  # still in flight from the previous episode
    collection.add_torques(messages.stamp_ns(300, dt), 1.0, 1.0)
    assert collection.received == 0
    for k in range(4):
        sample(k, 1e-3 * k, 0.1 * k)
        collection.add_torques(messages.stamp_ns(k, dt), 0.1 * k, -0.1 * k)
    end = {'reason': 'diverged', 'sample': 4, 'steps': 4}
    assert not collection.complete(None)
    assert collection.complete(end)
    record, traces = collection.record(end)
    assert record['diverged'] and record['t_diverged'] == pytest.approx(4 * dt)
    assert len(traces['t']) == 5 and np.isnan(traces['e_x'][-1])
    assert record['peak_torque'] == pytest.approx(0.3)
    assert record['torque_total_variation'] == pytest.approx(6 * 0.1)
    sample(2, 20.0)  # > 10 m, earlier
    assert collection.complete(None)
    record = collection.record(None)[0]
    assert record['t_diverged'] == pytest.approx(2 * dt)
    assert record['peak_torque'] == pytest.approx(0.1)  # the torques of steps 0 and 1


def test_joint_states_carry_the_wheel_angles_from_zero(ros):
    """/joint_states has positions (robot_state_publisher's input): 0 at t = 0, then the turns."""
    scenario = scenario_from_dict(merge(load_scenario().to_dict(), {'trajectory': {'t_end': 1.0}}))
    with InProcessGraph(scenario, quiet=True, namespace='/wheel_angles') as graph:
        client = graph.client()
        client.wait_for_graph()
        states = []
        probe = rclpy.create_node('joint_probe', namespace='/wheel_angles')
        graph.add_node(probe)
        probe.create_subscription(messages.JointState, messages.JOINT_STATES_TOPIC,
                                  lambda m: states.append((m.header.stamp.sec * 10**9
                                                           + m.header.stamp.nanosec,
                                                           list(m.position), list(m.velocity))),
                                  messages.STREAM_QOS)
        deadline = time.monotonic() + 10.0
        while not probe.count_publishers(
                probe.resolve_topic_name(messages.JOINT_STATES_TOPIC)) and \
                time.monotonic() < deadline:
            graph.spin_once(0.05)
        client.run(STABLE['tuned'])
        deadline = time.monotonic() + 10.0
        while len(states) < scenario.n_steps * scenario.sampling.substeps and \
                time.monotonic() < deadline:
            graph.spin_once(0.05)
    states = sorted(s for s in states if s[1])
    first, last = states[0], states[-1]
    assert first[0] == 0 and first[1] == [0.0, 0.0]
    # the robot drove about v t along the circle: the wheels' mean arc is that distance
    robot = scenario.robot
    travelled = robot.R * (last[1][0] + last[1][1]) / 2.0
    assert travelled == pytest.approx(scenario.trajectory.v * last[0] * 1e-9, rel=0.05)
    assert last[1][0] > last[1][1]  # a left turn: the right wheel goes further
