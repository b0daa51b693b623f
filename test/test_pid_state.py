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

"""Each loop's state (error, P, I, D, unclamped and applied output, saturated): core and node."""

from diffdrive_pid.core.control import ControllerParams, LOOP_STATE_LABELS, PidPair
from diffdrive_pid.core.parameters import ANTIWINDUP_STRATEGIES
import numpy as np
import pytest

H = 0.01
LABEL = {name: index for index, name in enumerate(LOOP_STATE_LABELS)}


def drive(strategy: str, limit: float, gains, errors, tf: float = 0.0):
    """Step a pair through ``errors`` (pairs of e_d, e_theta) with its state and plain twin."""
    controller = ControllerParams(torque_limit=limit, antiwindup_strategy=strategy,
                                  tracking_time_constant=0.05,
                                  derivative_filter_time_constant=tf)
    detailed = PidPair(gains, h=H, controller=controller)
    plain = PidPair(gains, h=H, controller=controller)
    steps = []
    for distance_error, azimuth_error in errors:
        tau_right, tau_left, velocity, azimuth = detailed.step_detail(distance_error,
                                                                      azimuth_error)
        assert (velocity[0], azimuth[0]) == (distance_error, azimuth_error)
        assert (tau_right, tau_left) == plain.step(distance_error, azimuth_error)
        assert np.array_equal(detailed.memory, plain.memory)
        steps.append((tau_right, tau_left, velocity, azimuth))
    return steps


def error_sequence(n: int = 120, seed: int = 3) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    return [(float(a), float(b)) for a, b in zip(
        np.cumsum(rng.normal(0, 0.05, n)), np.cumsum(rng.normal(0, 0.08, n)))]


@pytest.mark.parametrize('strategy', ANTIWINDUP_STRATEGIES)
@pytest.mark.parametrize('limit', [0.0, 0.3])
def test_the_terms_add_up_and_the_applied_outputs_are_the_torques(strategy, limit):
    gains = [4.0, 6.0, 0.05, 3.0, 2.0, 0.04]
    steps = drive(strategy, limit, gains, error_sequence(), tf=0.02)
    saturated_samples = 0
    for tau_right, tau_left, velocity, azimuth in steps:
        for state in (velocity, azimuth):
            assert len(state) == len(LOOP_STATE_LABELS)
            p, i, d, u = (state[LABEL[k]] for k in ('p', 'i', 'd', 'unclamped'))
            assert p + i + d == u  # the sum the core computes, in its order: exactly
            assert state[LABEL['saturated']] in (0.0, 1.0)
            if state[LABEL['saturated']] == 0.0:
                assert state[LABEL['applied']] == u
        applied_v, applied_theta = velocity[LABEL['applied']], azimuth[LABEL['applied']]
        assert tau_right == pytest.approx(applied_v + applied_theta, abs=1e-12)
        assert tau_left == pytest.approx(applied_v - applied_theta, abs=1e-12)
        if limit:
            assert max(abs(tau_right), abs(tau_left)) <= limit
        saturated = velocity[LABEL['saturated']] or azimuth[LABEL['saturated']]
        clamped = abs(velocity[LABEL['unclamped']] + azimuth[LABEL['unclamped']]) > limit or \
            abs(velocity[LABEL['unclamped']] - azimuth[LABEL['unclamped']]) > limit
        assert bool(saturated) == (bool(limit) and clamped)
        saturated_samples += bool(saturated)
    assert (saturated_samples > 10) == bool(limit)  # the case is exercised


@pytest.mark.parametrize('strategy', ANTIWINDUP_STRATEGIES)
def test_one_loop_alone_applies_its_clamped_output(strategy):
    """With loop 2 silent both wheels get u_v: the applied output is clamp(u_v)."""
    limit = 0.5
    steps = drive(strategy, limit, [0.6, 5.0, 0.0, 0.0, 0.0, 0.0],
                  [(1.0, 0.3)] * 20 + [(-0.5, 0.3)] * 60)
    seen = set()
    for tau_right, tau_left, velocity, azimuth in steps:
        u = velocity[LABEL['unclamped']]
        assert velocity[LABEL['applied']] == min(max(u, -limit), limit) == tau_right == tau_left
        assert velocity[LABEL['saturated']] == float(abs(u) > limit)
        assert azimuth[LABEL['p']] == azimuth[LABEL['unclamped']] == 0.0
        assert azimuth[LABEL['saturated']] == 0.0
        seen.add(velocity[LABEL['saturated']])
    assert seen == {0.0, 1.0}


def test_conditional_integration_reports_the_held_integral():
    steps = drive('conditional_integration', 1.0, [2.0, 5.0, 0.0, 0.0, 0.0, 0.0],
                  [(1.0, 0.0)] * 5)
    for _, _, velocity, _ in steps:  # u = 2 + 5 h > 1 with e u > 0: I keeps I_-1 = 0
        assert velocity[LABEL['i']] == 0.0
        assert velocity[LABEL['unclamped']] == velocity[LABEL['p']] == 2.0
        assert velocity[LABEL['applied']] == 1.0 and velocity[LABEL['saturated']] == 1.0


# --- the controller node's PID state topics --------------------------------------------------

NODE_GAINS = [50.0, 1.0, 0.5, 30.0, 2.0, 0.5]
NODE_LIMIT = 0.3  # N m: the poses below drive both wheels into it at some steps


def node_scenario(antiwindup: str):
    from diffdrive_pid.core.scenario import load_scenario, merge, scenario_from_dict
    return scenario_from_dict(merge(load_scenario().to_dict(), {'controller': {
        'torque_limit': NODE_LIMIT, 'antiwindup_strategy': antiwindup}}))


def node_samples():
    """Poses and references: far behind and turned away (saturated), then close (not)."""
    samples = []
    for k in range(40):
        t = 0.01 * k
        theta_d = 0.1 + 0.2 * t
        lag, turn = (0.05, 0.2) if k < 6 else (0.001 * np.cos(0.2 * k), 0.002 * np.sin(0.3 * k))
        pose = (t - lag * np.cos(theta_d), 0.1 * t - lag * np.sin(theta_d) + 0.0005 * k,
                theta_d - turn)
        samples.append((pose, (t, 0.1 * t, theta_d)))
    return samples


@pytest.fixture(scope='module')
def ros():
    import rclpy
    rclpy.init()
    yield
    rclpy.shutdown()


@pytest.mark.parametrize('antiwindup', ['none', 'conditional_integration'])
def test_the_controller_publishes_each_loops_state_of_every_step(ros, antiwindup):
    """A real controller node fed odometry and references: its PID topics against its torques."""
    import time
    from diffdrive_pid.records.names import PID_STATE_NAMES
    from diffdrive_pid.ros import messages
    from diffdrive_pid.ros.controller import ControllerNode
    from diffdrive_pid.ros.node_support import make_executor
    import rclpy

    executor = make_executor()
    controller = ControllerNode(node_scenario(antiwindup), gains=NODE_GAINS)
    probe = rclpy.create_node('pid_probe')
    for node in (controller, probe):
        executor.add_node(node)
    odom = probe.create_publisher(messages.Odometry, messages.ODOM_TOPIC, messages.STREAM_QOS)
    reference = probe.create_publisher(messages.PoseStamped, messages.REFERENCE_TOPIC,
                                       messages.CONTROL_QOS)
    got = {'torques': [], 'errors': [], 'pid_velocity': [], 'pid_azimuth': []}
    probe.create_subscription(messages.Float64MultiArray, messages.TORQUE_TOPIC, lambda m: got[
        'torques'].append(messages.read_labelled_array(m, messages.TORQUE_LABELS)),
        messages.CONTROL_QOS)
    probe.create_subscription(messages.Float64MultiArray, messages.ERROR_TOPIC, lambda m: got[
        'errors'].append(messages.read_labelled_array(m, messages.ERROR_LABELS)),
        messages.STREAM_QOS)
    for key, topic in (('pid_velocity', '/controller/pid/velocity'),
                       ('pid_azimuth', '/controller/pid/azimuth')):
        probe.create_subscription(messages.JointState, topic,
                                  lambda m, key=key: got[key].append(
                                      (messages.ns_from_time(m.header.stamp), list(m.name),
                                       list(m.position), len(m.velocity), len(m.effort))),
                                  messages.STREAM_QOS)

    def spin_until(done, timeout=10.0) -> bool:
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        return done()

    try:
        assert spin_until(lambda: odom.get_subscription_count() > 0 and
                          reference.get_subscription_count() > 0 and
                          probe.count_publishers('/controller/pid/azimuth') > 0 and
                          all(controller.pid_publishers[i].get_subscription_count() > 0
                              for i in range(2)))
        odometry, pose_writer = messages.OdometryWriter(), messages.PoseWriter()
        samples = node_samples()
        for k, (pose, ref) in enumerate(samples):
            stamp = messages.stamp_ns(k, 0.01)
            odom.publish(odometry.message(stamp, *pose, 0.0, 0.0))
            reference.publish(pose_writer.message(stamp, *ref))
            assert spin_until(lambda: len(got['pid_azimuth']) > k and
                              len(got['torques']) > k), f'no answer to step {k}'
        odom.publish(odometry.message(messages.stamp_ns(len(samples) - 1, 0.01),
                                      *samples[-1][0], 0.0, 0.0))  # a retry: no new state
        assert spin_until(lambda: len(got['torques']) > len(samples))
        spin_until(lambda: False, timeout=0.2)
    finally:
        for node in (controller, probe):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()

    n = len(samples)
    assert len(got['pid_velocity']) == len(got['pid_azimuth']) == n
    label = {key: {name: i for i, name in enumerate(PID_STATE_NAMES[key])}
             for key in PID_STATE_NAMES}
    saturated_steps = 0
    for k in range(n):
        stamp = messages.stamp_ns(k, 0.01)
        torque_stamp, (tau_right, tau_left) = got['torques'][k]
        error_stamp, (ex, ey, etheta, ed) = got['errors'][k]
        assert torque_stamp == error_stamp == stamp
        values = {}
        for key in ('pid_velocity', 'pid_azimuth'):
            msg_stamp, names, position, velocities, efforts = got[key][k]
            assert msg_stamp == stamp and names == list(PID_STATE_NAMES[key])
            assert velocities == efforts == 0
            values[key] = {name: position[i] for name, i in label[key].items()}
            state = values[key]
            assert state['p'] + state['i'] + state['d'] == state['unclamped']
            assert state['saturated'] in (0.0, 1.0)
            assert state['saturated'] == 1.0 or state['applied'] == state['unclamped']
            assert state['limit'] == NODE_LIMIT
        velocity, azimuth = values['pid_velocity'], values['pid_azimuth']
        assert velocity['error'] == ed and azimuth['error'] == etheta  # lateral_gain 0
        assert velocity['p'] == NODE_GAINS[0] * ed and azimuth['p'] == NODE_GAINS[3] * etheta
        theta_d = samples[k][1][2]
        assert azimuth['cross_track'] == pytest.approx(
            -ex * np.sin(theta_d) + ey * np.cos(theta_d), abs=1e-15)
        assert tau_right == pytest.approx(velocity['applied'] + azimuth['applied'], abs=1e-12)
        assert tau_left == pytest.approx(velocity['applied'] - azimuth['applied'], abs=1e-12)
        unclamped = (velocity['unclamped'] + azimuth['unclamped'],
                     velocity['unclamped'] - azimuth['unclamped'])
        clamped = any(abs(u) > NODE_LIMIT for u in unclamped)
        assert (velocity['saturated'] or azimuth['saturated']) == clamped
        assert max(abs(tau_right), abs(tau_left)) <= NODE_LIMIT
        saturated_steps += clamped
    assert 0 < saturated_steps < n  # both cases were exercised
