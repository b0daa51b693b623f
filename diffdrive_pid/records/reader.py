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
Read ROS 2 MCAP files on the ``mcap`` library, streaming, including one cut by a killed writer.

A whole file (it ends with a footer and a summary) is read through ``mcap``'s indexed reader
(``make_reader``): opening reads the header and the summary (channels, message counts,
metadata and attachments through their indexes), and :meth:`RecordReader.messages` reads the
chunks holding the topics asked for, one chunk in memory at a time, in log-time order. A file
without its end (a recording cut by SIGKILL) is read with ``mcap``'s ``StreamReader`` in file
order up to its last complete record; the first pass over it learns its channels, counts and
metadata and sets :attr:`RecordReader.warning` (how much was recovered). Nothing holds the
whole file; :meth:`RecordReader.scan` reads it once to check every record and chunk CRC.

Messages are decoded with ``rosbags`` (:func:`diffdrive_pid.core.cdr.decode_cdr`);
``ros.mcap_ros2.McapReader`` is this reader with rclpy messages.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import Any, BinaryIO, Iterator, Sequence

from diffdrive_pid.core.cdr import decode_cdr, DecodeError
from diffdrive_pid.core.errors import UsageError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader

PROFILE = 'ros2'
MESSAGE_ENCODING = 'cdr'
MAGIC = b'\x89MCAP0\r\n'
FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, offset start, CRC


class RecordError(UsageError):
    """A file that is not a readable ROS 2 MCAP record; the message is one line."""


@dataclass(frozen=True)
class ChannelInfo:
    """A channel of the file: topic, type and the rosbag2 metadata."""

    channel_id: int
    topic: str
    type_name: str
    message_encoding: str
    schema_encoding: str
    metadata: dict[str, str] = field(default_factory=dict)


@dataclass
class RecordedMessage:
    """One message read back: where, when, the CDR bytes and (if asked) the decoded message."""

    topic: str
    type_name: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    message: Any = None
    channel_id: int = -1


@dataclass(frozen=True)
class AttachmentInfo:
    """An attachment read back."""

    name: str
    media_type: str
    log_time: int
    create_time: int
    data: bytes


class RecordReader:
    """
    Read a ROS 2 MCAP file (see the module docstring); ``scan=True`` checks it all at once.

    Opening raises :class:`RecordError` for a file that is not MCAP, has another profile or a
    corrupt end; a corrupt record inside is found by the pass that reads it (or by
    :meth:`scan`). ``complete`` says whether the file has its end; for a file without one
    ``channels``, ``message_counts``, ``metadata`` and ``warning`` are known after the first
    pass (:attr:`known`).
    """

    channel_class = ChannelInfo

    def __init__(self, path: str | os.PathLike, scan: bool = False) -> None:
        self.path = Path(path)
        self.profile = ''
        self.library = ''
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, ChannelInfo] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[AttachmentInfo] = []
        self.message_counts: dict[str, int] = {}
        self.message_count = 0
        self.chunk_count = 0
        self.valid_size = 0
        self.file_size = 0
        self.warning: str | None = None
        self.known = False  # channels, counts and metadata are the whole file's
        self._indexed = False  # read through the summary's chunk indexes
        with self._open() as stream:
            self.file_size = os.fstat(stream.fileno()).st_size
            self._read_header(stream)
            self.complete = self._has_end(stream)
            if self.complete:
                self._read_summary(stream)
        if scan:
            self.scan()

    # --- opening ----------------------------------------------------------------------------

    def _fail(self, reason: str) -> RecordError:
        return RecordError(f'{self.path}: {reason}')

    def _open(self) -> BinaryIO:
        try:
            return open(self.path, 'rb')
        except FileNotFoundError:
            raise self._fail('no such file') from None
        except IsADirectoryError:
            raise self._fail('is a directory, not an MCAP file') from None
        except OSError as error:
            raise self._fail(f'cannot read: {error.strerror}') from None

    def _read_header(self, stream: BinaryIO) -> None:
        start = stream.read(len(MAGIC))
        if not start:
            raise self._fail('empty file, not an MCAP file')
        if start != MAGIC:
            raise self._fail('not an MCAP file (bad magic bytes)')
        try:
            header = next(StreamReader(stream, skip_magic=True).records)
        except Exception:  # noqa: B902 (mcap raises plain exceptions on bad bytes)
            header = None
        if not isinstance(header, Header):
            raise self._fail('not an MCAP file (no header record)')
        if header.profile != PROFILE:
            raise self._fail(f'MCAP profile is {header.profile!r}, not {PROFILE!r} (not a ROS 2 '
                             'record)')
        self.profile, self.library = header.profile, header.library
        self.valid_size = stream.tell()

    def _has_end(self, stream: BinaryIO) -> bool:
        """Return True if the file ends with a footer record and the magic bytes."""
        if self.file_size < 2 * len(MAGIC) + FOOTER_RECORD_SIZE:
            return False
        stream.seek(self.file_size - len(MAGIC))
        return stream.read(len(MAGIC)) == MAGIC

    def _read_summary(self, stream: BinaryIO) -> None:
        stream.seek(0)
        try:
            reader = make_reader(stream, validate_crcs=True)
            summary = reader.get_summary()
            metadata = list(reader.iter_metadata()) if summary is not None else []
            attachments = list(reader.iter_attachments()) if summary is not None else []
        except Exception as error:  # noqa: B902 (mcap raises plain exceptions on bad bytes)
            raise self._fail(f'corrupt file end (summary or footer: {error})') from None
        if summary is None or summary.statistics is None or not summary.chunk_indexes:
            return  # no index to read by: the first pass learns everything
        for schema in summary.schemas.values():
            self._note(schema)
        for channel in summary.channels.values():
            self._note(channel)
        for channel_id, count in summary.statistics.channel_message_counts.items():
            channel = self.channels.get(channel_id)
            if channel is not None:
                self.message_counts[channel.topic] += count
        self.message_count = summary.statistics.message_count
        self.chunk_count = len(summary.chunk_indexes)
        for record in metadata:
            self.metadata[record.name] = dict(record.metadata)
        for record in attachments:
            self._note(record)
        self.valid_size = self.file_size
        self.known = True
        self._indexed = True

    @property
    def truncated(self) -> bool:
        """Return True if the file lacks its summary and footer."""
        return not self.complete

    @property
    def topics(self) -> dict[str, str]:
        """Map each topic to its message type."""
        return {channel.topic: channel.type_name for channel in self.channels.values()}

    def require_topics(self, topics: Sequence[str]) -> None:
        """Raise :class:`RecordError` naming the ``topics`` that have no message in the file."""
        missing = [topic for topic in topics if not self.message_counts.get(topic)]
        if missing:
            present = ', '.join(sorted(t for t, n in self.message_counts.items() if n)) or 'none'
            raise RecordError(f'{self.path}: no messages on {", ".join(missing)} '
                              f'(topics with messages: {present})')

    # --- records ----------------------------------------------------------------------------

    def _note(self, record: Any) -> None:
        """Take a schema, channel, metadata or attachment record into the file's tables."""
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            schema = self.schemas.get(record.schema_id)
            self.channels[record.id] = self.channel_class(
                channel_id=record.id, topic=record.topic,
                type_name=schema.name if schema is not None else '',
                message_encoding=record.message_encoding,
                schema_encoding=schema.encoding if schema is not None else '',
                metadata=dict(record.metadata))
            self.message_counts.setdefault(record.topic, 0)
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            self.attachments.append(AttachmentInfo(record.name, record.media_type,
                                                   record.log_time, record.create_time,
                                                   bytes(record.data)))

    def _forget(self) -> None:
        """Start the tables again: a first pass over a file without its end fills them."""
        self.schemas, self.channels, self.metadata = {}, {}, {}
        self.attachments, self.message_counts = [], {}
        self.message_count = self.chunk_count = 0

    def _stream_records(self, collect: bool) -> Iterator[Any]:
        """Yield every schema, channel and message record in file order, checking CRCs."""
        if collect:
            self._forget()
        with self._open() as stream:
            stream.seek(len(MAGIC))
            records = StreamReader(stream, skip_magic=True, emit_chunks=True,
                                   validate_crcs=True).records
            offset = stream.tell()
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except Exception as error:  # noqa: B902 (framing errors, a cut record)
                    self._damaged('record', offset, error)
                    break
                try:
                    inner = (breakup_chunk(record, validate_crc=True)
                             if isinstance(record, Chunk) else [record])
                except Exception as error:  # noqa: B902 (zstd, CRC and framing errors)
                    self._damaged('chunk', offset, error)
                    break
                for item in inner:
                    if collect:
                        self._count(item)
                    if isinstance(item, (Schema, Channel, Message)):
                        yield item
                if collect:
                    self.chunk_count += isinstance(record, Chunk)
                offset = stream.tell()
                if isinstance(record, Footer):
                    break
        if collect:
            self._finish_pass(offset)

    def _damaged(self, what: str, offset: int, error: Exception) -> None:
        """Raise for a record that cannot be read in a whole file (in a cut one: its end)."""
        if self.complete:
            raise self._fail(f'corrupt {what} at byte {offset}: {error}')

    def _count(self, record: Any) -> None:
        if isinstance(record, Message):
            channel = self.channels.get(record.channel_id)
            if channel is None:
                raise self._fail(f'message on unknown channel {record.channel_id}')
            self.message_counts[channel.topic] += 1
            self.message_count += 1
        else:
            self._note(record)

    def _finish_pass(self, valid_size: int) -> None:
        """After a whole first pass: the tables are the file's, the warning says what was lost."""
        self.known = True
        if self.complete:
            self.valid_size = self.file_size
            return
        self.valid_size = valid_size
        lost = self.file_size - self.valid_size
        tail = (f'the last {lost} bytes are an unfinished record, skipped' if lost
                else 'the file ends after a complete record')
        self.warning = (f'{self.path}: truncated file (no MCAP summary and footer; was the '
                        f'writer killed?): recovered {self.message_count} messages in '
                        f'{self.chunk_count} complete chunks, {self.valid_size} of '
                        f'{self.file_size} bytes ({tail})')

    def scan(self) -> None:
        """Read the whole file once: check every record and CRC, learn channels and counts."""
        for _ in self._stream_records(collect=True):
            pass

    # --- messages ---------------------------------------------------------------------------

    def _indexed_messages(self, topics: Sequence[str] | None) -> Iterator[tuple[Channel, Any]]:
        with self._open() as stream:
            reader = make_reader(stream, validate_crcs=True)
            messages = reader.iter_messages(topics=topics)
            while True:
                try:
                    _, channel, message = next(messages)
                except StopIteration:
                    return
                except Exception as error:  # noqa: B902 (zstd, CRC and framing errors)
                    raise self._fail(f'corrupt chunk: {error}') from None
                yield self.channels[channel.id], message

    def _streamed_messages(self, topics: Sequence[str] | None
                           ) -> Iterator[tuple[ChannelInfo, Any]]:
        wanted = None if topics is None else set(topics)
        for record in self._stream_records(collect=not self.known):
            if isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is None:
                    raise self._fail(f'message on unknown channel {record.channel_id}')
                if wanted is None or channel.topic in wanted:
                    yield channel, record

    def messages(self, topics: Sequence[str] | None = None,
                 deserialize: bool = True) -> Iterator[RecordedMessage]:
        """Yield each message of ``topics`` (default: all), decoded if ``deserialize``."""
        source = (self._indexed_messages(topics) if self._indexed
                  else self._streamed_messages(topics))
        for channel, record in source:
            message = self.decode(channel, record.data) if deserialize else None
            yield RecordedMessage(channel.topic, channel.type_name, record.log_time,
                                  record.publish_time, record.sequence, bytes(record.data),
                                  message, channel.channel_id)

    def _check_decodable(self, channel: ChannelInfo) -> None:
        if channel.message_encoding != MESSAGE_ENCODING:
            raise self._fail(f'{channel.topic}: message encoding {channel.message_encoding!r}, '
                             f'not {MESSAGE_ENCODING!r}')
        if not channel.type_name:
            raise self._fail(f'{channel.topic}: no schema, cannot decode its messages')

    def decode_message(self, item: RecordedMessage) -> Any:
        """Return the decoded message of a message read with ``deserialize=False``."""
        return self.decode(self.channels[item.channel_id], item.data)

    def decode(self, channel: ChannelInfo, data: bytes) -> Any:
        """Return the message ``data`` of ``channel`` hold (``rosbags``' message object)."""
        self._check_decodable(channel)
        try:
            return decode_cdr(data, channel.type_name)
        except DecodeError as error:
            raise self._fail(f'{channel.topic}: cannot decode a {channel.type_name} message: '
                             f'{error}') from None
