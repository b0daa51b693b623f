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

"""ROS 2 messages as CDR bytes, decoded without ROS by ``rosbags`` (the Jazzy type store)."""

from __future__ import annotations

import functools
from typing import Any


class DecodeError(ValueError):
    """CDR bytes that are not a message of the type they are said to be."""


@functools.lru_cache(maxsize=1)
def typestore() -> Any:
    """Return the ROS 2 Jazzy type store of ``rosbags`` (made once)."""
    from rosbags.typesys import get_typestore, Stores
    return get_typestore(Stores.ROS2_JAZZY)


def decode_cdr(data: bytes, type_name: str) -> Any:
    """Return the message of type ``pkg/msg/Type`` that the CDR ``data`` hold."""
    store = typestore()
    if type_name not in store.fielddefs:
        raise DecodeError(f'unknown message type {type_name}')
    try:
        return store.deserialize_cdr(bytes(data), type_name)
    except Exception as error:  # noqa: B902 (rosbags raises plain exceptions on bad bytes)
        raise DecodeError(str(error) or type(error).__name__) from None
