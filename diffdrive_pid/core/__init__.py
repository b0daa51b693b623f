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
The ROS-free core: model, references, controllers, episodes, metrics and optimizers.

Nothing in this package imports rclpy. Every formula of docs/model.md lives here
once, written for a batch of N robots or N gain vectors. Importing the package does nothing
else: the modules that define numba kernels choose numba's cache folder themselves
(``numba_cache``), and the scenario's modules (``scenario``, ``schema``, ``parameters``,
``references``) import no numba at all.
"""
