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
Message conventions of the node graph: names, QoS, stamps, yaw, labelled arrays.

Stamps are integer nanoseconds. Control step ``j`` of period ``h`` (``scenario.control_dt``)
is stamped ``round(j h 1e9)`` ns; a node matches messages by these integers, never by floats.

``std_msgs/Float64MultiArray`` has no header, so ``/wheel_torques`` and ``/tracking_error``
carry their sample time in the layout: a 2-D layout of shape ``(n, 1)`` whose first dimension
names the elements and whose second, of size 1, carries the stamp::

    layout.dim[0] = {label: 'tau_right,tau_left', size: 2, stride: 2}
    layout.dim[1] = {label: 't_ns:1230000000',    size: 1, stride: 1}
    data = [tau_right, tau_left]

``/simulator/episode_end`` is a ``std_msgs/String`` whose ``data`` is one JSON object:
``{"episode": 3, "reason": "completed", "sample": 500, "t": 5.0, "t_ns": 5000000000,
"steps": 500, "stale_torques": 0}`` (reason ``completed``, ``diverged`` or ``interrupted``).

``/episode/outcome`` (the episode client's, once per scored episode) is a
``diagnostic_msgs/DiagnosticArray`` stamped with the episode's end, holding one
``DiagnosticStatus``: name ``episode``, level OK (``tracked``), WARN (``lost``,
``limit_cycle``) or ERROR (``diverged``), ``message`` the outcome, and ``values`` the key/value
pairs ``outcome``, ``code`` (its index in ``core.metrics.OUTCOMES``), ``number`` (the
episode's), ``mse``, ``cross_track_rms`` and ``cross_track_max`` (``repr`` of the record's
floats, ``nan`` for none). Why this message: it is ROS's standard for a verdict with a severity,
a text and named values, and both viewers read it by name: PlotJuggler makes the series
``/episode/outcome/episode/code`` (``.../mse``, ...) of it (its DiagnosticArray parser turns
each numeric value into a series named ``status/key``), Foxglove plots
``/episode/outcome.status[0].values[:]{key=="code"}.value`` (its Plot panel takes a numeric
string) and ``status[0].level``, and shows the text. ``sensor_msgs/JointState`` (the PID
state topics' message) names numbers only: it has no field for the outcome's text.
"""

from __future__ import annotations

import json
import math
from typing import Mapping, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from diffdrive_pid.core.control import ERROR_LABELS  # noqa: F401 (the /tracking_error layout)
from diffdrive_pid.core.errors import UsageError
from diffdrive_pid.core.metrics import OUTCOMES
from diffdrive_pid.core.scenario import quote
from diffdrive_pid.records.decode import (MessageError, read_outcome,  # noqa: F401
                                          read_pose, read_wheel_efforts)
from diffdrive_pid.records.names import (NODES, OUTCOME_KEYS, OUTCOME_STATUS,  # noqa: F401
                                         PID_STATE_NAMES, SERVICES, STAMP_PREFIX, TOPICS,
                                         TORQUE_LABELS, WHEEL_JOINTS)
from diffdrive_pid.records.stamps import (quaternion_to_yaw, stamp_ns,  # noqa: F401
                                          step_index, yaw_to_quaternion)
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from rclpy.exceptions import NameValidationException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_namespace import validate_namespace
from rclpy.validate_node_name import validate_node_name
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

# Topic and service names, from the one table (``records.names``): relative names resolve in
# the node's namespace; /clock and /tuner/progress are global.
CLOCK_TOPIC = TOPICS['clock']
ODOM_TOPIC = TOPICS['odom']
TORQUE_TOPIC = TOPICS['wheel_torques']
REFERENCE_TOPIC = TOPICS['reference']
PATH_TOPIC = TOPICS['reference_path']
ERROR_TOPIC = TOPICS['tracking_error']
EPISODE_END_TOPIC = TOPICS['episode_end']
GROUND_TRUTH_TOPIC = TOPICS['ground_truth']
JOINT_STATES_TOPIC = TOPICS['joint_states']
PROGRESS_TOPIC = TOPICS['progress']
PLAN_TOPIC = TOPICS['plan']
PID_VELOCITY_TOPIC = TOPICS['pid_velocity']
PID_AZIMUTH_TOPIC = TOPICS['pid_azimuth']
OUTCOME_TOPIC = TOPICS['outcome']
SIMULATOR_RESET = SERVICES['simulator_reset']
CONTROLLER_RESET = SERVICES['controller_reset']
CONTROLLER_STOP = SERVICES['controller_stop']

# A node's private names (``~/reset``, ``~/ground_truth``, ...): a renamed node has them under
# its own name (``under_node``); the other names do not move with it.
PRIVATE_NAMES = (EPISODE_END_TOPIC, GROUND_TRUTH_TOPIC, SIMULATOR_RESET, CONTROLLER_RESET,
                 CONTROLLER_STOP)

ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'
END_REASONS = ('completed', 'diverged', 'interrupted')
# The diagnostic level of each outcome (``/episode/outcome``).
OUTCOME_LEVELS = {'tracked': DiagnosticStatus.OK, 'lost': DiagnosticStatus.WARN,
                  'limit_cycle': DiagnosticStatus.WARN, 'diverged': DiagnosticStatus.ERROR}

# Lockstep traffic: reliable; /odom and /tracking_error deep enough that a collector in
# another process may lag a whole 10 s episode behind without losing a sample.
CONTROL_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
STREAM_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST)
# Nav2's planner publishes /plan reliable and volatile, depth 1
PLAN_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def time_from_ns(stamp: int) -> Time:
    """Return a ``builtin_interfaces/Time`` for integer nanoseconds."""
    seconds, nanoseconds = divmod(int(stamp), 1_000_000_000)
    return Time(sec=seconds, nanosec=nanoseconds)


def ns_from_time(time: Time) -> int:
    """Return the integer nanoseconds of a ``builtin_interfaces/Time``."""
    return time.sec * 1_000_000_000 + time.nanosec


def clock_message(stamp: int) -> Clock:
    """Return a ``/clock`` message for ``stamp`` ns."""
    return Clock(clock=time_from_ns(stamp))


def under_node(name: str, nodes: Mapping[str, str] | None = None) -> str:
    """
    Return ``name`` as it is on a graph whose nodes are named ``nodes`` (role -> node name).

    A private name moves with its node (``PRIVATE_NAMES``): ``simulator/reset`` is
    ``sim2/reset`` when ``nodes['simulator']`` is ``sim2``, ``/robot1/sim2/reset`` when it is
    ``/robot1/sim2``; any other name is returned as it is.
    """
    if not nodes or name not in PRIVATE_NAMES:
        return name
    role, _, rest = name.partition('/')
    return f'{nodes.get(role, role)}/{rest}'


def node_names(nodes: Mapping[str, str] | None = None) -> dict[str, str]:
    """
    Return the three nodes' names by role: the defaults (``simulator``, ...) with ``nodes`` over.

    A name is relative to the client's namespace (``sim2``) or absolute (``/robot1/sim2``), as
    ``-r __node:=`` and ``-r __ns:=`` make it; one that is not a ROS node name (rclpy's rules)
    is a ``UsageError`` naming its option (``--simulator-node``).
    """
    names = {role: role for role in NODES}
    for role, name in (nodes or {}).items():
        if role not in names:
            raise ValueError(f'no graph node {role!r} (known: {", ".join(NODES)})')
        text = str(name)
        namespace, _, base = text.rpartition('/')
        try:
            if not text.isascii():  # rclpy's checks take only encodable text
                raise NameValidationException('name', text, 'only ASCII letters, digits, '
                                              "'_' and '/' may be used", 0)
            validate_node_name(base)
            if namespace:
                validate_namespace(namespace if namespace.startswith('/') else f'/{namespace}')
        except NameValidationException as error:
            problem = str(error).splitlines()[0].split(': ', 1)[-1].rstrip(':')
            raise UsageError(f'--{role}-node {quote(text)} is not a ROS node name '
                             f'({problem})') from None
        names[role] = text
    return names


def subscribe_episode_samples(node, on_truth, on_reference, on_joint_states,
                              nodes: Mapping[str, str] | None = None) -> list:
    """
    Subscribe ``node`` to an episode's scored samples; return the three subscriptions.

    ``/simulator/ground_truth`` (the true pose; under the simulator's name in ``nodes``),
    ``/reference`` and ``/joint_states`` (the applied torques), each with ``STREAM_QOS``: what
    the episode client scores and the live view draws.
    """
    return [node.create_subscription(Odometry, under_node(GROUND_TRUTH_TOPIC, nodes), on_truth,
                                     STREAM_QOS),
            node.create_subscription(PoseStamped, REFERENCE_TOPIC, on_reference, STREAM_QOS),
            node.create_subscription(JointState, JOINT_STATES_TOPIC, on_joint_states,
                                     STREAM_QOS)]


class OdometryWriter:
    """Fill one reused ``nav_msgs/Odometry`` (frame ``odom``, child ``base_link``)."""

    def __init__(self, frame_id: str = ODOM_FRAME, child_frame_id: str = BASE_FRAME) -> None:
        self.msg = Odometry()
        self.msg.header.frame_id = frame_id
        self.msg.child_frame_id = child_frame_id

    def message(self, stamp: int, x: float, y: float, theta: float, v: float,
                theta_dot: float) -> Odometry:
        """Return the message of pose ``(x, y, theta)``, body twist ``(v, theta_dot)``."""
        msg = self.msg
        msg.header.stamp = time_from_ns(stamp)
        position = msg.pose.pose.position
        position.x, position.y = float(x), float(y)
        orientation = msg.pose.pose.orientation
        orientation.x, orientation.y, orientation.z, orientation.w = yaw_to_quaternion(theta)
        msg.twist.twist.linear.x = float(v)
        msg.twist.twist.angular.z = float(theta_dot)
        return msg


class JointStateWriter:
    """Fill one reused ``sensor_msgs/JointState`` of the two wheels: speeds and applied torques."""

    def __init__(self) -> None:
        self.msg = JointState()
        self.msg.name = list(WHEEL_JOINTS)

    def message(self, stamp: int, omega_right: float, omega_left: float, tau_right: float,
                tau_left: float, position: Sequence[float] | None = None) -> JointState:
        """
        Return the message of wheel speeds (rad/s) and applied torques (N m) at ``stamp``.

        ``position``: the wheel angles ``[right, left]`` (rad), when the caller keeps them.
        """
        msg = self.msg
        msg.header.stamp = time_from_ns(stamp)
        if position is not None:
            msg.position = [float(position[0]), float(position[1])]
        msg.velocity = [float(omega_right), float(omega_left)]
        msg.effort = [float(tau_right), float(tau_left)]
        return msg


class PidStateWriter:
    """
    Fill one reused ``sensor_msgs/JointState`` with a PID loop's named state (``names``).

    ``name`` holds the names (``records.names.PID_STATE_NAMES``), ``position`` their values;
    the header carries the step's stamp.
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.size = len(names)
        self.msg = JointState()
        self.msg.name = list(names)

    def message(self, stamp: int, values: Sequence[float]) -> JointState:
        """Return the message of ``values`` (one per name) at ``stamp`` ns."""
        if len(values) != self.size:
            raise ValueError(f'expected {self.size} values, got {len(values)}')
        self.msg.header.stamp = time_from_ns(stamp)
        self.msg.position = [float(v) for v in values]
        return self.msg


class PoseWriter:
    """Fill one reused ``geometry_msgs/PoseStamped`` in ``frame_id``."""

    def __init__(self, frame_id: str = ODOM_FRAME) -> None:
        self.msg = PoseStamped()
        self.msg.header.frame_id = frame_id

    def message(self, stamp: int, x: float, y: float, theta: float) -> PoseStamped:
        """Return the message of pose ``(x, y, theta)`` at ``stamp`` ns."""
        return fill_pose(self.msg, stamp, x, y, theta)


def fill_pose(msg: PoseStamped, stamp: int, x: float, y: float, theta: float) -> PoseStamped:
    """Set the stamp and pose of ``msg``; returns it."""
    msg.header.stamp = time_from_ns(stamp)
    msg.pose.position.x, msg.pose.position.y = float(x), float(y)
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = yaw_to_quaternion(theta)
    return msg


def path_message(stamps: Sequence[int], x: Sequence[float], y: Sequence[float],
                 theta: Sequence[float], frame_id: str = ODOM_FRAME) -> Path:
    """Return a ``nav_msgs/Path`` through the given stamped poses."""
    path = Path()
    path.header.frame_id = frame_id
    if len(stamps):
        path.header.stamp = time_from_ns(stamps[0])
    for stamp, px, py, ptheta in zip(stamps, x, y, theta):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        path.poses.append(fill_pose(pose, int(stamp), px, py, ptheta))
    return path


class LabelledArrayWriter:
    """Fill one reused ``Float64MultiArray`` with named elements and a stamp (module doc)."""

    def __init__(self, labels: Sequence[str]) -> None:
        self.labels = tuple(labels)
        n = len(self.labels)
        self.msg = Float64MultiArray()
        self.msg.layout.dim = [MultiArrayDimension(label=','.join(self.labels), size=n,
                                                   stride=n),
                               MultiArrayDimension(label=STAMP_PREFIX, size=1, stride=1)]
        self._stamp = self.msg.layout.dim[1]

    def message(self, values: Sequence[float], stamp: int | None) -> Float64MultiArray:
        """Return the message of ``values`` (one per label) at ``stamp`` ns."""
        self.msg.data = [float(v) for v in values]
        self._stamp.label = STAMP_PREFIX if stamp is None else f'{STAMP_PREFIX}{int(stamp)}'
        return self.msg


def labelled_array(labels: Sequence[str], values: Sequence[float],
                   stamp: int | None) -> Float64MultiArray:
    """Return a new labelled ``Float64MultiArray`` (see the module docstring)."""
    return LabelledArrayWriter(labels).message(values, stamp)


def read_labelled_array(msg: Float64MultiArray,
                        labels: Sequence[str]) -> tuple[int | None, tuple[float, ...]]:
    """
    Return ``(stamp_ns or None, values)`` of a labelled array with the expected ``labels``.

    A bare array (no layout) of the right length is accepted without a stamp. Raises
    ``MessageError`` when the length, the element labels or the stamp label are wrong.
    """
    values = tuple(msg.data)
    if len(values) != len(labels):
        raise MessageError(f'expected {len(labels)} values ({",".join(labels)}), '
                           f'got {len(values)}')
    dims = msg.layout.dim
    if not dims:
        return None, values
    if dims[0].label and dims[0].label != ','.join(labels):
        raise MessageError(f'expected elements {",".join(labels)!r}, got {dims[0].label!r}')
    stamp = None
    for dim in dims[1:]:
        if dim.label.startswith(STAMP_PREFIX) and dim.label != STAMP_PREFIX:
            text = dim.label[len(STAMP_PREFIX):]
            try:
                stamp = int(text)
            except ValueError:
                raise MessageError(f'malformed stamp label {dim.label!r}') from None
    return stamp, values


def episode_end_message(episode: int, reason: str, sample: int, dt: float, steps: int,
                        stale_torques: int = 0, cause: str = '',
                        max_late: float | None = None) -> String:
    """
    Return the ``/simulator/episode_end`` message (module docstring).

    ``cause``: why it diverged; ``max_late`` (real time): how far, in seconds, the plant's
    wall timer fell behind its schedule at worst.
    """
    data = {'episode': int(episode), 'reason': reason, 'sample': int(sample),
            't': sample * dt, 't_ns': stamp_ns(sample, dt), 'steps': int(steps),
            'stale_torques': int(stale_torques)}
    if cause:
        data['cause'] = cause
    if max_late is not None:
        data['max_late_s'] = float(max_late)
    return String(data=json.dumps(data))


END_TEXT_LIMIT = 4096  # characters: the simulator's own message is about 130
END_INTEGERS = ('episode', 'sample', 't_ns', 'steps', 'stale_torques')
END_INTEGER_LIMIT = 2 ** 63  # every count and stamp fits an int64
END_CAUSE_LIMIT = 300  # characters kept of the simulator's note on a divergence


def read_episode_end(msg: String) -> dict:
    """
    Return the checked ``/simulator/episode_end`` object, or raise ``MessageError``.

    The message is untrusted input: it must be one JSON object of at most
    ``END_TEXT_LIMIT`` characters with a known ``reason`` and integer counts in
    ``[0, 2**63)``; ``t`` is kept when it is a finite number (else ``t_ns`` gives it), and an
    optional ``cause`` (why it diverged) is cut to ``END_CAUSE_LIMIT`` characters. The error
    message quotes a short prefix of the text.
    """
    text = msg.data
    if len(text) > END_TEXT_LIMIT:
        raise MessageError(f'episode end of {len(text)} characters (at most '
                           f'{END_TEXT_LIMIT}): {quote(text)}')
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as error:
        raise MessageError(f'episode end is not JSON ({type(error).__name__}): '
                           f'{quote(text)}') from None
    if not isinstance(data, dict):
        raise MessageError(f'episode end is not a JSON object: {quote(text)}')
    if data.get('reason') not in END_REASONS:
        raise MessageError(f'episode end with unknown reason: {quote(text)}')
    end = {'reason': data['reason']}
    for key in END_INTEGERS:
        value = data.get(key, 0)
        if isinstance(value, bool) or not isinstance(value, int) or \
                not 0 <= value < END_INTEGER_LIMIT:
            raise MessageError(f'episode end with {key} not an integer in [0, 2**63): '
                               f'{quote(text)}')
        end[key] = value
    if 'episode' not in data or 'sample' not in data:
        raise MessageError(f'episode end without episode and sample: {quote(text)}')
    t = data.get('t')
    end['t'] = float(t) if isinstance(t, (int, float)) and not isinstance(t, bool) and \
        math.isfinite(t) else end['t_ns'] * 1e-9
    cause = data.get('cause')
    if isinstance(cause, str) and cause:
        end['cause'] = cause[:END_CAUSE_LIMIT]
    late = data.get('max_late_s')
    if isinstance(late, (int, float)) and not isinstance(late, bool) and \
            math.isfinite(late) and late >= 0:
        end['max_late_s'] = float(late)
    return end


def outcome_message(record: dict, stamp: int, number: int) -> DiagnosticArray:
    """
    Return the ``/episode/outcome`` message of a scored episode's record (module docstring).

    ``record`` is the episode client's (``evaluate --json``) object, whose ``outcome`` is one
    of ``core.metrics.OUTCOMES``; ``stamp`` the episode's end (ns); ``number`` the episode's.
    """
    outcome = record['outcome']
    if outcome not in OUTCOMES:
        raise ValueError(f'an outcome message needs one of {", ".join(OUTCOMES)}, got '
                         f'{outcome!r}')
    metrics = [record.get(key) for key in OUTCOME_KEYS[3:]]
    texts = [outcome, str(OUTCOMES.index(outcome)), str(int(number))] + [
        'nan' if value is None else repr(float(value)) for value in metrics]
    status = DiagnosticStatus(level=OUTCOME_LEVELS[outcome], name=OUTCOME_STATUS,
                              message=outcome,
                              values=[KeyValue(key=key, value=text)
                                      for key, text in zip(OUTCOME_KEYS, texts)])
    array = DiagnosticArray(status=[status])
    array.header.stamp = time_from_ns(stamp)
    return array
