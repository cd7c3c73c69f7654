"""
Open a recording with readers the project did not write, and check they agree.

check_recording(path) reads a .mcap file or a rosbag2 bag folder with
  * rosbags (AnyReader, every message deserialised with the ROS 2 Jazzy typestore), and
  * mcap (records walked with CRCs checked) + mcap_ros2 (every message decoded),
and checks: the file is finished (summary, statistics, footer); per topic, the summary's
counts, the messages each reader could decode and (for a bag folder) metadata.yaml's counts
are all equal; every message record is whole. Returns the counts per topic.

The root conftest runs it on every .mcap a test leaves in its tmp_path (tests that make
unfinished files on purpose are marked `partial_recordings`).
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Footer, Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
import yaml

JAZZY = get_typestore(Stores.ROS2_JAZZY)


class UnreadableRecording(AssertionError):
    """A recording that a reader refuses, or whose readers disagree."""


def _file_of(path: Path) -> Path:
    return path if path.suffix == '.mcap' else path / f'{path.name}_0.mcap'


def read_with_rosbags(path: Path) -> dict[str, list]:
    """Return topic -> messages deserialised by rosbags (Jazzy typestore)."""
    out: dict[str, list] = {}
    with AnyReader([Path(path)], default_typestore=JAZZY) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append(msg)
    return out


def read_with_mcap(path: Path) -> dict[str, list]:
    """Return topic -> messages decoded by mcap_ros2 (indexed reader, as Foxglove reads)."""
    out: dict[str, list] = {}
    with open(_file_of(Path(path)), 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append(msg)
    return out


def _stream_counts(file: Path) -> Counter:
    """Messages per channel id, walking every record in file order with CRCs checked."""
    counts: Counter = Counter()
    footer = False
    with open(file, 'rb') as f:
        for record in StreamReader(f, validate_crcs=True).records:
            if isinstance(record, Message):
                counts[record.channel_id] += 1
            footer = footer or isinstance(record, Footer)
    if not footer:
        raise UnreadableRecording(f'{file}: no footer (unfinished)')
    return counts


def check_recording(path: str | Path) -> dict[str, int]:
    """
    Count per topic of a finished recording that every reader reads alike.

    Raises UnreadableRecording (an AssertionError) saying what differs otherwise.
    """
    path = Path(path)
    file = _file_of(path)
    with open(file, 'rb') as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        raise UnreadableRecording(f'{file}: no summary section (unfinished)')
    listed = {ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
              for cid, ch in summary.channels.items()}
    streamed = _stream_counts(file)
    walked = {ch.topic: streamed.get(cid, 0) for cid, ch in summary.channels.items()}
    try:
        by_rosbags = {t: len(m) for t, m in read_with_rosbags(path).items()}
        by_mcap = {t: len(m) for t, m in read_with_mcap(path).items()}
    except Exception as e:   # any reader error is the finding
        raise UnreadableRecording(f'{path}: {type(e).__name__}: {e}') from e
    nonzero = {t: n for t, n in listed.items() if n}
    readers = (('records walked', walked), ('rosbags', by_rosbags), ('mcap_ros2', by_mcap))
    for name, counts in readers:
        got = {t: n for t, n in counts.items() if n}
        if got != nonzero:
            raise UnreadableRecording(f'{path}: summary lists {nonzero}, {name} read {got}')
    if summary.statistics.message_count != sum(listed.values()):
        raise UnreadableRecording(f'{path}: statistics total {summary.statistics.message_count} '
                                  f'!= {sum(listed.values())}')
    if file != path:
        info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        meta = {t['topic_metadata']['name']: t['message_count']
                for t in info['topics_with_message_count']}
        if meta != listed or info['message_count'] != sum(listed.values()):
            raise UnreadableRecording(f'{path}: metadata.yaml counts {meta} != summary {listed}')
    return listed
