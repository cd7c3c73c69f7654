"""
Every committed recording opens with readers the project did not write.

Every committed recording (test/data, any .mcap under it) opens with readers the project did not
write — rosbags (AnyReader + deserialize, Jazzy typestore) and mcap + mcap_ros2 — and the counts
agree with the summary (and metadata.yaml for a bag folder). Recordings the tests make are checked
the same way by the root conftest after each test.
"""
from pathlib import Path

import pytest
from recording_readers import check_recording

DATA = Path(__file__).resolve().parent / 'data'
COMMITTED = sorted(DATA.rglob('*.mcap'))


def test_there_are_committed_recordings():
    assert len(COMMITTED) >= 3, COMMITTED


@pytest.mark.parametrize('path', COMMITTED, ids=lambda p: str(p.relative_to(DATA)))
def test_committed_recording_is_readable_by_every_reader(path):
    bag = path.parent if (path.parent / 'metadata.yaml').is_file() else path
    counts = check_recording(bag)
    assert sum(counts.values()) > 0
