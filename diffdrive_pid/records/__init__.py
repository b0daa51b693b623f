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
Recordings without ROS: the graph's names, reading ROS 2 MCAP files, the episode assembler.

Nothing here imports rclpy or a ROS message package: a recording is read with the ``mcap``
library and decoded with ``rosbags``, so ``replay`` and any offline analysis run on a machine
without ROS. The node graph (``ros/``) and the executables (``cli/``) import this layer.
"""
