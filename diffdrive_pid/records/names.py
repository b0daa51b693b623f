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
The node graph's names, once: topics and services as the nodes use them, and as recorded.

A node uses the relative names (they resolve in its namespace; ``/clock`` and
``/tuner/progress`` are global); a recording holds every topic under its absolute name in the
root namespace (:func:`recorded_name`), whatever namespace the graph ran in.
"""

from __future__ import annotations

# The graph's three nodes, each also its default name (a node renamed with ``-r __node:=``
# takes its private services and topics, ``<node>/reset``, along).
NODES = ('simulator', 'controller', 'trajectory')
# The table: what -> the name a node publishes or subscribes it under.
TOPICS = {
    'clock': '/clock',
    'odom': 'odom',
    'wheel_torques': 'wheel_torques',
    'reference': 'reference',
    'reference_path': 'reference_path',
    'tracking_error': 'tracking_error',
    'episode_end': 'simulator/episode_end',
    'ground_truth': 'simulator/ground_truth',
    'joint_states': 'joint_states',
    'progress': '/tuner/progress',
    'plan': 'plan',  # a nav_msgs/Path for the trajectory node to track (Nav2's /plan)
    'pid_velocity': 'controller/pid/velocity',  # loop 1's state, sensor_msgs/JointState
    'pid_azimuth': 'controller/pid/azimuth',  # loop 2's state
    'outcome': 'episode/outcome',  # a scored episode's outcome, diagnostic_msgs/DiagnosticArray
}
SERVICES = {
    'simulator_reset': 'simulator/reset',
    'controller_reset': 'controller/reset',
    'controller_stop': 'controller/stop',
}


def recorded_name(name: str) -> str:
    """Return the absolute name a recording holds the topic ``name`` under."""
    return name if name.startswith('/') else f'/{name}'


# Every topic as a recording holds it, e.g. RECORDED['odom'] == '/odom'.
RECORDED = {key: recorded_name(name) for key, name in TOPICS.items()}
# What a run records of the node graph.
RUN_KEYS = ('clock', 'odom', 'reference', 'reference_path', 'wheel_torques', 'tracking_error',
            'ground_truth', 'joint_states', 'pid_velocity', 'pid_azimuth', 'episode_end',
            'outcome')
RUN_TOPICS = tuple(RECORDED[key] for key in RUN_KEYS)
# The MCAP metadata record of a run's parameters (see ``ros.recorder``).
RUN_METADATA = 'diffdrive_pid.run'

TORQUE_LABELS = ('tau_right', 'tau_left')
WHEEL_JOINTS = ('right_wheel_joint', 'left_wheel_joint')
# The PID state topics (``ros.controller``): a sensor_msgs/JointState per loop whose ``name``
# lists these and ``position`` holds their values (``velocity`` and ``effort`` stay empty).
# The first seven are ``core.control.LOOP_STATE_LABELS``; ``limit`` is the controller's torque
# limit per wheel (N m, 0 = none); the azimuth loop adds the cross-track error ``n`` (m).
PID_STATE_NAMES = {
    'pid_velocity': ('error', 'p', 'i', 'd', 'unclamped', 'applied', 'saturated', 'limit'),
    'pid_azimuth': ('error', 'p', 'i', 'd', 'unclamped', 'applied', 'saturated', 'limit',
                    'cross_track'),
}
STAMP_PREFIX = 't_ns:'  # the layout label of a labelled array's stamp (``ros.messages``)
# The outcome topic (``ros.messages.outcome_message``): a diagnostic_msgs/DiagnosticArray of one
# DiagnosticStatus named OUTCOME_STATUS (no hardware_id) whose ``message`` is the outcome and
# whose ``values`` are these keys, in this order: the outcome again, its code (its index in
# ``core.metrics.OUTCOMES``), the episode's number and the three metrics (``nan``: none).
OUTCOME_STATUS = 'episode'
OUTCOME_KEYS = ('outcome', 'code', 'number', 'mse', 'cross_track_rms', 'cross_track_max')


def joint_order_indices(joint_order, where: str) -> list[int]:
    """
    Return the index in ``WHEEL_JOINTS`` of each joint of ``joint_order``, or raise.

    The order must name both wheels once each (``UsageError`` naming ``where`` otherwise).
    """
    from diffdrive_pid.core.errors import UsageError
    joints = list(joint_order)
    unknown = [joint for joint in joints if joint not in WHEEL_JOINTS]
    if unknown or sorted(joints) != sorted(WHEEL_JOINTS):
        raise UsageError(f'{where} must name {" and ".join(WHEEL_JOINTS)} once each, got '
                         f'{joints!r}' + (f' (unknown: {", ".join(map(repr, unknown))})'
                                          if unknown else ''))
    return [WHEEL_JOINTS.index(joint) for joint in joints]
