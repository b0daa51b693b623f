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
ROS 2 MCAP files: a writer that ``ros2 bag``, Foxglove and ``rosbags`` read; rclpy reading.

The file, as rosbag2's MCAP storage writes it: profile ``ros2``; one schema per message type,
named ``pkg/msg/Type``, encoding ``ros2msg``, holding the full definition (the type's ``.msg``
text, then every dependency after a line of 80 ``=`` and a ``MSG: pkg/Type`` line); channels with
message encoding ``cdr`` and metadata ``offered_qos_profiles`` (rosbag2's YAML) and
``topic_type_hash`` (``RIHS01_...``); zstd chunks, message indexes, statistics and summary.

Times, with rosbag2's meaning of each (Jazzy: ``recv_timestamp`` is written as the log time,
``send_timestamp`` as the publish time; ``rosbag2_transport/recorder.cpp``, ros2/rosbag2#1531):
a message's **log time** is when the recorder received it, in the recorder's clock (the
middleware's receive time, ns since the epoch; the recorder node's clock, i.e. ``/clock``, when
it runs with ``use_sim_time``); its **publish time** is when it was published, in the
publisher's clock (the middleware's source timestamp, ns since the epoch), or the log time where
that is not known: a message the program writes itself (:meth:`McapWriter.write` without times:
both are the time it is written), or one taken without its message info
(``ros.recorder.Recorder`` on rclpy's events executor). A message's sim time is in its own
stamp (``header.stamp``; ``clock`` of a ``rosgraph_msgs/msg/Clock``; the ``t_ns:<ns>`` layout
label of a ``std_msgs`` MultiArray, the node graph's convention: :func:`sim_time_ns` reads it
from the CDR bytes), never in either time.

Crash safety: the writer hands every finished chunk to the operating system at once (no user
space buffer) and finishes a chunk at least every ``flush_period`` seconds, so a writer killed
by SIGKILL leaves a file that is readable up to its last finished chunk; the reader
(``records.reader.RecordReader``, here :class:`McapReader` with rclpy messages) reads such a
file with a warning saying how much it recovered.
"""

from __future__ import annotations

import functools
import importlib
import json
import os
from pathlib import Path
import re
import struct
import sys
import threading
import time
from typing import Any, Mapping, Sequence

from diffdrive_pid import __version__
from diffdrive_pid.core.errors import RunFailure, UsageError
from diffdrive_pid.records.names import STAMP_PREFIX
from diffdrive_pid.records.reader import (ChannelInfo, MESSAGE_ENCODING, PROFILE,
                                          RecordError, RecordReader)
import mcap
from mcap.writer import CompressionType, Writer
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rclpy.serialization import deserialize_message, serialize_message

SCHEMA_ENCODING = 'ros2msg'
LIBRARY = f'diffdrive_pid/{__version__} (mcap-python/{mcap.__version__})'
DEFAULT_CHUNK_SIZE = 256 * 1024
DEFAULT_FLUSH_PERIOD = 1.0
DEFINITION_DELIMITER = '=' * 80 + '\n'
INFINITE_NS = 2 ** 63 - 1

# rosbag2's pattern for the field types of a .msg file (local_message_definition_source.cpp).
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset(('bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
STAMP_LABEL_PREFIX = STAMP_PREFIX.encode()


class RecordWriteError(RunFailure):
    """A recording that could not be written (e.g. a full disk); it was removed."""


# --- message types ---------------------------------------------------------------------------

def normalize_type_name(name: str) -> str:
    """Return ``pkg/msg/Type`` for ``pkg/msg/Type`` or ``pkg/Type``."""
    parts = name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise RecordError(f'not a ROS 2 message type name: {name!r}')
    return '/'.join(parts)


def type_name_of(message_or_type: Any) -> str:
    """Return ``pkg/msg/Type`` for a ROS message class or instance."""
    cls = message_or_type if isinstance(message_or_type, type) else type(message_or_type)
    module = cls.__module__.split('.')
    if len(module) < 2 or not hasattr(cls, 'get_fields_and_field_types'):
        raise RecordError(f'{cls.__qualname__} is not a ROS 2 message type')
    return f'{module[0]}/{module[1]}/{cls.__name__}'


@functools.lru_cache(maxsize=None)
def message_class(type_name: str) -> type:
    """Import and return the Python class of ``pkg/msg/Type``."""
    package, namespace, name = normalize_type_name(type_name).split('/')
    try:
        cls = getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except (ImportError, AttributeError):
        raise RecordError(f'unknown message type {type_name} (is its package installed?)'
                          ) from None
    return cls


def _share_candidates(package: str) -> list[Path]:
    candidates = []
    if os.environ.get('AMENT_PREFIX_PATH'):
        try:
            from ament_index_python.packages import get_package_share_directory
            candidates.append(Path(get_package_share_directory(package)))
        except (ImportError, LookupError, OSError, ValueError):
            pass
    candidates.append(Path(sys.prefix) / 'share' / package)
    try:
        module_file = importlib.import_module(package).__file__
    except ImportError:
        module_file = None
    if module_file:  # <prefix>/lib/pythonX.Y/site-packages/<package>/__init__.py
        for parent in Path(module_file).resolve().parents:
            candidates.append(parent / 'share' / package)
    return candidates


@functools.lru_cache(maxsize=None)
def share_directory(package: str) -> Path:
    """Return ``<prefix>/share/<package>`` holding the package's interface files."""
    for candidate in _share_candidates(package):
        if (candidate / 'msg').is_dir() or (candidate / 'srv').is_dir():
            return candidate
    raise RecordError(f'cannot find the share directory of {package} (its .msg files)')


def _interface_file(type_name: str, suffix: str) -> Path:
    package, namespace, name = normalize_type_name(type_name).split('/')
    path = share_directory(package) / namespace / f'{name}{suffix}'
    if not path.is_file():
        raise RecordError(f'no {suffix} file for {type_name} at {path}')
    return path


def _msg_dependencies(text: str, package: str) -> list[str]:
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        name = match.group(1)
        if name in _PRIMITIVES:
            continue
        found.add(name if '/' in name else f'{package}/{name}')
    return sorted(found)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """
    Return the full ``ros2msg`` definition of ``type_name``, as rosbag2 writes it.

    The type's ``.msg`` text, then each dependency not yet seen, depth first in sorted order,
    after ``'=' * 80`` and ``MSG: pkg/Type`` lines.
    """
    seen: set[str] = set()

    def text_of(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecordError(f'message definition of {type_name} nests too deeply')
        package = name.split('/')[0]
        text = _interface_file(name, '.msg').read_text()
        for dependency in _msg_dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                text += '\n' + DEFINITION_DELIMITER + f'MSG: {dependency}\n'
                text += text_of(dependency, depth - 1)
        return text

    return text_of(normalize_type_name(type_name), 100)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """Return the ``RIHS01_...`` type hash of ``type_name`` from the ``.json`` beside its .msg."""
    name = normalize_type_name(type_name)
    path = _interface_file(name, '.json')
    try:
        hashes = json.loads(path.read_text())['type_hashes']
        for entry in hashes:
            if entry['type_name'] == name:
                return entry['hash_string']
        return hashes[0]['hash_string']
    except (ValueError, KeyError, IndexError, TypeError):
        raise RecordError(f'{path}: no type hash in it') from None


def _stamp_path(cls: type, depth: int = 0) -> bool:
    """Return True if the first primitive fields of ``cls`` are a ``builtin_interfaces/Time``."""
    fields = list(cls.get_fields_and_field_types().values())
    if not fields or depth > 4:
        return False
    first = fields[0]
    if first in ('builtin_interfaces/Time', 'builtin_interfaces/msg/Time'):
        return True
    if '/' not in first or '<' in first or '[' in first:
        return False
    try:
        return _stamp_path(message_class(first), depth + 1)
    except RecordError:
        return False


@functools.lru_cache(maxsize=None)
def stamp_kind(type_name: str) -> str | None:
    """
    Return where messages of ``type_name`` carry their sim time, or ``None``.

    ``'time'``: they start with a ``builtin_interfaces/Time`` (a Header's stamp, a Clock);
    ``'layout'``: a ``std_msgs`` MultiArray whose layout has a dimension labelled
    ``t_ns:<ns>`` (the node graph's convention for ``/wheel_torques``, ``/tracking_error``).
    """
    name = normalize_type_name(type_name)
    if name.startswith('std_msgs/msg/') and name.endswith('MultiArray'):
        return 'layout'
    return 'time' if _stamp_path(message_class(name)) else None


def cdr_stamp_ns(data: bytes) -> int:
    """Return the ``builtin_interfaces/Time`` at the start of a CDR message, in ns."""
    byte_order = '<' if data[1] & 1 else '>'
    sec, nanosec = struct.unpack_from(byte_order + 'iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def cdr_layout_stamp_ns(data: bytes) -> int | None:
    """Return the ``t_ns:<ns>`` dimension label of a CDR MultiArray message, if it has one."""
    byte_order = '<' if data[1] & 1 else '>'
    try:
        (count,) = struct.unpack_from(byte_order + 'I', data, 4)
        position = 8
        for _ in range(min(count, 64)):
            position = 4 + ((position - 4 + 3) & ~3)
            (length,) = struct.unpack_from(byte_order + 'I', data, position)
            label = data[position + 4:position + 4 + length].rstrip(b'\0')
            position += 4 + length
            position = 4 + ((position - 4 + 3) & ~3) + 8  # size and stride
            if label.startswith(STAMP_LABEL_PREFIX):
                return int(label[len(STAMP_LABEL_PREFIX):])
    except (struct.error, ValueError):
        return None
    return None


def sim_time_ns(kind: str | None, data: bytes) -> int | None:
    """Return the sim time a CDR message of stamp ``kind`` carries, or ``None``."""
    if kind == 'time' and len(data) >= 12:
        stamp = cdr_stamp_ns(data)
        return stamp if stamp >= 0 else None
    if kind == 'layout':
        return cdr_layout_stamp_ns(data)
    return None


# --- QoS -------------------------------------------------------------------------------------

def _duration_yaml(nanoseconds: int, indent: str) -> str:
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return f'\n{indent}  sec: {sec}\n{indent}  nsec: {nsec}'


def _policy_key(policy: Any) -> str:
    try:
        return policy.short_key
    except (AttributeError, KeyError, ValueError):
        return 'unknown'


def qos_profiles_yaml(profiles: Sequence[QoSProfile]) -> str:
    """Return the ``offered_qos_profiles`` YAML of rosbag2 (Jazzy, string policies)."""
    if not profiles:
        return ''
    items = []
    for qos in profiles:
        durations = {name: getattr(qos, name).nanoseconds
                     for name in ('deadline', 'lifespan', 'liveliness_lease_duration')}
        items.append(
            f'- history: {_policy_key(qos.history)}\n'
            f'  depth: {int(qos.depth)}\n'
            f'  reliability: {_policy_key(qos.reliability)}\n'
            f'  durability: {_policy_key(qos.durability)}\n'
            f'  deadline:{_duration_yaml(durations["deadline"], "  ")}\n'
            f'  lifespan:{_duration_yaml(durations["lifespan"], "  ")}\n'
            f'  liveliness: {_policy_key(qos.liveliness)}\n'
            f'  liveliness_lease_duration:'
            f'{_duration_yaml(durations["liveliness_lease_duration"], "  ")}\n'
            f'  avoid_ros_namespace_conventions: '
            f'{"true" if qos.avoid_ros_namespace_conventions else "false"}')
    return '\n'.join(items)


def _policy(enum: Any, value: Any, default: Any) -> Any:
    if isinstance(value, int) and not isinstance(value, bool):
        try:
            return enum(value)
        except ValueError:
            return default
    for member in enum:
        if _policy_key(member) == str(value):
            return member
    return default


def parse_qos_profiles(text: str) -> list[QoSProfile]:
    """Parse ``offered_qos_profiles`` YAML into QoS profiles (unknown policies: defaults)."""
    import yaml
    from diffdrive_pid.core.scenario import load_yaml_text
    from rclpy.duration import Duration
    try:  # untrusted text: the node budget bounds an alias bomb
        entries = load_yaml_text(text) if text else []
    except (yaml.YAMLError, UsageError, ValueError, RecursionError):
        return []
    profiles = []
    for entry in entries if isinstance(entries, list) else []:
        if not isinstance(entry, dict):
            continue
        history = _policy(HistoryPolicy, entry.get('history'), HistoryPolicy.KEEP_LAST)
        if history not in (HistoryPolicy.KEEP_LAST, HistoryPolicy.KEEP_ALL):
            history = HistoryPolicy.KEEP_LAST
        qos = QoSProfile(
            history=history, depth=max(1, int(entry.get('depth') or 10)),
            reliability=_policy(ReliabilityPolicy, entry.get('reliability'),
                                ReliabilityPolicy.RELIABLE),
            durability=_policy(DurabilityPolicy, entry.get('durability'),
                               DurabilityPolicy.VOLATILE),
            liveliness=_policy(LivelinessPolicy, entry.get('liveliness'),
                               LivelinessPolicy.SYSTEM_DEFAULT))
        for name in ('deadline', 'lifespan', 'liveliness_lease_duration'):
            value = entry.get(name)
            if isinstance(value, dict):
                nanoseconds = int(value.get('sec', 0)) * 1_000_000_000 + int(value.get('nsec', 0))
                if 0 < nanoseconds < INFINITE_NS:
                    setattr(qos, name, Duration(nanoseconds=nanoseconds))
        profiles.append(qos)
    return profiles


def default_qos_profiles() -> list[QoSProfile]:
    """Return the offered QoS recorded for a program's own messages: reliable, depth 10."""
    return [QoSProfile(depth=10)]


# --- writing ---------------------------------------------------------------------------------

class _DirectFile:
    """
    A write-only file with no user-space buffer: each write reaches the OS at once.

    A failed write (a full disk) is kept in ``error`` and every later write is dropped, so
    that the writer's callers (subscription callbacks) go on; ``McapWriter.close`` reports it.
    """

    def __init__(self, path: Path, overwrite: bool = True) -> None:
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        self.descriptor = os.open(path, flags, 0o644)
        self.position = 0
        self.error: OSError | None = None

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view and self.error is None:
            try:
                written = os.write(self.descriptor, view)
            except OSError as error:
                self.error = error
                break
            view = view[written:]
        self.position += len(data)
        return len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self.descriptor)

    def close(self) -> None:
        if self.descriptor >= 0:
            os.close(self.descriptor)
            self.descriptor = -1


def _metadata_strings(data: Mapping[str, Any]) -> dict[str, str]:
    """Return ``data`` with every value a string (non-strings as JSON)."""
    out = {}
    for key, value in data.items():
        out[str(key)] = value if isinstance(value, str) else json.dumps(value, allow_nan=False)
    return out


class McapWriter:
    """
    Write one ROS 2 MCAP file; ``close()`` (or leaving the ``with`` block) finalises it.

    ``chunk_size`` bounds a chunk's uncompressed size; a chunk is also finished when a message
    arrives ``flush_period`` seconds after the last finished chunk, and by :meth:`flush`.
    ``overwrite=False`` refuses a file that exists (``RecordError``) instead of replacing it.
    """

    def __init__(self, path: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period: float | None = DEFAULT_FLUSH_PERIOD,
                 library: str = LIBRARY, overwrite: bool = True) -> None:
        self.path = Path(path)
        try:
            self._file = _DirectFile(self.path, overwrite)
        except FileExistsError:
            raise RecordError(f'{self.path} exists: give another name, or --overwrite to '
                              'replace it') from None
        except OSError as error:
            raise RecordError(f'{self.path}: cannot write: {error.strerror}') from None
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=library)
        self._lock = threading.RLock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._topic_types: dict[str, str] = {}
        self._sequence: dict[int, int] = {}
        self.flush_period = flush_period
        self._last_flush = time.monotonic()
        self._pending = 0
        self.message_count = 0
        self.closed = False

    def __enter__(self) -> 'McapWriter':
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.closed:
            raise RecordError(f'{self.path}: the writer is closed')

    def add_channel(self, topic: str, type_name: str,
                    qos: Sequence[QoSProfile] | str | None = None) -> int:
        """
        Register ``topic`` with messages of ``type_name``; returns the channel id.

        ``qos`` is the publishers' offered QoS (profiles or rosbag2's YAML); ``None`` records
        :func:`default_qos_profiles`. Registering the same topic and type again is a no-op.
        """
        type_name = normalize_type_name(type_name)
        with self._lock:
            self._check_open()
            key = (topic, type_name)
            if key in self._channels:
                self._topic_types[topic] = type_name
                return self._channels[key]
            if type_name not in self._schemas:
                self._schemas[type_name] = self._writer.register_schema(
                    name=type_name, encoding=SCHEMA_ENCODING,
                    data=message_definition(type_name).encode())
            if qos is None:
                qos = default_qos_profiles()
            qos_text = qos if isinstance(qos, str) else qos_profiles_yaml(qos)
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding=MESSAGE_ENCODING,
                schema_id=self._schemas[type_name],
                metadata={'offered_qos_profiles': qos_text,
                          'topic_type_hash': type_hash(type_name)})
            self._channels[key] = channel_id
            self._topic_types[topic] = type_name
            self._sequence[channel_id] = 0
            return channel_id

    def write(self, topic: str, message: Any, log_time_ns: int | None = None,
              publish_time_ns: int | None = None) -> None:
        """
        Serialise and write one ROS message (its channel is registered on first use).

        ``log_time_ns`` defaults to now (the system clock), ``publish_time_ns`` to the log time.
        """
        type_name = type_name_of(message)
        with self._lock:
            if (topic, type_name) not in self._channels:
                self.add_channel(topic, type_name)
            self._topic_types[topic] = type_name
        self.write_serialized(topic, serialize_message(message), log_time_ns, publish_time_ns,
                              type_name=type_name)

    def write_serialized(self, topic: str, data: bytes, log_time_ns: int | None = None,
                         publish_time_ns: int | None = None,
                         type_name: str | None = None) -> None:
        """Write one CDR-serialised message on ``topic`` (times as :meth:`write`)."""
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        with self._lock:
            self._check_open()
            if type_name is None:
                if topic not in self._topic_types:
                    raise RecordError(f'{topic}: no channel registered (give its type)')
                type_name = self._topic_types[topic]
            else:
                type_name = normalize_type_name(type_name)
            channel_id = self._channels.get((topic, type_name))
            if channel_id is None:
                channel_id = self.add_channel(topic, type_name)
            if publish_time_ns is None:
                publish_time_ns = log_time_ns
            sequence = self._sequence[channel_id] = self._sequence[channel_id] + 1
            self._writer.add_message(channel_id=channel_id, log_time=int(log_time_ns),
                                     data=bytes(data), publish_time=int(publish_time_ns),
                                     sequence=sequence % (1 << 32))
            self.message_count += 1
            self._pending += 1
            self.flush_if_due()

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Write an MCAP metadata record ``name`` (values that are not strings become JSON)."""
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name, _metadata_strings(data))

    def add_attachment(self, name: str, data: bytes,
                       media_type: str = 'application/octet-stream',
                       log_time_ns: int | None = None, create_time_ns: int | None = None) -> None:
        """Write an MCAP attachment (a file carried in the record)."""
        now = time.time_ns()
        with self._lock:
            self._check_open()
            self._writer.add_attachment(
                create_time=now if create_time_ns is None else int(create_time_ns),
                log_time=now if log_time_ns is None else int(log_time_ns),
                name=name, media_type=media_type, data=bytes(data))

    def flush(self) -> None:
        """Finish the chunk in progress (if it holds messages) and hand it to the OS."""
        with self._lock:
            if self.closed:
                return
            if self._pending:
                self._writer.flush()
            self._pending = 0
            self._last_flush = time.monotonic()

    def flush_if_due(self) -> None:
        """Flush if a chunk has been open for longer than ``flush_period``."""
        if (self._pending and self.flush_period is not None
                and time.monotonic() - self._last_flush >= self.flush_period):
            self.flush()

    def close(self) -> None:
        """
        Write the last chunk, the indexes, statistics, summary and footer; close the file.

        If a write failed (a full disk) the file is removed, never left half written, and
        ``RecordWriteError`` says so in one line.
        """
        with self._lock:
            if self.closed:
                return
            self.closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()
            error = self._file.error
            if error is not None:
                try:
                    os.unlink(self.path)
                except OSError:
                    pass
                raise RecordWriteError(f'{self.path}: {error.strerror or error} after '
                                       f'{self.message_count} messages: the recording was '
                                       'removed')


# --- reading ---------------------------------------------------------------------------------

class RosChannelInfo(ChannelInfo):
    """A channel of the file, with its offered QoS as rclpy profiles."""

    @property
    def qos_profiles(self) -> list[QoSProfile]:
        """Return the publishers' offered QoS recorded with the channel."""
        return parse_qos_profiles(self.metadata.get('offered_qos_profiles', ''))


class McapReader(RecordReader):
    """
    ``records.reader.RecordReader`` with rclpy messages; opening reads the whole file once.

    Opening checks every record and chunk CRC (a corrupt file raises :class:`RecordError`); a
    file without its end (no footer) is read up to its last complete record, and
    :attr:`warning` says how much was recovered.
    """

    channel_class = RosChannelInfo

    def __init__(self, path: str | os.PathLike) -> None:
        super().__init__(path, scan=True)
        self._classes: dict[int, type] = {}

    def decode(self, channel: ChannelInfo, data: bytes) -> Any:
        """Return the rclpy message ``data`` of ``channel`` hold."""
        self._check_decodable(channel)
        cls = self._classes.get(channel.channel_id)
        if cls is None:
            cls = self._classes[channel.channel_id] = message_class(channel.type_name)
        try:
            return deserialize_message(bytes(data), cls)
        except Exception as error:  # noqa: B902 (rclpy raises plain exceptions)
            raise self._fail(f'{channel.topic}: cannot decode a {channel.type_name} message: '
                             f'{error}') from None
