"""Test-session isolation: one private ROS_DOMAIN_ID per pytest run (held by a lock file
until the run ends) and localhost-only discovery, set before any rclpy.init, so parallel
runs on one machine never see each other. Child processes inherit it."""
import sys
from pathlib import Path

import pytest
from snake_msgs_bridge.testing.isolation import isolate_environment, lease_domain

_LEASE = lease_domain()
isolate_environment(_LEASE.domain_id)


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    return _LEASE.domain_id


def pytest_report_header(config):
    return f'ROS_DOMAIN_ID={_LEASE.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST'


def pytest_unconfigure(config):
    _LEASE.release()


@pytest.fixture(autouse=True)
def recordings_are_readable(request):
    """After each test, every .mcap it left in its tmp_path must be a finished recording
    that rosbags and mcap + mcap_ros2 read alike (test/recording_readers.py), unless the
    test is marked `partial_recordings` (it makes unfinished files on purpose)."""
    yield
    tmp = request.node.funcargs.get('tmp_path')
    if tmp is None or request.node.get_closest_marker('partial_recordings'):
        return
    files = sorted(Path(tmp).rglob('*.mcap'))
    if not files:
        return
    test_dir = str(Path(__file__).resolve().parent / 'test')
    if test_dir not in sys.path:
        sys.path.insert(0, test_dir)
    from recording_readers import check_recording
    for file in files:
        bag = file.parent if (file.parent / 'metadata.yaml').is_file() else file
        check_recording(bag)
