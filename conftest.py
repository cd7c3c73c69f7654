"""Test-session isolation: one private ROS_DOMAIN_ID per pytest run (held by a lock file
until the run ends) and localhost-only discovery, set before any rclpy.init, so parallel
runs on one machine never see each other. Child processes inherit it."""
import pytest
from snake_msgs_bridge.isolation import isolate_environment, lease_domain

_LEASE = lease_domain()
isolate_environment(_LEASE.domain_id)


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    return _LEASE.domain_id


def pytest_report_header(config):
    return f'ROS_DOMAIN_ID={_LEASE.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST'


def pytest_unconfigure(config):
    _LEASE.release()
