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
``replay --republish``: a recording's messages played back on their topics (rclpy).

The analysis of a recording (metrics, figures) needs no ROS: ``diffdrive_pid.records.replay``.
Here the messages are published with their recorded QoS, a volatile history at least 1000
deep (``player_qos``; reliable, keep last 1000 where the file has none), like ``ros2 bag
play``: if the file has ``/clock``, on the sim-time line (stamped messages at their stamp, the
others at the latest stamp before them; episodes follow one another), else on the log-time line
with a ``/clock`` published from it; ``--rate`` scales the speed. The file is streamed, never
held whole.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Iterator, Sequence

from diffdrive_pid.core.errors import EXIT_INTERRUPTED, RunFailure
from diffdrive_pid.records.names import RECORDED
from diffdrive_pid.records.reader import RecordReader
from diffdrive_pid.ros.mcap_ros2 import message_class, parse_qos_profiles, sim_time_ns, stamp_kind
from diffdrive_pid.ros.messages import STREAM_QOS
from diffdrive_pid.tuning.stop import StopSignals

CLOCK_TOPIC = RECORDED['clock']


# --- republishing ----------------------------------------------------------------------------

def play_times(reader: RecordReader) -> Iterator[tuple[int, Any]]:
    """
    Yield ``(play time ns, message)`` in the order read, on a monotonic time line.

    With ``/clock`` in the file the line is sim time (each message's own sim time, see
    ``mcap_ros2.stamp_kind``; messages without one at the latest sim time before them);
    without it, log time. A time going back (a reset) continues the line.
    """
    sim_time = bool(reader.message_counts.get(CLOCK_TOPIC))
    kinds = {c.topic: stamp_kind(c.type_name) if c.type_name else None
             for c in reader.channels.values()}
    offset = 0
    last = None
    latest_stamp = None
    for item in reader.messages(deserialize=False):
        if sim_time:
            stamp = sim_time_ns(kinds.get(item.topic), item.data)
            if stamp is not None:
                latest_stamp = stamp
            if latest_stamp is None:
                continue  # nothing stamped yet: no sim time to place it at
            moment = latest_stamp
        else:
            moment = item.log_time
        if last is not None and moment + offset < last:
            offset = last - moment
        last = moment + offset
        yield last, item


def player_qos(offer):
    """
    Return the QoS to republish a recorded offer with: the offer, its history deep enough.

    A player sends faster than the recorded publisher did (``--rate``, bursts after a slow
    start): a volatile keep-last writer overwrites the messages a subscriber has not yet
    acknowledged once more than ``depth`` are in flight, and a reliable subscriber then
    gets a gap, not the messages (measured: the recorded keep-last 10 lost blocks of
    samples at ``--rate 25`` and ``500``). The depth does not take part in QoS matching, so
    the player keeps at least ``STREAM_QOS.depth`` of them. A transient-local offer keeps its
    own depth: that is how many a late subscriber is meant to get.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy

    if (offer.history == HistoryPolicy.KEEP_LAST
            and offer.durability != DurabilityPolicy.TRANSIENT_LOCAL):
        offer.depth = max(int(offer.depth), STREAM_QOS.depth)
    return offer


# A sample lost on the way (a full receive buffer) comes again only when the subscriber
# answers the publisher's next heartbeat, up to Fast DDS's 3 s heartbeat period later;
# destroying the publisher before then loses it for good (measured: a 2 s wait lost samples
# at --rate 25 and more often at --rate 500).
ACK_TIMEOUT_S = 10.0


def wait_for_acknowledgements(publishers, timeout_s: float) -> list[str]:
    """Wait until every reliable subscriber has every message; return the topics short."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    short = []
    for publisher in publishers:
        left = max(0.0, deadline - time.monotonic())
        if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            short.append(publisher.topic_name)
    return short


def republish(reader: RecordReader, rate: float, wait_for_subscribers: bool,
              stop: StopSignals, ros_args: Sequence[str]) -> int:
    """
    Publish the file's messages on their topics at ``rate`` times their recorded pace.

    The messages are read as they are published; a file without its end is read once before
    (``RecordReader.scan``: its channels and counts are known only then).
    """
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    if not reader.known:
        reader.scan()
    schedule = play_times(reader)
    rclpy.init(args=['replay'] + list(ros_args), signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node('replay')
        publishers = {}
        for channel in reader.channels.values():
            if not reader.message_counts.get(channel.topic) or channel.topic in publishers:
                continue
            offers = parse_qos_profiles(channel.metadata.get('offered_qos_profiles', ''))
            qos = player_qos(offers[0]) if offers else STREAM_QOS
            publishers[channel.topic] = node.create_publisher(
                message_class(channel.type_name), channel.topic, qos)
        clock_publisher = None
        if CLOCK_TOPIC not in publishers:
            clock_publisher = node.create_publisher(Clock, CLOCK_TOPIC, 10)
        if wait_for_subscribers:
            deadline = time.monotonic() + 10.0
            while (not stop.requested and time.monotonic() < deadline
                   and any(p.get_subscription_count() == 0 for p in publishers.values())):
                time.sleep(0.01)
        start_wall = time.monotonic()
        first, count = None, 0
        for moment, item in schedule:
            first = moment if first is None else first
            count += 1
            due = start_wall + (moment - first) / 1e9 / rate
            while not stop.requested:
                remaining = due - time.monotonic()
                if remaining <= 0:
                    break
                time.sleep(min(remaining, 0.05))
            if stop.requested:
                print('replay: stopped', file=sys.stderr)
                return EXIT_INTERRUPTED
            if clock_publisher is not None:
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(item.log_time, 1_000_000_000)
                clock_publisher.publish(clock)
            publishers[item.topic].publish(item.data)
        unacknowledged = wait_for_acknowledgements(publishers.values(), ACK_TIMEOUT_S)
        if unacknowledged:
            raise RunFailure(f'a reliable subscriber of {", ".join(unacknowledged)} did not '
                             f'acknowledge every message within {ACK_TIMEOUT_S:g} s of the end')
        print(f'replay: republished {count} messages on {len(publishers)} topics',
              file=sys.stderr)
        node.destroy_node()
    finally:
        if rclpy.ok():
            rclpy.shutdown()
    return 0
