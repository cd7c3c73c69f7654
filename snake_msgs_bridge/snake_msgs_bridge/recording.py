"""
MCAP recordings of ROS 2 topics, without rclpy.

Write raw CDR messages with `ros2msg` schemas, read them back, summarise them, and schedule their
replay.

A recording is either one `.mcap` file or a rosbag2 bag folder (`<folder>/<folder>_0.mcap`
plus `metadata.yaml`), so `ros2 bag info/play`, Foxglove, the `mcap` Python reader (with
`mcap_ros2` decoding) and `rosbags` all read it. Messages are stored exactly as they came
off the wire; nothing is re-serialised. Times are integer nanoseconds: `log_time` is when
the recorder received a message, `publish_time` when the publisher sent it (both on the
system clock, since the Unix epoch).

QoS profiles are plain dicts in rosbag2's metadata form (version 9): `history`
('keep_last'/'keep_all'), `depth`, `reliability` ('reliable'/'best_effort'),
`durability` ('volatile'/'transient_local').
"""
from __future__ import annotations

from dataclasses import dataclass, field
import importlib
from io import BytesIO
import os
from pathlib import Path
import re
import struct
import sys
from typing import Iterator, Mapping

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Schema
from mcap.stream_reader import get_chunk_data_stream, StreamReader
from mcap.writer import CompressionType, Writer
import yaml

SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
ROSBAG2_VERSION = 9
SEPARATOR = '=' * 80
PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})
COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
               'none': CompressionType.NONE}
QOS_KEYS = ('history', 'depth', 'reliability', 'durability')
DEFAULT_QOS = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
               'durability': 'volatile'}


class RecordingError(ValueError):
    """A recording that cannot be written or read; `reason` is a machine-readable code."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


# --- message definitions -------------------------------------------------------------


def _split_type(type_name: str, package: str | None = None) -> tuple[str, str]:
    """('pkg', 'Type') of 'pkg/msg/Type', 'pkg/Type' or (inside `package`) 'Type'."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    if len(parts) == 1 and package:
        return package, parts[0]
    raise RecordingError('bad_type', f'{type_name!r} is not a message type name like pkg/msg/Type')


def find_msg_file(type_name: str) -> Path:
    """
    Return the installed .msg file of a message type.

    <prefix>/share/<pkg>/msg/<Type>.msg, with prefixes from AMENT_PREFIX_PATH, sys.prefix and the
    message module's own install tree.
    """
    pkg, name = _split_type(type_name)
    prefixes = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    try:
        module = importlib.import_module(pkg)
        prefixes.extend(Path(module.__file__).resolve().parents)
    except ImportError:
        pass
    for prefix in prefixes:
        path = prefix / 'share' / pkg / 'msg' / f'{name}.msg'
        if path.is_file():
            return path
    raise RecordingError('unknown_type',
                         f'no {pkg}/msg/{name}.msg found under {[str(p) for p in prefixes]}')


def _field_types(text: str, package: str) -> list[tuple[str, str]]:
    """(pkg, Type) of every non-primitive field of a .msg text (constants are primitive)."""
    out = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        base = re.sub(r'\[.*\]$', '', line.split()[0])   # arrays: T[], T[N], T[<=N]
        base = re.sub(r'<=\d+$', '', base)                # bounded strings: string<=N
        if base in PRIMITIVE_TYPES:
            continue
        out.append(_split_type(base, package))
    return out


def message_definition(type_name: str) -> str:
    """
    Return the concatenated ros2msg definition rosbag2 and MCAP use.

    The type's .msg text, then each dependency once (depth first), each after a line of 80 '=' and
    'MSG: pkg/Type'.
    """
    pkg, name = _split_type(type_name)
    parts, seen = [], set()

    def visit(p: str, n: str, top: bool) -> None:
        text = find_msg_file(f'{p}/msg/{n}').read_text().rstrip('\n')
        parts.append(text if top else f'{SEPARATOR}\nMSG: {p}/{n}\n{text}')
        for dep in _field_types(text, p):
            if dep not in seen:
                seen.add(dep)
                visit(*dep, top=False)

    seen.add((pkg, name))
    visit(pkg, name, top=True)
    return '\n'.join(parts) + '\n'


# --- QoS as metadata ----------------------------------------------------------------------


def _check_qos(qos: Mapping) -> dict:
    missing = [k for k in QOS_KEYS if k not in qos]
    if missing:
        raise RecordingError('bad_qos', f'QoS {dict(qos)} lacks {missing}')
    return {k: qos[k] for k in QOS_KEYS}


def _qos_v9(qos: Mapping) -> dict:
    """rosbag2 version-9 QoS entry (deadline, lifespan and lease 0: the rmw default)."""
    default = {'sec': 0, 'nsec': 0}
    return {**_check_qos(qos), 'deadline': dict(default), 'lifespan': dict(default),
            'liveliness': 'automatic', 'liveliness_lease_duration': dict(default),
            'avoid_ros_namespace_conventions': False}


def _parse_qos(text: str) -> dict | None:
    items = yaml.safe_load(text) if text else None
    if not items:
        return None
    item = items[0]
    return {k: (item[k] if k == 'depth' else str(item[k]).lower()) for k in QOS_KEYS}


# --- summary ------------------------------------------------------------------------------


@dataclass(frozen=True)
class RecordingSummary:
    """Messages per topic (and their types), first/last log time (ns), file size (bytes)."""

    path: Path
    counts: Mapping[str, int]
    types: Mapping[str, str]
    start_ns: int
    end_ns: int
    size_bytes: int

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0

    def text(self) -> str:
        """Human summary: one line per topic, then totals."""
        lines = [f'recording {self.path}: {self.message_count} messages, {self.duration_s:.3f} s, '
                 f'{self.size_bytes} bytes']
        width = max((len(t) for t in self.counts), default=0)
        for topic in sorted(self.counts):
            lines.append(f'  {topic:<{width}}  {self.counts[topic]:>8}  {self.types[topic]}')
        return '\n'.join(lines)


# --- writing ------------------------------------------------------------------------------


def mcap_path(path: str | os.PathLike) -> Path:
    """
    Return the MCAP file of a recording.

    `path` itself if it ends in .mcap, else the bag folder's `<folder>/<folder-name>_0.mcap`.
    """
    path = Path(path)
    return path if path.suffix == '.mcap' else path / f'{path.name}_0.mcap'


class RecordingWriter:
    """
    Write raw CDR messages to one MCAP file, and a bag folder's metadata.yaml.

    Writes raw CDR messages to one MCAP file (chunked, compressed), and, for a bag folder, a
    rosbag2 `metadata.yaml` beside it on finish().

    Whatever happens to the writer, finish() leaves a complete file in which every listed
    message is whole: if an exception (a KeyboardInterrupt in a program that kept Python's
    default SIGINT handling, a MemoryError) escaped add_topic() or write() halfway, the
    open chunk may hold a half-built record, so finish() does not close that chunk:
    it rewrites the file from its complete chunks plus the messages it kept since the last
    chunk reached the file (the interrupted message is the only one left out, and its
    write() raised). After such an interruption further writes are refused ('damaged').
    A finish() that failed (e.g. the disk full) raises the same error again if repeated.

    Not thread safe: call add_topic/write/finish from one thread.
    """

    def __init__(self, path: str | os.PathLike, compression: str = 'zstd',
                 chunk_size: int = 1 << 20):
        if compression not in COMPRESSION:
            raise RecordingError('bad_compression',
                                 f'compression {compression!r} is not one of {list(COMPRESSION)}')
        self.path = Path(path)
        self.file_path = mcap_path(self.path)
        self.bag_folder = self.file_path != self.path
        if self.bag_folder:
            if self.path.exists() and any(self.path.iterdir()):
                raise RecordingError('exists', f'bag folder {self.path} exists and is not empty')
            self.path.mkdir(parents=True, exist_ok=True)
        elif self.file_path.exists():
            raise RecordingError('exists', f'{self.file_path} exists; choose a new name')
        self.file_path.parent.mkdir(parents=True, exist_ok=True)
        self.compression = compression
        self.chunk_size = chunk_size
        self.summary: RecordingSummary | None = None
        self._finish_error: BaseException | None = None
        self._open()

    def _open(self) -> None:
        """Return a new MCAP file at file_path, no topics yet."""
        self._stream = open(self.file_path, 'wb')
        self._writer = Writer(self._stream, chunk_size=self.chunk_size,
                              compression=COMPRESSION[self.compression])
        self._writer.start(profile='ros2', library='snake_msgs_bridge recorder')
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self._qos: dict[str, dict] = {}
        self._hashes: dict[str, str] = {}
        self._extras: dict[str, dict] = {}      # add_topic's definition and metadata, by topic
        self._counts: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._sequence = 0
        # messages accepted since the last write reached the file: (topic, log, publish, data, seq)
        self._unflushed: list[tuple[str, int, int, bytes, int]] = []
        self._file_size = self._stream.tell()
        self._busy = False      # True while inside the mcap writer; left True if interrupted

    @property
    def damaged(self) -> bool:
        """Return True once an add_topic() or write() was interrupted halfway (class doc)."""
        return self._busy

    def add_topic(self, name: str, type_name: str, qos: Mapping, type_hash: str = '', *,
                  definition: str | None = None, metadata: Mapping[
                      str, str] | None = None) -> None:
        """
        Declare a topic (its schema and channel) before writing its messages.

        `type_hash` is the publisher's type description hash as rosbag2 stores it
        ('RIHS01_<64 hex digits>', or '' if unknown); `definition`: the ros2msg schema text,
        for a type with no installed .msg file (else it is read from the installed files);
        `metadata`: extra channel metadata.
        """
        self._check_open()
        if name in self._channels:
            if self._types[name] != type_name:
                raise RecordingError('type_conflict',
                                     f'{name} is recorded as {self._types[name]}, not {type_name}')
            return
        pkg, msg = _split_type(type_name)
        type_name = f'{pkg}/msg/{msg}'
        qos = _check_qos(qos)
        new_schema = type_name not in self._schemas
        schema = ((definition or message_definition(type_name)) if new_schema else '').encode()
        self._busy = True
        if new_schema:
            self._schemas[type_name] = self._writer.register_schema(type_name, SCHEMA_ENCODING,
                                                                    schema)
        self._channels[name] = self._writer.register_channel(
            name, MESSAGE_ENCODING, self._schemas[type_name],
            {'offered_qos_profiles': yaml.safe_dump([_qos_v9(qos)], sort_keys=False),
             'topic_type_hash': type_hash, **(metadata or {})})
        self._types[name], self._qos[name] = type_name, qos
        self._hashes[name], self._counts[name] = type_hash, 0
        self._extras[name] = {'definition': definition, 'metadata': dict(metadata or {})}
        self._file_size = self._stream.tell()
        self._busy = False

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one raw CDR message of an added topic."""
        self._check_open()
        channel = self._channels.get(topic)
        if channel is None:
            raise RecordingError('unknown_topic', f'{topic} was not added to the recording')
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        data = bytes(data)
        sequence = self._sequence + 1
        self._busy = True
        self._writer.add_message(channel, log_time=log_time_ns, publish_time=publish_time_ns,
                                 data=data, sequence=sequence)
        self._sequence = sequence
        size = self._stream.tell()
        if size != self._file_size:     # a chunk (this message the last in it) reached the file
            self._file_size = size
            self._unflushed.clear()
        else:
            self._unflushed.append((topic, log_time_ns, publish_time_ns, data, sequence))
        self._counts[topic] += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(
            self._start_ns, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)
        self._busy = False

    def _check_open(self) -> None:
        if self.summary is not None or self._finish_error is not None:
            raise RecordingError('finished', f'{self.file_path} is finished; no more writes')
        if self._busy:
            raise RecordingError('damaged', f'a write to {self.file_path} was interrupted; '
                                 'only finish() is allowed (it keeps every complete message)')

    def finish(self) -> RecordingSummary:
        """
        Write the summary section (and metadata.yaml for a bag folder); idempotent.

        After an interrupted write, first rewrites the file without the half-built record.
        """
        if self.summary is not None:
            return self.summary
        if self._finish_error is not None:
            raise self._finish_error
        try:
            if self._busy:
                self._rewrite_complete()
            start = self._start_ns or 0
            end = self._end_ns if self._start_ns is not None else 0
            info = self._bag_info(start, end)
            self._writer.add_metadata(
                'rosbag2', {'serialized_metadata': yaml.safe_dump(info, sort_keys=False)})
            self._writer.finish()
            self._stream.close()
            if self.bag_folder:
                with open(self.path / 'metadata.yaml', 'w') as f:
                    yaml.safe_dump({'rosbag2_bagfile_information': info}, f, sort_keys=False)
        except BaseException as e:
            self._finish_error = e
            self._stream.close()
            raise
        self.summary = RecordingSummary(self.path, dict(self._counts), dict(self._types), start,
                                        end, self.file_path.stat().st_size)
        return self.summary

    def _rewrite_complete(self) -> None:
        """Replace the file by one holding its complete chunks plus the unflushed messages."""
        self._stream.close()              # what reached the file: whole records only
        damaged = self.file_path.with_name(self.file_path.name + '.damaged')
        os.replace(self.file_path, damaged)
        # topics whose add_topic() completed (an interrupted one has no type recorded yet)
        topics = {n: (self._types[n], self._qos[n], self._hashes.get(n, ''),
                      self._extras.get(n, {}))
                  for n in self._types}
        unflushed = list(self._unflushed)
        self._open()
        for name, (type_name, qos, type_hash, extras) in topics.items():
            self.add_topic(name, type_name, qos, type_hash, **extras)
        last = 0
        for item in _complete_records(damaged):
            if isinstance(item, RecordedTopic):
                continue
            topic, log_ns, publish_ns, data, sequence = item
            if topic in self._channels:
                self.write(topic, data, log_ns, publish_ns)
                last = max(last, sequence)
        for topic, log_ns, publish_ns, data, sequence in unflushed:
            if sequence > last:
                self.write(topic, data, log_ns, publish_ns)
        damaged.unlink()

    def _bag_info(self, start: int, end: int) -> dict:
        count = sum(self._counts.values())
        return {
            'version': ROSBAG2_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': end - start},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': name, 'type': self._types[name],
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': [_qos_v9(self._qos[name])],
                                    'type_description_hash': self._hashes[name]},
                 'message_count': self._counts[name]}
                for name in self._channels],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [self.file_path.name],
            'files': [{'path': self.file_path.name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': end - start}, 'message_count': count}],
            'custom_data': None,
            'ros_distro': 'jazzy',
        }


# --- reading ------------------------------------------------------------------------------


@dataclass(frozen=True)
class RecordedMessage:
    """One recorded message: topic, type 'pkg/msg/Type', times (ns) and raw CDR bytes."""

    topic: str
    type_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass(frozen=True)
class RecordedTopic:
    """
    A recorded topic.

    Its type, the QoS it was offered with (None if not stored) and its type description hash
    ('RIHS01_<hex>', '' if not stored).
    """

    name: str
    type_name: str
    qos: dict | None = field(default=None)
    type_hash: str = ''


def _open_file(path: str | os.PathLike) -> Path:
    file_path = mcap_path(path)
    if not file_path.is_file():
        raise RecordingError('not_found', f'no MCAP recording at {path}')
    return file_path


def _summary(path: str | os.PathLike):
    """Return the MCAP summary section; RecordingError('no_summary') for an unfinished file."""
    with open(_open_file(path), 'rb') as f:
        try:
            summary = make_reader(f).get_summary()
        except McapError as e:
            raise RecordingError('no_summary', f'{path} is not a finished MCAP file ({e})') from e
    if summary is None or summary.statistics is None:
        raise RecordingError('no_summary',
                             f'{path} has no summary section (recording not finished)')
    return summary


def read_topics(path: str | os.PathLike) -> dict[str, RecordedTopic]:
    """Topics of a recording (a .mcap file or a bag folder), from its summary section."""
    summary = _summary(path)
    out = {}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        meta = channel.metadata
        out[channel.topic] = RecordedTopic(channel.topic, schema.name,
                                           _parse_qos(meta.get('offered_qos_profiles', '')),
                                           meta.get('topic_type_hash', ''))
    return out


_MESSAGE_HEADER = struct.Struct('<HIQQ')    # channel id, sequence, log time, publish time


def _chunk_records(chunk: Chunk) -> Iterator:
    """
    Return the whole records of a chunk, up to the first one cut short or malformed.

    Return the whole Schema and Channel records (mcap's) and Messages (channel id, sequence, log,
    publish, data) of a chunk, stopping at the first record cut short or malformed.
    """
    data = memoryview(_chunk_bytes(chunk))
    pos = 0
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, pos)
        body = pos + 9
        if length > len(data) - body:
            return
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEADER.size:
                return
            channel, sequence, log_ns, publish_ns = _MESSAGE_HEADER.unpack_from(data, body)
            payload = bytes(data[body + _MESSAGE_HEADER.size:body + length])
            yield channel, sequence, log_ns, publish_ns, payload
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            stream = ReadDataStream(BytesIO(bytes(data[body:body + length])))
            yield (Schema if opcode == Opcode.SCHEMA else Channel).read(stream)
        pos = body + length


def _chunk_bytes(chunk: Chunk) -> bytes:
    """Return the uncompressed records of a chunk (its CRC checked when stored)."""
    stream, length = get_chunk_data_stream(chunk, validate_crc=True)
    return stream.read(length)


def _complete_records(path: Path) -> Iterator:
    """
    Return the topics and whole messages of a possibly unfinished or damaged MCAP file.

    Return the topics (RecordedTopic, as their channels appear) and whole messages (topic, log,
    publish, data, sequence) of an MCAP file that may be unfinished or damaged: records are read in
    file order up to the first one cut short; a chunk that cannot be decoded is skipped, one with a
    malformed record inside keeps the records before it.
    """
    schemas: dict[int, str] = {}
    channels: dict[int, str] = {}

    def inner(record) -> Iterator:
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            if record.id not in channels and record.schema_id in schemas:
                channels[record.id] = record.topic
                yield RecordedTopic(record.topic, schemas[record.schema_id],
                                    _parse_qos(record.metadata.get('offered_qos_profiles', '')),
                                    record.metadata.get('topic_type_hash', ''))
        elif isinstance(record, tuple) and record[0] in channels:
            channel, sequence, log_ns, publish_ns, data = record
            yield channels[channel], log_ns, publish_ns, data, sequence

    with open(path, 'rb') as f:
        records = StreamReader(f, emit_chunks=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (McapError, EOFError, struct.error, ValueError, UnicodeDecodeError):
                return                           # cut short: the rest never reached the disk
            if isinstance(record, Chunk):
                try:
                    items = list(_chunk_records(record))
                except Exception:   # undecodable (compression, CRC, bad record): skip it
                    items = []
                for item in items:
                    yield from inner(item)
            else:
                yield from inner(record)


def recover(path: str | os.PathLike, out: str | os.PathLike,
            compression: str = 'zstd') -> RecordingSummary:
    """
    Write a finished recording of every whole message of a possibly damaged MCAP file.

    Write a new, finished recording `out` (a .mcap file or a bag folder) holding every whole
    message of the MCAP file of `path` that may be unfinished (a recorder killed with SIGKILL
    leaves its complete chunks and no summary) or damaged. Topics whose channel stored no QoS get
    rosbag2's default (reliable, volatile, keep_last 10).
    """
    writer = RecordingWriter(out, compression=compression)
    for item in _complete_records(mcap_path(path)):
        if isinstance(item, RecordedTopic):
            writer.add_topic(item.name, item.type_name, item.qos or DEFAULT_QOS, item.type_hash)
        else:
            topic, log_ns, publish_ns, data, _ = item
            writer.write(topic, data, log_ns, publish_ns)
    return writer.finish()


def iter_messages(
        path: str | os.PathLike, topics: set[str] | None = None) -> Iterator[RecordedMessage]:
    """Messages of a recording in log-time order (optionally only `topics`)."""
    with open(_open_file(path), 'rb') as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(topics=sorted(topics) if topics
                                                             else None, log_time_order=True):
            yield RecordedMessage(channel.topic, schema.name, message.log_time,
                                  message.publish_time, bytes(message.data))


def read_messages(
        path: str | os.PathLike, topics: set[str] | None = None) -> list[RecordedMessage]:
    """All messages of a recording (optionally only `topics`), in log-time order."""
    return list(iter_messages(path, topics))


def summarize(path: str | os.PathLike) -> RecordingSummary:
    """Count per topic, time span and size of a finished recording."""
    summary = _summary(path)
    stats = summary.statistics
    counts = {ch.topic: stats.channel_message_counts.get(cid, 0) for cid,
              ch in summary.channels.items()}
    types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    return RecordingSummary(Path(path), counts, types, stats.message_start_time,
                            stats.message_end_time, mcap_path(path).stat().st_size)


# --- replay schedule ----------------------------------------------------------------------


class ReplaySchedule:
    """
    When each message of a replay is due, for a playback clock that starts at 0 ns.

    rate > 0 keeps the recorded spacing scaled by 1/rate (rate 2: twice as fast); rate 0
    makes every message due at once (the publishers' flow control paces them). With
    `loop`, the recording repeats, each pass starting one recorded span (plus one mean gap)
    after the last. A recording of one message, or of messages all logged at one time,
    repeats every ZERO_SPAN_PERIOD_NS of recorded time (its zero period made the replayer
    loop without end inside pop_due, memory growing, Ctrl-C unheard). pop_due returns at
    most one pass per call.
    """

    #: the pass of a loop over a recording without a time span, ns of recorded time
    ZERO_SPAN_PERIOD_NS = 1_000_000_000

    def __init__(self, messages: list[RecordedMessage], rate: float = 1.0, loop: bool = False):
        if not rate >= 0.0:
            raise RecordingError('bad_rate', f'rate {rate} must be >= 0')
        self.messages = sorted(messages, key=lambda m: m.log_time_ns)
        self.rate, self.loop = rate, loop
        self._t0 = self.messages[0].log_time_ns if self.messages else 0
        span = self.messages[-1].log_time_ns - self._t0 if self.messages else 0
        # one pass lasts the recorded span plus one mean gap, so a loop never doubles a message up
        gap = span // (len(self.messages) - 1) if len(self.messages) > 1 else 0
        self._period = span + gap if span + gap > 0 else self.ZERO_SPAN_PERIOD_NS
        self._index = 0
        self._pass = 0

    @property
    def done(self) -> bool:
        return not self.messages or (not self.loop and self._index >= len(self.messages))

    def due_time_ns(self) -> int | None:
        """Playback time (ns) at which the next message is due; None when done."""
        if self.done:
            return None
        if self.rate == 0.0:
            return 0
        offset = self.messages[self._index].log_time_ns - self._t0 + self._pass * self._period
        return int(round(offset / self.rate))

    def pop_due(self, now_ns: int) -> list[RecordedMessage]:
        """Messages due at playback time `now_ns`, in order; advances past them."""
        out = []
        while not self.done and self.due_time_ns() <= now_ns:
            out.append(self.messages[self._index])
            self._index += 1
            if self.loop and self._index == len(self.messages):
                self._index, self._pass = 0, self._pass + 1
                break                    # one pass per call (rate 0: one pass at a time)
        return out
