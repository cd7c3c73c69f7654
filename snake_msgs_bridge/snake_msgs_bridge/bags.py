"""
Any bag a ROS user has, read with the `rosbags` library (no rclpy, no hand-written readers).

A single `.mcap` or `.db3` file, a rosbag2 bag folder (by its `metadata.yaml`: mcap or sqlite3
storage, `relative_file_paths` in order, split files, metadata versions 4-9, zstd file or message
compression) or a ROS 1 `.bag` file.

rosbag2 messages come back as the raw CDR bytes recorded. A ROS 1 bag's messages are
converted to CDR by rosbags' own conversion (`rosbags.convert.converter`, the one
`rosbags-convert` uses), against the message definitions of this ROS install, so its types
must exist in ROS 2 under the same names (sensor_msgs/JointState -> sensor_msgs/msg/JointState).

Times are integer nanoseconds: `log_time_ns` is the bag's receive timestamp (rosbag2's
`recv_timestamp`, ROS 1's record time). rosbags exposes no separate send time, so
`publish_time_ns` equals it. Every problem is a `BagError` (a `RecordingError`, so a
ValueError) whose `reason` names it: not_found, unknown_format, no_metadata, bad_metadata,
unsupported_version, missing_file, unknown_storage, unsupported_compression, unreadable
(truncated or corrupt), unknown_type, type_mismatch (a recorded type hash that is not this
install's definition).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, replace
import importlib
import io
import os
from pathlib import Path, PurePath

from rosbags.convert.converter import generate_message_converter
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
import yaml

from .recording import message_definition, RecordedMessage, RecordedTopic, RecordingError

STORAGES = ('mcap', 'sqlite3')
METADATA_VERSIONS = range(4, 10)  # rosbag2 Foxy (4) to Jazzy/Kilted (9)
METADATA = 'metadata.yaml'


class BagError(RecordingError):
    """A bag that cannot be replayed; `reason` is a machine-readable code (see module doc)."""


@dataclass(frozen=True)
class Bag:
    """
    A bag read whole: what it is, its topics and its messages in log-time order.

    format: 'mcap', 'sqlite3' (single files), 'rosbag2/<storage>' (a bag folder) or
    'rosbag1'; version: the rosbag2 metadata version (None for single files and ROS 1);
    notes: what the reading changed, e.g. ROS 1 types rosbags migrated field by field;
    compression: '' or e.g. 'zstd/file', 'zstd/message'; files: the storage files read,
    in order.
    """

    path: Path
    format: str  # noqa: A003 (rosbag2's metadata key)
    version: int | None
    compression: str
    files: tuple[Path, ...]
    topics: dict[str, RecordedTopic]
    messages: list[RecordedMessage]
    notes: tuple[str, ...] = ()

    def describe(self) -> str:
        """One line: format, metadata version, compression, files."""
        parts = [self.format]
        if self.version is not None:
            parts.append(f'metadata version {self.version}')
        if self.compression:
            parts.append(f'{self.compression} compressed')
        parts.append(f'{len(self.files)} file{"s" if len(self.files) != 1 else ""}')
        return ', '.join(parts)


def _is_known_type(type_name: str) -> bool:
    """Whether this ROS install has a Python message class for 'pkg/msg/Type'."""
    parts = type_name.split('/')
    if len(parts) != 3:
        return False
    try:
        return hasattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except ImportError:
        return False


def _qos_dict(profiles) -> dict | None:
    """Return the first of rosbags' Qos profiles in our metadata form (None if none recorded)."""
    if not profiles:
        return None
    q = profiles[0]
    return {
        'history': q.history.name.lower(),
        'depth': int(q.depth),
        'reliability': q.reliability.name.lower(),
        'durability': q.durability.name.lower(),
    }


def _resolve(path: Path) -> tuple[str, Path]:
    """('rosbag2' | 'mcap' | 'sqlite3' | 'rosbag1', the path rosbags opens)."""
    if path.name == METADATA and path.is_file():
        path = path.parent
    if not path.exists():
        raise BagError('not_found', f'no bag at {path}')
    if path.is_dir():
        if not (path / METADATA).is_file():
            files = sorted(p.name for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
            hint = (
                f'; it holds {files}: give one file to replay it alone, or restore the metadata '
                f'(`ros2 bag reindex {path}`)'
                if files
                else ''
            )
            raise BagError(
                'no_metadata', f'{path} is a folder without {METADATA}, so not a rosbag2 bag{hint}'
            )
        return 'rosbag2', path
    kinds = {'.mcap': 'mcap', '.db3': 'sqlite3', '.bag': 'rosbag1'}
    if path.suffix not in kinds:
        raise BagError(
            'unknown_format',
            f'{path}: not a bag (.mcap, .db3, .bag file or a rosbag2 folder with {METADATA})',
        )
    return kinds[path.suffix], path


def _check_metadata(folder: Path) -> tuple[int, str, str, list[Path]]:
    """
    Return the checks rosbags makes when it opens a folder, with a reason for each failure.

    (version, storage, compression, storage files in order).
    """
    try:
        info = yaml.safe_load((folder / METADATA).read_text())['rosbag2_bagfile_information']
        version = int(info['version'])
        storage = str(info['storage_identifier'])
        names = list(info['relative_file_paths'])
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as e:
        raise BagError(
            'bad_metadata',
            f'{folder / METADATA} is not rosbag2 metadata ({type(e).__name__}: {e})',
        ) from None
    if version not in METADATA_VERSIONS:
        raise BagError(
            'unsupported_version',
            f'{folder / METADATA}: metadata version {version}; this replayer reads '
            f'versions {METADATA_VERSIONS.start}-{METADATA_VERSIONS.stop - 1}',
        )
    if storage not in STORAGES:
        raise BagError(
            'unknown_storage', f'{folder}: storage {storage!r} is not one of {list(STORAGES)}'
        )
    files = [folder / PurePath(n).name for n in names]
    if not files:
        raise BagError(
            'bad_metadata', f'{folder / METADATA} lists no files (relative_file_paths is empty)'
        )
    missing = [str(f.name) for f in files if not f.is_file()]
    if missing:
        raise BagError(
            'missing_file',
            f'{folder}: {missing} listed in {METADATA} (relative_file_paths) '
            f'{"does" if len(missing) == 1 else "do"} not exist',
        )
    fmt, mode = (
        str(info.get('compression_format') or ''),
        str(info.get('compression_mode') or '').lower(),
    )
    if mode in ('', 'none'):
        return version, storage, '', files
    if fmt != 'zstd' or mode not in ('file', 'message'):
        raise BagError(
            'unsupported_compression',
            f'{folder}: compression {fmt!r} mode {mode!r}; rosbag2 writes '
            f"'zstd' in mode 'file' or 'message'",
        )
    return version, storage, f'{fmt}/{mode}', files


def _check_types(path: Path, topics: dict[str, RecordedTopic]) -> None:
    unknown = {n: t.type_name for n, t in topics.items() if not _is_known_type(t.type_name)}
    if unknown:
        raise BagError(
            'unknown_type',
            f'{path}: message types not known to this ROS install: '
            f'{sorted(set(unknown.values()))} (on {sorted(unknown)}); install the '
            f'packages defining them or leave those topics out (--topics)',
        )


def _installed_hash(type_name: str) -> str | None:
    """RIHS01 type hash of this install's definition of a type (None if it has no .msg)."""
    try:
        return _installed_typestore([type_name]).hash_rihs01(type_name)
    except RecordingError:
        return None


def _check_hashes(path: Path, connections) -> None:
    """
    Check that every recorded type hash is this install's.

    A recorded type hash (rosbag2 `type_description_hash`, Iron and later) must be this
    install's: the same name with another definition would be read as garbage.
    """
    wrong = {}
    for c in connections:
        if c.digest.startswith('RIHS01_') and c.msgtype not in wrong:
            have = _installed_hash(c.msgtype)
            if have is not None and have != c.digest:
                wrong[c.msgtype] = (c.topic, c.digest, have)
    if wrong:
        details = '; '.join(f'{t} on {topic}: recorded {digest}, installed {have}'
                            for t, (topic, digest, have) in sorted(wrong.items()))
        raise BagError('type_mismatch', f'{path}: message definitions differ from this ROS '
                                        f'install ({details}); leave those topics out (--topics)')


def _read_rosbag2(kind: str, path: Path, wanted: set[str] | None) -> Bag:
    version, compression, files = None, '', (path,)
    fmt = kind
    if kind == 'rosbag2':
        version, storage, compression, listed = _check_metadata(path)
        fmt, files = f'rosbag2/{storage}', tuple(listed)
    try:
        with Reader(path) as reader:
            topics = {}
            for c in reader.connections:
                if c.topic not in topics:
                    type_hash = c.digest if c.digest.startswith('RIHS01_') else ''
                    qos = _qos_dict(c.ext.offered_qos_profiles)
                    topics[c.topic] = RecordedTopic(c.topic, c.msgtype, qos, type_hash)
            chosen = {n: t for n, t in topics.items() if wanted is None or n in wanted}
            _check_types(path, chosen)
            connections = [c for c in reader.connections if c.topic in chosen]
            _check_hashes(path, connections)
            messages = (
                [
                    RecordedMessage(c.topic, c.msgtype, t, t, bytes(data))
                    for c, t, data in reader.messages(connections)
                ]
                if connections
                else []
            )
    except BagError:
        raise
    except Exception as e:  # noqa: BLE001 - ReaderError, struct.error, sqlite3, zstd errors ...
        names = ', '.join(f.name for f in files)
        raise BagError(
            'unreadable',
            f'{path} cannot be read ({names}: truncated or corrupt?): {type(e).__name__}: {e}',
        ) from None
    return Bag(path, fmt, version, compression, files, topics, messages)


def _installed_typestore(type_names):
    """Return a rosbags typestore holding this ROS install's definitions of `type_names`."""
    store = get_typestore(Stores.EMPTY)
    for name in type_names:
        store.register(get_types_from_msg(message_definition(name), name))
    return store


def _read_rosbag1(path: Path, wanted: set[str] | None) -> Bag:
    with AnyReader([path]) as reader:
        topics = {}
        for c in reader.connections:
            if c.topic not in topics:
                durability = 'transient_local' if c.ext.latching else 'volatile'
                topics[c.topic] = RecordedTopic(
                    c.topic,
                    c.msgtype,
                    {
                        'history': 'keep_last',
                        'depth': 1 if c.ext.latching else 10,
                        'reliability': 'reliable',
                        'durability': durability,
                    },
                )
        chosen = {n: t for n, t in topics.items() if wanted is None or n in wanted}
        _check_types(path, chosen)
        connections = [c for c in reader.connections if c.topic in chosen]
        types = sorted({c.msgtype for c in connections})
        installed = _installed_typestore(types)
        cache: dict = {}
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):  # it prints 'Msgtype will be migrated: T'
            convert = {
                t: generate_message_converter(
                    reader.typestore, installed, t, t, cache, src_is2=False, dst_is2=True
                )
                for t in types
            }
        messages = (
            [
                RecordedMessage(c.topic, c.msgtype, t, t, bytes(convert[c.msgtype](data)))
                for c, t, data in reader.messages(connections)
            ]
            if connections
            else []
        )
    notes = tuple(f'{t}: ROS 1 and ROS 2 layouts differ; converted field by field by rosbags '
                  f'(fields missing in ROS 1 take defaults)'
                  for t in types if f'will be migrated: {t}' in printed.getvalue())
    return Bag(path, 'rosbag1', None, '', (path,), topics, messages, notes)


def read_bag(path: str | os.PathLike, topics: set[str] | None = None) -> Bag:
    """
    Read the bag at `path` (see the module doc), keeping only the messages of `topics` (None: all).

    Every listed topic stays in `Bag.topics`. Raises BagError.
    """
    kind, resolved = _resolve(Path(path))
    wanted = None if topics is None else set(topics)
    try:
        bag = (
            _read_rosbag1(resolved, wanted)
            if kind == 'rosbag1'
            else _read_rosbag2(kind, resolved, wanted)
        )
    except BagError:
        raise
    except RecordingError as e:  # message_definition: no installed .msg for a type
        raise BagError(e.reason, f'{path}: {e}') from None
    except (
        Exception
    ) as e:  # noqa: BLE001 - rosbags raises ReaderError, struct.error, sqlite3, zstd ...
        raise BagError(
            'unreadable',
            f'{path} cannot be read (truncated or corrupt?): ' f'{type(e).__name__}: {e}',
        ) from None
    messages = sorted(bag.messages, key=lambda m: m.log_time_ns)  # split files: stable merge
    return replace(bag, messages=messages)


def read_topics(path: str | os.PathLike) -> dict[str, RecordedTopic]:
    """Topics of a bag: name -> type and offered QoS."""
    return read_bag(path, set()).topics


def read_messages(
    path: str | os.PathLike, topics: set[str] | None = None
) -> list[RecordedMessage]:
    """Messages of a bag (optionally only `topics`) in log-time order."""
    return read_bag(path, topics).messages
