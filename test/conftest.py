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
Test-wide ROS isolation: a domain of its own, localhost discovery, logs in a temp dir.

Set before anything imports rclpy; child processes inherit ``os.environ``. Under
pytest-xdist each worker (``gw0``, ``gw1``, ...) has its own domain: the run's id picks the
first, the worker's number the offset, so two workers of one run never share a domain.
"""

import atexit
import os
import shutil
import tempfile
import zlib


def ros_domain_id() -> int:
    """Return a domain in 1..100 for this test process (distinct per xdist worker)."""
    worker = os.environ.get('PYTEST_XDIST_WORKER', '')
    run = os.environ.get('PYTEST_XDIST_TESTRUNUID')
    base = zlib.crc32(run.encode()) if run else os.getpid()
    offset = int(worker[2:]) if worker.startswith('gw') and worker[2:].isdigit() else 0
    return 1 + (base + offset) % 100


os.environ['ROS_DOMAIN_ID'] = str(ros_domain_id())
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
if 'ROS_LOG_DIR' not in os.environ:
    os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='diffdrive_pid_roslog_')
    atexit.register(shutil.rmtree, os.environ['ROS_LOG_DIR'], ignore_errors=True)
os.environ.setdefault('HOME', tempfile.gettempdir())
