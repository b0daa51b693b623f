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
The tuner node: publishes ``/tuner/progress`` and holds the run's settings as parameters.

``/tuner/progress`` is a ``std_msgs/msg/Float64MultiArray`` whose single layout dimension is
labelled ``iteration,evaluations,best_cost,elapsed_s,kp1,ki1,kd1,kp2,ki2,kd2,k_lat``: the
seven gains the best controller runs with (``k_lat`` searched, or the scenario's).
"""

from __future__ import annotations

from typing import Any

from diffdrive_pid.core.control import ALL_GAIN_NAMES
from diffdrive_pid.ros import messages
from diffdrive_pid.ros.node_support import declare, describe
from diffdrive_pid.tuning.optimizers import IterationRecord
import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

PROGRESS_LABELS = ('iteration', 'evaluations', 'best_cost', 'elapsed_s') + ALL_GAIN_NAMES


def progress_message(record: IterationRecord, best_x: np.ndarray | None,
                     elapsed: float) -> Float64MultiArray:
    """Return the ``/tuner/progress`` message of one iteration."""
    gains = best_x if best_x is not None else np.full(len(ALL_GAIN_NAMES), np.nan)
    message = Float64MultiArray()
    message.layout.dim = [MultiArrayDimension(label=','.join(PROGRESS_LABELS),
                                              size=len(PROGRESS_LABELS),
                                              stride=len(PROGRESS_LABELS))]
    message.data = [float(record.iteration), float(record.evaluations),
                    float(record.best_cost), float(elapsed)] + [float(g) for g in gains]
    return message


class TunerNode(Node):
    """Declares the tuner's parameters and publishes its progress."""

    def __init__(self, defaults: dict[str, Any], **kwargs: Any) -> None:
        super().__init__('tuner', **kwargs)
        self.option_names = list(defaults)
        for name, value in defaults.items():
            # read once at start: read-only, so that a change at run time cannot pretend
            declare(self, name, value, describe(
                name, value, f'the --{name.replace("_", "-")} option (see tuner --help); read '
                'at start', read_only=True))
        self.progress_publisher = self.create_publisher(Float64MultiArray,
                                                        messages.PROGRESS_TOPIC, 10)

    def settings(self) -> dict[str, Any]:
        """Return every declared parameter's current value (``--ros-args -p`` wins)."""
        return {parameter.name: parameter.value
                for parameter in self.get_parameters(self.option_names)}

    def publish_progress(self, record: IterationRecord, best_x: np.ndarray | None,
                         elapsed: float) -> Float64MultiArray:
        """Publish (and return) one iteration's progress."""
        message = progress_message(record, best_x, elapsed)
        self.progress_publisher.publish(message)
        return message
