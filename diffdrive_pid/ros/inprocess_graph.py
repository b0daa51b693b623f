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
The three nodes of one scenario in this process, lockstep: ``InProcessGraph``.

    with InProcessGraph(scenario) as graph:           # simulator + controller + trajectory
        client = graph.client()                        # an EpisodeClient on its executor
        record = client.run([158.51, 30.15, 3.4, 51.19, 196.89, 0.65])

``ros.graph`` re-exports both names (``from diffdrive_pid.ros.graph import InProcessGraph``).
"""

from __future__ import annotations

from typing import Sequence, TYPE_CHECKING

from diffdrive_pid.core.scenario import Scenario
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.controller import ControllerNode, DEFAULT_GAINS
from diffdrive_pid.ros.node_support import make_executor
from diffdrive_pid.ros.simulator import SimulatorNode
from diffdrive_pid.ros.trajectory import TrajectoryNode
import rclpy
from rclpy.logging import LoggingSeverity

if TYPE_CHECKING:
    from diffdrive_pid.ros.graph import EpisodeClient


def namespace_options(namespace: str) -> dict:
    """Return the node options that move a node, and its ``/clock``, under ``namespace``."""
    if not namespace:
        return {}
    return {'namespace': namespace,
            'cli_args': ['--ros-args', '-r', f'{messages.CLOCK_TOPIC}:={namespace}/clock']}


class InProcessGraph:
    """
    The simulator, controller and trajectory nodes of one scenario in this process, lockstep.

    Initialises rclpy if nobody has (and shuts it down on ``close``). ``executor`` (an
    events executor, else single-threaded, see ``make_executor``) drives all nodes: add
    others with ``add_node`` and spin with ``spin_once``; ``client()`` returns an
    ``EpisodeClient`` on the same executor. ``quiet`` logs only the nodes' errors (the
    per-episode divergence warnings are left to the caller). ``namespace`` (e.g.
    ``/tuner_graph``) puts every name, ``/clock`` included, under it, so this graph cannot
    talk to another one on the same ROS domain. ``plant`` ``mujoco`` starts
    ``mujoco_simulator``'s node instead of ``simulator``'s. Use as a context manager.
    """

    def __init__(self, scenario: Scenario, gains: Sequence[float] = DEFAULT_GAINS,
                 mode: str = 'lockstep', autostart: bool = False, executor=None,
                 quiet: bool = False, namespace: str = '', plant: str = 'model') -> None:
        self.scenario = scenario
        self._owns_rclpy = not rclpy.ok()
        if self._owns_rclpy:
            rclpy.init()
        self._extra_nodes = []
        self.namespace = namespace.rstrip('/')
        options = namespace_options(self.namespace)
        simulator = SimulatorNode
        if plant == 'mujoco':
            from diffdrive_pid.ros.mujoco_simulator import MujocoSimulatorNode as simulator
        self.simulator = simulator(scenario, mode=mode, autostart=autostart, **options)
        self.controller = ControllerNode(scenario, gains=gains, **options)
        self.trajectory = TrajectoryNode(scenario, **options)
        self._owns_executor = executor is None
        self.executor = executor if executor is not None else make_executor()
        self._quiet = quiet
        for node in self.nodes:
            if quiet:  # for a caller that reports the episodes itself, e.g. the tuner
                node.get_logger().set_level(LoggingSeverity.ERROR)
            self.executor.add_node(node)

    @property
    def nodes(self) -> tuple:
        """Return the graph's three nodes: ``(simulator, controller, trajectory)``."""
        return self.simulator, self.controller, self.trajectory

    def add_node(self, node) -> None:
        """Let the graph's executor drive ``node`` too."""
        if node not in self.executor.get_nodes():
            self.executor.add_node(node)

    def spin_once(self, timeout: float = 0.0) -> None:
        """Process at most one round of ready work, waiting up to ``timeout`` seconds."""
        self.executor.spin_once(timeout_sec=timeout)

    def client(self, node=None, **kwargs) -> 'EpisodeClient':
        """Return an ``EpisodeClient`` for this graph (on a new node unless one is given)."""
        from diffdrive_pid.ros.graph import EpisodeClient  # graph re-exports this module
        if node is None:
            node = rclpy.create_node('episode_client', **namespace_options(self.namespace))
            self._extra_nodes.append(node)
        return EpisodeClient(node, self.scenario, executor=self.executor, **kwargs)

    def close(self) -> None:
        """Destroy the nodes (and the executor and rclpy if this graph created them)."""
        for node in self._extra_nodes + list(self.nodes):
            if self._quiet and node in self.nodes:
                # levels belong to the logger's name, process-wide: give it back
                node.get_logger().set_level(LoggingSeverity.UNSET)
            try:
                self.executor.remove_node(node)
            except Exception:  # already removed or the executor is gone
                pass
            node.destroy_node()
        self._extra_nodes = []
        if self._owns_executor:
            self.executor.shutdown()
        if self._owns_rclpy and rclpy.ok():
            rclpy.shutdown()

    def __enter__(self) -> 'InProcessGraph':
        """Return the graph."""
        return self

    def __exit__(self, *exc) -> None:
        """Close the graph."""
        self.close()
