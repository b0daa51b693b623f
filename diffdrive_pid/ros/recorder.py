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
Record topics to one ROS 2 MCAP file: a library class and the ``recorder`` executable.

``recorder -o FILE.mcap (--topics /a /b ... | --all) [--duration S] [--overwrite]`` records
like ``ros2 bag record -s mcap`` until Ctrl-C, SIGTERM or another of ``stop.STOP_SIGNALS``
(SIGHUP, SIGQUIT, SIGUSR1, SIGUSR2; or ``--duration`` seconds), finalises the file and exits
0. An existing ``FILE.mcap`` is refused (exit 2) unless ``--overwrite``.

:class:`Recorder` subscribes with raw (serialised) subscriptions to each topic as soon as the
graph shows a publisher for it (type and offered QoS come from the graph; the request adapts
to the offers like rosbag2: reliable and transient-local only if every publisher offers it).
Programs add their own messages with :meth:`Recorder.write` and the run's parameters with
:meth:`Recorder.add_run_metadata`.

Times as rosbag2 writes them (``ros.mcap_ros2``): the log time is the receive time in the
recorder's clock (rmw's receive time; the node's clock under ``use_sim_time``), the publish time
the publisher's source timestamp. Both come from the message info, which rclpy's Python
executors give a callback and its events executor does not (a callback that takes it fails
there): on the events executor the log time is the node's clock when the callback runs and
the publish time the same. A message the program writes is logged at the node's clock, its
publish time the same.

Run metadata convention: an MCAP metadata record named ``diffdrive_pid.run`` (``RUN_METADATA``)
whose values are strings: ``scenario`` is the JSON of ``Scenario.to_dict()`` (``replay`` takes
``dt``, ``t_end`` and the distance-error mode from it); the tuner adds ``algorithm``,
``settings`` (JSON), ``seed`` and ``gains`` (JSON list ``[kp1, ki1, kd1, kp2, ki2, kd2]``); any
other key is free. Values that are not strings are stored as JSON.
"""

from __future__ import annotations

import os
import time
from typing import Any, Mapping, Sequence

from diffdrive_pid.core.errors import RunFailure
from diffdrive_pid.records.names import RUN_METADATA, RUN_TOPICS  # noqa: F401
from diffdrive_pid.ros.mcap_ros2 import (DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD, McapWriter,
                                         message_class, RecordError, sim_time_ns, stamp_kind,
                                         type_name_of)
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

DEFAULT_DEPTH = 1000
DISCOVERY_PERIOD = 0.1


def request_qos(offers: Sequence[QoSProfile], depth: int = DEFAULT_DEPTH) -> QoSProfile:
    """Return the subscription QoS that matches every offer (rosbag2's adaptation)."""
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                   for o in offers)
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def run_metadata(scenario: Any = None, **fields: Any) -> dict[str, Any]:
    """Return the ``diffdrive_pid.run`` metadata: ``scenario`` (Scenario or dict) and fields."""
    data: dict[str, Any] = {}
    if scenario is not None:
        data['scenario'] = scenario.to_dict() if hasattr(scenario, 'to_dict') else dict(scenario)
    data.update({key: value for key, value in fields.items() if value is not None})
    return data


class Recorder:
    """
    Record ``topics`` (or every topic with ``all_topics``) of ``node``'s graph to ``path``.

    Subscriptions are made from ``node``'s graph as publishers appear (checked every
    ``discovery_period`` s on a steady-clock timer); messages arrive when the node's executor
    spins. ``rename`` maps a subscribed topic to the name it is written under (a namespaced
    graph recorded under the usual names). ``overwrite=False`` refuses an existing ``path``.
    ``once_per_stamp``: a message that repeats the last one written on its topic, byte for
    byte with a sim stamp (a lockstep step published again after ``retry_timeout``: ``/clock``,
    ``/odom``, ``/reference``, ``/wheel_torques`` ...), is not written again but counted in
    ``repeated`` (per topic as written); off, every message received is written, as
    ``ros2 bag record`` does. ``close()`` finalises the file.
    """

    def __init__(self, node: Node, path: str | os.PathLike,
                 topics: Sequence[str] | None = None, *, all_topics: bool = False,
                 depth: int = DEFAULT_DEPTH, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period: float | None = DEFAULT_FLUSH_PERIOD,
                 discovery_period: float = DISCOVERY_PERIOD,
                 rename: Mapping[str, str] | None = None, overwrite: bool = True,
                 once_per_stamp: bool = False) -> None:
        self.node = node
        self.once_per_stamp = once_per_stamp
        self.repeated: dict[str, int] = {}
        self._last: dict[str, bytes] = {}  # per topic written: the last stamped message
        self.rename = dict(rename or {})
        self.writer = McapWriter(path, chunk_size=chunk_size, flush_period=flush_period,
                                 overwrite=overwrite)
        self.path = self.writer.path
        self.topics = [node.resolve_topic_name(t) for t in (topics or [])]
        self.all_topics = all_topics
        self.depth = depth
        self.subscriptions: dict[str, Any] = {}
        self._own_types: dict[str, str] = {}
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(discovery_period, self._on_timer, clock=steady)
        self.discover()

    @property
    def ready(self) -> bool:
        """Return True once every requested topic has a subscription."""
        return all(topic in self.subscriptions for topic in self.topics)

    @property
    def message_count(self) -> int:
        """Count the messages written so far."""
        return self.writer.message_count

    def matched(self, topic: str) -> bool:
        """Return True if ``topic`` is subscribed and matched to at least one publisher."""
        subscription = self.subscriptions.get(topic)
        return subscription is not None and subscription.get_publisher_count() > 0

    def _on_timer(self) -> None:
        if not self.all_topics and self.ready:
            self.writer.flush_if_due()
            return
        self.discover()
        self.writer.flush_if_due()

    def discover(self) -> None:
        """Subscribe to the wanted topics that now have publishers."""
        if self.writer.closed:
            return
        graph = dict(self.node.get_topic_names_and_types())
        wanted = sorted(graph) if self.all_topics else self.topics
        for topic in wanted:
            if topic in self.subscriptions or topic in self._own_types or topic not in graph:
                continue
            if self.all_topics and any(part.startswith('_') for part in topic.split('/')):
                continue  # hidden topics
            type_name = graph[topic][0]
            offers = [info.qos_profile for info in self.node.get_publishers_info_by_topic(topic)
                      if info.topic_type == type_name]
            if not offers:
                continue  # no publisher yet: its QoS is unknown
            self._subscribe(topic, type_name, offers)

    def _subscribe(self, topic: str, type_name: str, offers: list[QoSProfile]) -> None:
        try:
            cls = message_class(type_name)
        except RecordError as error:
            self.node.get_logger().warning(f'not recording {topic}: {error}')
            self.subscriptions[topic] = None
            return
        recorded = self.rename.get(topic, topic)
        self.writer.add_channel(recorded, type_name, offers)

        clock = self.node.get_clock()
        stamped = self.once_per_stamp and stamp_kind(type_name) is not None

        def write(data: bytes, info: Mapping[str, Any] | None) -> None:
            if self.writer.closed or (stamped and self._repeats(recorded, type_name, data)):
                return
            received = info and info.get('received_timestamp')
            if not received or getattr(clock, 'ros_time_is_active', False):
                received = clock.now().nanoseconds
            published = (info and info.get('source_timestamp')) or received
            self.writer.write_serialized(recorded, data, received, published,
                                         type_name=type_name)

        if isinstance(self.node.executor, Executor):  # rclpy passes the message info
            def on_message(data: bytes, info: Mapping[str, Any]) -> None:
                write(data, info)
        else:  # the events executor (C++) fails on a callback that takes it
            def on_message(data: bytes) -> None:
                write(data, None)

        self.subscriptions[topic] = self.node.create_subscription(
            cls, topic, on_message, request_qos(offers, self.depth), raw=True)

    def _repeats(self, topic: str, type_name: str, data: bytes) -> bool:
        """Tell (and count) whether ``data`` repeats the last stamped message on ``topic``."""
        if data == self._last.get(topic) and \
                sim_time_ns(stamp_kind(type_name), data) is not None:
            self.repeated[topic] = self.repeated.get(topic, 0) + 1
            return True
        self._last[topic] = bytes(data)
        return False

    def write(self, topic: str, message: Any, log_time_ns: int | None = None,
              qos: Sequence[QoSProfile] | None = None) -> None:
        """
        Write a message the program produced itself (``qos``: what it publishes with).

        Its log time (and publish time) is ``log_time_ns``, else the node's clock now.
        """
        type_name = type_name_of(message)
        if self._own_types.get(topic) != type_name:
            self.writer.add_channel(topic, type_name, qos)
            self._own_types[topic] = type_name
        if log_time_ns is None:
            log_time_ns = self.node.get_clock().now().nanoseconds
        self.writer.write(topic, message, log_time_ns)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Write an MCAP metadata record (values that are not strings become JSON)."""
        self.writer.add_metadata(name, data)

    def add_run_metadata(self, scenario: Any = None, **fields: Any) -> None:
        """Write the ``diffdrive_pid.run`` metadata record (see the module docstring)."""
        self.writer.add_metadata(RUN_METADATA, run_metadata(scenario, **fields))

    def flush(self) -> None:
        """Finish the chunk in progress so that it survives a crash."""
        self.writer.flush()

    def close(self) -> None:
        """Stop subscribing and finalise the file (idempotent)."""
        if self.writer.closed:
            return
        for subscription in self.subscriptions.values():
            if subscription is not None:
                try:
                    self.node.destroy_subscription(subscription)
                except Exception:  # noqa: B902 (node already destroyed)
                    pass
        try:
            self.node.destroy_timer(self._timer)
        except Exception:  # noqa: B902 (node already destroyed)
            pass
        self.writer.close()

    def __enter__(self) -> 'Recorder':
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()


def make_executor(node: Node) -> Any:
    """Return a SingleThreadedExecutor holding ``node``."""
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    return executor


def wait_for_topics(executor: Any, recorder: Recorder, timeout: float = 10.0) -> None:
    """Spin until every wanted topic is subscribed and has a publisher, or raise RunFailure."""
    deadline = time.monotonic() + timeout
    while not (recorder.ready and all(recorder.matched(t) for t in recorder.topics)):
        if time.monotonic() > deadline:
            missing = [t for t in recorder.topics if not recorder.matched(t)]
            raise RunFailure(f'cannot record {", ".join(missing)}: no publisher within '
                             f'{timeout:g} s')
        executor.spin_once(timeout_sec=0.05)


def drain(executor: Any, recorder: Recorder, quiet: float = 0.1, limit: float = 2.0) -> None:
    """Take the messages already received: spin until none arrives for ``quiet`` seconds."""
    end = time.monotonic() + limit
    count = recorder.message_count
    changed = time.monotonic()
    while time.monotonic() < end and time.monotonic() - changed < quiet:
        executor.spin_once(timeout_sec=0.01)
        if recorder.message_count != count:
            count = recorder.message_count
            changed = time.monotonic()
