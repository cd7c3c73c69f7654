"""
The stack's Fast DDS profile, used by default: shorter reliability timing for lossy links.

`use_shipped_profile()` points FASTRTPS_DEFAULT_PROFILES_FILE (read by Fast DDS 2, ROS 2
Jazzy) and FASTDDS_DEFAULT_PROFILES_FILE (Fast DDS 3) at the installed
share/snake_msgs_bridge/config/fastdds_profile.xml, unless the user has set either one (even
to an empty value: then the user's choice, or Fast DDS's built-in defaults, stand). Fast DDS
reads the file once per process, when the first participant is made, so this must run
before the first rclpy.init of a process; spin_node (every node's main) and
isolation.isolate_environment (tests, demo, benchmarks) call it. Other RMW implementations
ignore both variables. No rclpy here.
"""

from __future__ import annotations

import os
from pathlib import Path

PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
PROFILE_NAME = 'fastdds_profile.xml'


def shipped_profile() -> Path | None:
    """
    Return the installed profile file, or None.

    Return the installed profile file, or None when snake_msgs_bridge's share folder is not in
    AMENT_PREFIX_PATH (the package is not installed).
    """
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError

    try:
        path = Path(get_package_share_directory('snake_msgs_bridge')) / 'config' / PROFILE_NAME
    except PackageNotFoundError:
        return None
    return path if path.is_file() else None


def use_shipped_profile(env: dict | None = None) -> str | None:
    """
    Point both profile variables at the shipped profile when neither is set.

    Set both profile variables in `env` (default os.environ) to the shipped profile when neither is
    set. Returns the path set, or None if the user's setting stands (or the package is not
    installed).
    """
    env = os.environ if env is None else env
    if any(var in env for var in PROFILE_VARS):
        return None
    path = shipped_profile()
    if path is None:
        return None
    for var in PROFILE_VARS:
        env[var] = str(path)
    return str(path)
