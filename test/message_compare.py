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

"""Field-by-field comparison of a ROS message with another reader's decoded object."""

import array

import numpy as np


def assert_same(ros, other, where='msg'):
    """Compare a ROS message with another reader's object, field by field."""
    if hasattr(type(ros), 'get_fields_and_field_types'):
        for name in ros.get_fields_and_field_types():
            assert_same(getattr(ros, name), getattr(other, name), f'{where}.{name}')
    elif isinstance(ros, (np.ndarray, array.array)):
        assert np.array_equal(np.asarray(ros), np.asarray(other)), where
    elif isinstance(ros, list):
        assert len(ros) == len(other), where
        for index, (a, b) in enumerate(zip(ros, other)):
            assert_same(a, b, f'{where}[{index}]')
    else:
        assert ros == other, where
