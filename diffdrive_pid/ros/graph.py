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
The node graph as a library: the three nodes in one process, and a client that runs episodes.

``InProcessGraph`` lives in ``ros.inprocess_graph`` and is re-exported here.

    with InProcessGraph(scenario) as graph:           # simulator + controller + trajectory
        client = graph.client()                        # shares the graph's executor
        record = client.run([158.51, 30.15, 3.4, 51.19, 196.89, 0.65])

``EpisodeClient`` works on any running graph (the same process or others): it pushes its
scenario to the three nodes' parameters, sets the gains through the controller's parameter
service, resets the controller and then the simulator, collects the true pose
(``/simulator/ground_truth``) and ``/reference`` at the sample times, the controller's ``e_d``
(``/tracking_error``) and the applied torques (``/joint_states``) until the episode is
complete or has diverged, and returns the ``evaluate --json`` object: the samples are placed
by stamp and scored by ``records.episode_samples.EpisodeSamples``, the assembler ``replay``
uses too (``core.metrics.metrics_from_traces``). Each scored episode's outcome and metrics
are published on ``/episode/outcome`` (``ros.messages.outcome_message``, a
``diagnostic_msgs/DiagnosticArray`` stamped with the episode's end), so that a recording of
the graph holds them. Everything runs on
one executor driven by ``spin_once`` loops: pass the caller's executor to share one thread.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Mapping, Sequence

from diffdrive_pid.core.control import ALL_GAIN_NAMES, GAIN_NAMES
from diffdrive_pid.core.errors import RunFailure
from diffdrive_pid.core.gains import gain_error
from diffdrive_pid.core.scenario import quote, Scenario
from diffdrive_pid.records.episode_samples import EpisodeSamples, late_note
from diffdrive_pid.records.names import NODES
from diffdrive_pid.records.stamps import stamp_ns
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.controller import (ControllerNode, GAIN_PARAMETERS,
                                          LATERAL_GAIN_PARAMETER)
from diffdrive_pid.ros.inprocess_graph import InProcessGraph, namespace_options
from diffdrive_pid.ros.node_support import (CONTROLLER_SECTIONS, make_executor,
                                            scenario_parameters, scenario_with_parameters,
                                            SIMULATOR_SECTIONS, TRAJECTORY_SECTIONS)
from diffdrive_pid.ros.simulator import SimulatorNode
from diffdrive_pid.ros.trajectory import TrajectoryNode
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from std_srvs.srv import Trigger

NODE_SECTIONS = dict(zip(NODES, (SIMULATOR_SECTIONS, CONTROLLER_SECTIONS, TRAJECTORY_SECTIONS)))
NODE_NAMES = NODES  # the three roles, each also its node's default name
# Where a graph has exactly one endpoint: (publisher | server, name, the node that owns it).
# A second simulator (or controller, trajectory node) on the domain would mix two episodes.
SINGLE_ENDPOINTS = (
    ('publisher', messages.CLOCK_TOPIC, 'simulator'),
    ('publisher', messages.ODOM_TOPIC, 'simulator'),
    ('publisher', messages.GROUND_TRUTH_TOPIC, 'simulator'),
    ('publisher', messages.JOINT_STATES_TOPIC, 'simulator'),
    ('publisher', messages.EPISODE_END_TOPIC, 'simulator'),
    ('server', messages.SIMULATOR_RESET, 'simulator'),
    ('publisher', messages.TORQUE_TOPIC, 'controller'),
    ('publisher', messages.ERROR_TOPIC, 'controller'),
    ('server', messages.CONTROLLER_RESET, 'controller'),
    ('publisher', messages.REFERENCE_TOPIC, 'trajectory'))
UNKNOWN_NAMESPACE, UNKNOWN_NODE = '_NODE_NAMESPACE_UNKNOWN_', '_NODE_NAME_UNKNOWN_'  # rmw's
# How long a duplicate's owner may stay unnamed before it is shown so, s: a node's name comes
# on ros_discovery_info after its endpoints, later still on a loaded machine (2 s was too short
# beside a CPU hog); only a refusal waits for it.
NAME_WAIT = 5.0
# Discovery reaches a new participant one peer at a time (DESIGN.md: typically under 150 ms,
# sometimes 2.6 s): once the three nodes are found, wait until the graph has not changed for
# DISCOVERY_QUIET s (at most DISCOVERY_SETTLE s), so that a second graph or a stray publisher
# found a moment later is refused before the first episode, not during it.
DISCOVERY_QUIET, DISCOVERY_SETTLE = 0.3, 2.0
SPIN_PERIOD = 0.05  # longest single spin_once wait while polling, s
RESEND_PERIOD = 1.0  # a request unanswered this long is sent again, s
# A service answer is awaited at least this long: a discovery message lost on a loaded machine
# is repaired only at a later heartbeat of the builtin writers (a fresh client's reset went
# unanswered for 5 s, with 5 copies, in a fresh-clone CI run).
ANSWER_TIMEOUT = 15.0
# Wait for samples in flight this long after the end and after the last one [s]. Two graphs
# of three processes each on 2 CPUs delivered samples more than 1 s late (bench_cluster.py
# (d) lost 285-577 of them at 1 s, none at 10 s); a real loss is said this much later.
END_GRACE = 5.0
# Once every sample is in, wait this long for /simulator/episode_end (published right after the
# last step): the record's lateness comes from it; without it the episode is ``degraded``.
END_WAIT = 2.0


class GraphError(RunFailure):
    """The node graph is missing a node or stopped answering (a one-line message)."""


class DuplicateGraph(GraphError):
    """More than one publisher or server answers where the graph has one (see ``duplicates``)."""


class EpisodeInterrupted(GraphError):
    """The caller's stop request (e.g. SIGINT) ended the wait."""


class EpisodeClient:
    """
    Run lockstep (or real-time) episodes on a running node graph from ``node``.

    ``scenario`` is pushed to the nodes' parameters by ``wait_for_graph`` (``None``: adopt the
    running simulator's and controller's). ``executor`` drives ``node`` (and, in one process,
    the graph): the caller's, or a new one when ``None``. ``timeout`` bounds one episode in
    wall seconds; ``stall_timeout`` is how long an episode may go without progress (a service
    call at least ``ANSWER_TIMEOUT``) before the graph is declared broken. Failures raise
    ``GraphError``; ``stop`` (an object with ``requested`` and ``reason``, e.g.
    ``diffdrive_pid.tuning.stop.StopSignals``) ends any wait with ``EpisodeInterrupted`` once
    it is requested. ``abort_cross_track`` (m, ``None``: off): an episode whose cross-track
    error passes it is ended at that sample: ``/controller/stop`` holds zero effort until the
    next episode, and its record's outcome is ``aborted`` (``EpisodeSamples.aborted``).
    ``nodes`` names the three nodes by role where they are renamed (``{'simulator': 'sim2'}``,
    relative to ``node``'s namespace or absolute: ``messages.node_names``); their private
    services and topics (``/simulator/reset``, ``/simulator/ground_truth``, ...) move with
    them (``messages.under_node``).
    """

    def __init__(self, node, scenario: Scenario | None = None, executor=None,
                 timeout: float = 60.0, stall_timeout: float = 5.0, stop=None,
                 abort_cross_track: float | None = None,
                 nodes: Mapping[str, str] | None = None) -> None:
        self.node = node
        self.nodes = messages.node_names(nodes)
        under = self.under
        self.abort_cross_track = abort_cross_track
        self.stop = stop
        self.scenario = scenario
        self.timeout = float(timeout)
        self.stall_timeout = float(stall_timeout)
        self._owns_executor = executor is None
        self.executor = make_executor(context=node.context) if executor is None else executor
        if node not in self.executor.get_nodes():
            self.executor.add_node(node)
        self._subscriptions = [
            node.create_subscription(messages.Float64MultiArray, messages.ERROR_TOPIC,
                                     self._on_error, messages.STREAM_QOS),
            node.create_subscription(messages.Odometry, messages.ODOM_TOPIC, self._on_odom,
                                     messages.STREAM_QOS),
            node.create_subscription(messages.String, under(messages.EPISODE_END_TOPIC),
                                     self._on_end, messages.CONTROL_QOS),
            *messages.subscribe_episode_samples(node, self._on_truth, self._on_reference,
                                                self._on_joint_states, self.nodes)]
        self._resets = {
            'simulator': node.create_client(Trigger, under(messages.SIMULATOR_RESET)),
            'controller': node.create_client(Trigger, under(messages.CONTROLLER_RESET))}
        self._stop_client = node.create_client(Trigger, under(messages.CONTROLLER_STOP))
        self._outcome_publisher = node.create_publisher(
            messages.DiagnosticArray, messages.OUTCOME_TOPIC, messages.CONTROL_QOS)
        before = set(node.clients)
        self._parameters = {role: AsyncParameterClient(node, name)
                            for role, name in self.nodes.items()}
        self._parameter_service_clients = [c for c in node.clients if c not in before]
        self._collection: EpisodeSamples | None = None
        self._ends: dict[int, dict] = {}
        self._odom_at = 0.0
        self._started = 0.0
        self._ready = False
        self.ignored_ends = 0  # malformed /simulator/episode_end messages ignored
        self.original_gains: list[float] | None = None  # the controller's, before our first
        self._has_lateral_gain = False  # the controller has a lateral_gain parameter
        self.last_traces: dict | None = None
        self.last_episode: dict | None = None

    # --- subscriptions ----------------------------------------------------------------------

    def _on_error(self, msg) -> None:
        if self._collection is None:
            return
        try:
            stamp, values = messages.read_labelled_array(msg, messages.ERROR_LABELS)
        except messages.MessageError:
            return
        if stamp is not None:
            self._collection.add_distance_error(stamp, values[3], values)

    def _on_odom(self, msg) -> None:
        self._odom_at = time.monotonic()

    def _on_truth(self, msg) -> None:
        if self._collection is not None:
            self._collection.add_truth(*messages.read_pose(msg))

    def _on_reference(self, msg) -> None:
        if self._collection is not None:
            self._collection.add_reference(*messages.read_pose(msg))

    def _on_joint_states(self, msg) -> None:
        if self._collection is None:
            return
        try:
            self._collection.add_torques(*messages.read_wheel_efforts(msg))
        except messages.MessageError:
            return

    def _on_end(self, msg) -> None:
        try:
            end = messages.read_episode_end(msg)
        except messages.MessageError as error:  # untrusted input: say so, keep going
            self.ignored_ends += 1
            self.node.get_logger().warning(f'ignoring /simulator/episode_end: {error}',
                                           throttle_duration_sec=2.0)
            return
        self._ends[end['episode']] = end

    # --- waiting ----------------------------------------------------------------------------

    def _spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Spin the executor until ``done()`` or ``timeout`` seconds; returns ``done()``."""
        deadline = time.monotonic() + timeout
        while not done():
            if self.stop is not None and self.stop.requested:
                raise EpisodeInterrupted(self.stop.reason or 'interrupted')
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return done()
            self.executor.spin_once(timeout_sec=min(SPIN_PERIOD, remaining))
        return True

    def _result(self, send: Callable[[], Future], what: str, resend: bool = True):
        """
        Return the answer to the request ``send()`` makes, sent again while none comes.

        A server drops its answer when its response writer has not yet matched our reader
        within 100 ms (rmw_fastrtps ``__rmw_send_response``: "client will not receive
        response"), which a loaded machine's discovery can make happen at a first call. So a
        request is sent again every ``RESEND_PERIOD`` s until ``stall_timeout``: parameters
        and the controller's reset are idempotent, and the simulator's reset starts a new
        episode that the samples follow (``EpisodeSamples``). The answer taken is the last
        copy's: a server takes one client's requests in order, so every copy is done by then.
        The wait is ``stall_timeout``, at least ``ANSWER_TIMEOUT``.
        """
        future, patience = send(), max(self.stall_timeout, ANSWER_TIMEOUT)
        deadline = time.monotonic() + patience
        while not self._spin_until(future.done, min(RESEND_PERIOD if resend else math.inf,
                                                    deadline - time.monotonic())):
            if time.monotonic() >= deadline:
                raise GraphError(f'{what}: no answer within {patience:g} s '
                                 f'({self._presence()})')
            future = send()
        if future.exception() is not None:
            raise GraphError(f'{what}: {future.exception()}')
        return future.result()

    def under(self, name: str) -> str:
        """Return the topic or service ``name`` as this graph's nodes have it (renamed)."""
        return messages.under_node(name, self.nodes)

    @property
    def controller_name(self) -> str:
        """Return the controller's full name (``/controller``, ``/robot1/left``)."""
        return self._full('controller')

    def _full(self, role: str) -> str:
        """Return the full name of the graph's node of ``role`` (in the client's namespace)."""
        name = self.nodes[role]
        return name if name.startswith('/') else \
            f'{self.node.get_namespace().rstrip("/")}/{name}'

    def _presence(self) -> str:
        names = {f'{namespace.rstrip("/")}/{name}'
                 for name, namespace in self.node.get_node_names_and_namespaces()}
        missing = [self._full(name) for name in NODE_NAMES if self._full(name) not in names]
        return f'missing node{"s" if len(missing) > 1 else ""}: {", ".join(missing)}' \
            if missing else 'all three nodes are in the graph'

    def duplicates(self) -> str:
        """
        Return what has more than one publisher or server where one is expected ('' if none).

        Names the nodes behind each (``SINGLE_ENDPOINTS``), e.g. ``2 publishers of /odom
        (/simulator, /simulator)``.
        """
        found = [f'{count} {kind}s of {resolved} ({", ".join(self._owners(kind, resolved))})'
                 for kind, resolved, count in self._single_endpoint_counts() if count > 1]
        return '; '.join(found)

    def _owners(self, kind: str, resolved: str) -> list[str]:
        """Return the full names of the nodes with a publisher or server of ``resolved``."""
        node = self.node
        if kind == 'publisher':
            pairs = [(info.node_namespace, info.node_name)
                     for info in node.get_publishers_info_by_topic(resolved)]
        else:
            pairs = [(namespace, name) for name, namespace in
                     node.get_node_names_and_namespaces()
                     if any(service == resolved for service, _ in
                            node.get_service_names_and_types_by_node(name, namespace))]
        return sorted(f'{namespace.rstrip("/")}/{name}' for namespace, name in pairs)

    def _refuse_duplicates(self, when: str) -> None:
        duplicates = self.duplicates()
        if UNKNOWN_NODE in duplicates:  # its endpoints came before its name: give it a moment
            deadline = time.monotonic() + NAME_WAIT
            while UNKNOWN_NODE in duplicates and time.monotonic() < deadline:
                self.executor.spin_once(timeout_sec=SPIN_PERIOD)
                duplicates = self.duplicates()
            duplicates = duplicates.replace(f'{UNKNOWN_NAMESPACE}/{UNKNOWN_NODE}',
                                            '<a node not yet named>')
        if duplicates:
            raise DuplicateGraph(f'{when}: more than one graph answers here: {duplicates}; '
                                 'stop the extra nodes, or give each graph its own namespace '
                                 'or ROS_DOMAIN_ID')

    def _single_endpoint_counts(self) -> list[tuple[str, str, int]]:
        """Return ``(kind, resolved name, count)`` for each of ``SINGLE_ENDPOINTS``."""
        node, counts = self.node, []
        for kind, name, _ in SINGLE_ENDPOINTS:
            name = self.under(name)
            if kind == 'publisher':
                resolved = node.resolve_topic_name(name)
                counts.append((kind, resolved, node.count_publishers(resolved)))
            else:
                resolved = node.resolve_service_name(name)
                counts.append((kind, resolved, node.count_services(resolved)))
        return counts

    def _settle_discovery(self) -> None:
        """Spin until the graph is unchanged for ``DISCOVERY_QUIET`` s (bounded)."""
        deadline = time.monotonic() + DISCOVERY_SETTLE

        def graph_view() -> tuple:
            return (sorted(self.node.get_node_names_and_namespaces()),
                    self._single_endpoint_counts())
        view, quiet_since = graph_view(), time.monotonic()
        while time.monotonic() < min(deadline, quiet_since + DISCOVERY_QUIET):
            self._spin_until(lambda: False, SPIN_PERIOD)
            now_view = graph_view()
            if now_view != view:
                view, quiet_since = now_view, time.monotonic()

    def wait_for_graph(self, timeout: float = 10.0) -> Scenario:
        """
        Wait for the three nodes, then push the scenario to them; returns the scenario.

        Raises ``GraphError`` naming what is missing after ``timeout`` seconds.
        """
        topic, service = self.node.resolve_topic_name, self.node.resolve_service_name
        subscriptions = self._subscriptions
        needs = [
            ('simulator', f'service {service(self.under(messages.SIMULATOR_RESET))}',
             self._resets['simulator'].service_is_ready),
            ('simulator', f'topic {topic(messages.ODOM_TOPIC)}',
             lambda: subscriptions[1].get_publisher_count() > 0),
            ('controller', f'service {service(self.under(messages.CONTROLLER_RESET))}',
             self._resets['controller'].service_is_ready),
            ('controller', f'topic {topic(messages.ERROR_TOPIC)}',
             lambda: subscriptions[0].get_publisher_count() > 0),
            ('simulator', f'topic {topic(self.under(messages.GROUND_TRUTH_TOPIC))}',
             lambda: subscriptions[3].get_publisher_count() > 0),
            ('simulator', f'topic {topic(messages.JOINT_STATES_TOPIC)}',
             lambda: subscriptions[5].get_publisher_count() > 0),
            ('simulator', f'topic {topic(self.under(messages.EPISODE_END_TOPIC))}',
             lambda: subscriptions[2].get_publisher_count() > 0),
            ('trajectory', f'topic {topic(messages.REFERENCE_TOPIC)}',
             lambda: subscriptions[4].get_publisher_count() > 0),
        ] + [(name, f'parameter services of {self._full(name)}', client.services_are_ready)
             for name, client in self._parameters.items()]
        self._spin_until(lambda: all(ready() for _, _, ready in needs), timeout)
        missing = [(name, what) for name, what, ready in needs if not ready()]
        if missing:
            nodes = list(dict.fromkeys(name for name, _ in missing))
            node_word = 'node' if len(nodes) == 1 else 'nodes'
            start = nodes[0] if len(nodes) == 1 else '<node>'
            namespace = self.node.get_namespace().rstrip('/')
            remaps = [f'-r __ns:={namespace}'] if namespace else []
            if len(nodes) == 1 and self._full(start) != f'{namespace}/{start}':  # renamed
                namespace, _, base = self._full(start).rpartition('/')
                remaps = ([f'-r __ns:={namespace}'] if namespace else []) + \
                    [f'-r __node:={base}']
            where = f' --ros-args {" ".join(remaps)}' if remaps else ''
            raise GraphError(f'no {", ".join(map(self._full, nodes))} {node_word} found within '
                             f'{timeout:g} s (missing {", ".join(what for _, what in missing)});'
                             f' start {"it" if len(nodes) == 1 else "them"} with `ros2 run '
                             f'diffdrive_pid {start}{where}` or `python -m diffdrive_pid '
                             f'{start}{where}`')
        self._settle_discovery()
        self._refuse_duplicates('refusing the graph')
        self.configure()
        self._ready = True
        return self.scenario

    def configure(self, scenario: Scenario | None = None) -> Scenario:
        """
        Push ``scenario`` (default: the client's) to the three nodes; returns it.

        With no scenario at all, adopt the running simulator's and controller's. Later
        episodes use it; nodes apply it at once (the simulator at its next reset).
        """
        if scenario is not None:
            self.scenario = scenario
        if self.scenario is None:
            values = self._get_parameters('simulator', SIMULATOR_SECTIONS)
            values.update(self._get_parameters('controller', ('controller',)))
            try:
                self.scenario = scenario_with_parameters(Scenario(), values)
            except Exception as error:
                raise GraphError(f'the running graph has an unusable scenario: {error}') from None
        for name, sections in NODE_SECTIONS.items():
            parameters = [Parameter(key, value=value) for key, value in
                          scenario_parameters(self.scenario, sections).items()]
            client = self._parameters[name]
            result = self._result(lambda: client.set_parameters_atomically(parameters),
                                  f'setting the scenario of {self._full(name)}')
            if not result.result.successful:
                raise GraphError(f'{self._full(name)} rejected the scenario: '
                                 f'{result.result.reason}')
        return self.scenario

    def _get_parameters(self, name: str, sections: Sequence[str]) -> dict:
        names = list(scenario_parameters(Scenario(), sections))
        result = self._result(lambda: self._parameters[name].get_parameters(names),
                              f'reading the scenario of {self._full(name)}')
        return {key: parameter_value_to_python(value) for key, value in zip(names, result.values)}

    # --- episodes ---------------------------------------------------------------------------

    def controller_gains(self) -> list[float]:
        """
        Return the controller's gains as it has them now: six, and ``k_lat`` if it has one.

        ``k_lat`` (its ``lateral_gain``) is the seventh when it is > 0; at 0 (the paper's
        loop) or on a controller without that parameter (an older node) there are six.
        """
        names = list(GAIN_PARAMETERS) + [LATERAL_GAIN_PARAMETER]
        result = self._result(lambda: self._parameters['controller'].get_parameters(names),
                              f'reading the gains of {self._full("controller")}')
        values = [parameter_value_to_python(value) for value in result.values]
        lateral_gain = values.pop()
        self._has_lateral_gain = lateral_gain is not None
        return [float(value) for value in values] + ([float(lateral_gain)] if lateral_gain
                                                     else [])

    def restore_gains(self, gains: Sequence[float] | None = None) -> list[float] | None:
        """
        Give the controller back the gains it had before this client's first episode.

        With ``gains`` (e.g. a tuner's best), set those instead. Runs even after a stop
        request (it is the clean-up); returns what was set (``None``: nothing to put back).
        """
        target = self.original_gains if gains is None else [float(g) for g in gains]
        if target is None:
            return None
        stop, self.stop = self.stop, None
        try:
            self.set_gains(target)
        finally:
            self.stop = stop
        return target

    def set_gains(self, gains: Sequence[float]) -> None:
        """
        Set the controller's gains ``[kp1, ki1, kd1, kp2, ki2, kd2]`` (and ``k_lat``).

        Seven set ``lateral_gain`` too; six set it to the scenario's (undoing an earlier
        seventh), on a controller that has it.
        """
        if self.original_gains is None:  # what restore_gains puts back
            self.original_gains = self.controller_gains()
        gains = [float(g) for g in gains]
        if len(gains) not in (len(GAIN_NAMES), len(ALL_GAIN_NAMES)):
            raise ValueError(f'expected 6 or 7 gains, got {len(gains)}')
        names = list(GAIN_PARAMETERS)
        if self._has_lateral_gain:
            names.append(LATERAL_GAIN_PARAMETER)
            if len(gains) == len(GAIN_NAMES) and self.scenario is not None:
                gains.append(float(self.scenario.controller.lateral_gain))
        elif len(gains) > len(GAIN_NAMES):
            raise GraphError(f'{self._full("controller")} has no {LATERAL_GAIN_PARAMETER} '
                             'parameter for the seventh gain')
        for name, value in zip(names, gains):
            problem = gain_error(name, value)
            if problem:
                raise ValueError(problem)
        parameters = [Parameter(name, value=value) for name, value in zip(names, gains)]
        result = self._result(lambda: self._parameters['controller'].set_parameters_atomically(
            parameters), f'setting the gains of {self._full("controller")}')
        if not result.result.successful:
            raise GraphError(f'{self._full("controller")} rejected the gains: '
                             f'{result.result.reason}')

    def _reset(self, name: str) -> str:
        # A simulator reset sent again starts another episode; the answer taken is the last
        # copy's, and EpisodeSamples starts each topic over at that episode's t = 0.
        response = self._result(lambda: self._resets[name].call_async(Trigger.Request()),
                                f'{self._full(name)}/reset')
        if not response.success:
            raise GraphError(f'{self._full(name)}/reset failed: {response.message}')
        return response.message

    def run(self, gains: Sequence[float], traces: bool = False) -> dict:
        """
        Run one episode with ``gains``; returns the ``evaluate --json`` object.

        ``gains`` has 6 entries, or 7 with ``k_lat`` last (``set_gains``). The object holds
        the core's metrics, ``cross_track_rms``, ``cross_track_max`` and ``outcome`` included.
        With ``traces`` the object also holds ``'traces'``: arrays ``t, e_x, e_y, e_theta,
        e_d, theta`` of the samples used (``last_traces`` always holds them). The client stops
        at the first diverged sample without waiting for the episode's end.
        """
        self.start(gains)
        return self.finish(traces)

    def start(self, gains: Sequence[float]) -> None:
        """
        Set ``gains`` and start an episode; ``finish`` collects it.

        Between the two the executor may drive other work (other graphs' episodes).
        """
        if not self._ready:
            self.wait_for_graph()
        self._started = time.monotonic()
        self.set_gains(gains)
        self._reset('controller')
        collection = EpisodeSamples(self.scenario, abort_beyond=self.abort_cross_track)
        self._collection = collection
        self._ends.clear()
        try:
            message = self._reset('simulator')
            try:
                collection.number = int(message.split()[1])
            except (IndexError, ValueError):
                raise GraphError(f'{self._full("simulator")}/reset answered {quote(message)}, '
                                 'expected '
                                 '"episode <n> started"') from None
        except BaseException:
            self._collection = None
            raise

    def finish(self, traces: bool = False) -> dict:
        """Spin until the started episode can be scored; returns its record (as ``run``)."""
        collection = self._collection
        if collection is None:
            raise GraphError('no episode was started')
        try:
            end = self._collect(collection, self._started)
        except EpisodeInterrupted:
            raise
        except GraphError:
            # a second simulator or controller that joined is the likelier cause: say so
            self._refuse_duplicates(f'episode {collection.number} not scored')
            raise
        finally:
            self._collection = None
        # a second simulator or controller that joined during the episode may have mixed in
        self._refuse_duplicates(f'episode {collection.number} not scored')
        if collection.aborted_at is not None:
            record, self.last_traces = collection.aborted()  # not scored: no outcome message
        else:
            record, self.last_traces = collection.record(end)
            self._publish_outcome(record, end, collection)
        notes = list(collection.notes.values())
        if end is not None and end.get('cause'):
            notes.append(f'the simulator ended it: {end["cause"]}')
        if end is not None and end.get('stale_torques'):
            notes.append(late_note(end, collection.filled))
        self.last_episode = {'episode': collection.number, 'end': end,
                             'wall_time': time.monotonic() - self._started, 'notes': notes,
                             'filled': dict(collection.filled)}
        if traces:
            record['traces'] = self.last_traces
        return record

    def _publish_outcome(self, record: dict, end: dict | None,
                         collection: EpisodeSamples) -> None:
        """Publish a scored episode's record on ``/episode/outcome``, stamped with its end."""
        # the simulator's end, else the last sample scored (the end did not come in END_WAIT)
        stamp = end['t_ns'] if end is not None else stamp_ns(len(self.last_traces['t']) - 1,
                                                             collection.dt)
        self._outcome_publisher.publish(messages.outcome_message(record, stamp,
                                                                 collection.number))

    def _collect(self, collection: EpisodeSamples, started: float) -> dict | None:
        """Spin until the metrics can be computed; returns the episode end (or ``None``)."""
        progress_at, received, ended_at, complete_at = time.monotonic(), -1, None, None
        while True:
            if collection.aborted_at is not None:
                response = self._result(lambda: self._stop_client.call_async(Trigger.Request()),
                                        self._full('controller') + '/stop')
                if not response.success:
                    raise GraphError(f'{self._full("controller")}/stop failed: '
                                     f'{response.message}')
                return None
            end = self._ends.get(collection.number)
            if end is not None and end['reason'] == 'interrupted':
                raise GraphError(f'episode {collection.number} was interrupted by another '
                                 f'{self._full("simulator")}/reset')
            now = time.monotonic()
            if collection.complete(end):
                # every sample is in: the simulator's end (its lateness) follows within END_WAIT
                complete_at = complete_at or now
                if end is not None or now - complete_at > END_WAIT:
                    return end
            if collection.received != received:
                progress_at, received = now, collection.received
            if end is not None:
                ended_at = ended_at or now
                # samples still arriving after the end are in flight (a loaded machine): wait
                # while they come, give up END_GRACE after the end and the last of them
                quiet = now - max(ended_at, progress_at) > END_GRACE
                if quiet and collection.fill_late(end):
                    return end
                if quiet:
                    raise GraphError(f'episode {collection.number} ended ({end["reason"]}) with '
                                     f'{collection.missing(end)} samples lost: '
                                     f'{collection.missing_detail(end)}')
            if now - started > self.timeout:
                raise GraphError(f'episode {collection.number} took longer than '
                                 f'{self.timeout:g} s (at t = {collection.last_time():.2f} s)')
            # once the end is in, END_GRACE above decides (the stall timer, as long, raced it)
            if end is None and now - progress_at > self.stall_timeout:
                raise GraphError(f'episode {collection.number}: no new sample for '
                                 f'{self.stall_timeout:g} s at t = {collection.last_time():.2f}'
                                 f' s of {collection.t_end:g} s: {self._diagnosis(now)}')
            self.executor.spin_once(timeout_sec=SPIN_PERIOD)

    def _diagnosis(self, now: float) -> str:
        presence = self._presence()
        if not presence.startswith('all'):
            return presence
        if now - self._odom_at < 1.0:
            return 'the simulator re-publishes its step but the controller or the trajectory ' \
                   'node does not answer'
        return 'the simulator stopped publishing /odom (stopped or killed?)'

    def close(self) -> None:
        """Drop the client's subscriptions and reset clients (and its own executor)."""
        for subscription in self._subscriptions:
            self.node.destroy_subscription(subscription)
        for client in list(self._resets.values()) + [self._stop_client]:
            self.node.destroy_client(client)
        if self._outcome_publisher is not None:
            self.node.destroy_publisher(self._outcome_publisher)
            self._outcome_publisher = None
        for client in self._parameter_service_clients:
            self.node.destroy_client(client)
        self._parameter_service_clients = []
        self._subscriptions = []
        self._resets = {}
        self._parameters = {}
        if self._owns_executor:
            self.executor.remove_node(self.node)
            self.executor.shutdown()


__all__ = ['ControllerNode', 'DuplicateGraph', 'EpisodeClient', 'GraphError', 'InProcessGraph',
           'make_executor', 'namespace_options', 'NODE_NAMES', 'SimulatorNode', 'TrajectoryNode']
