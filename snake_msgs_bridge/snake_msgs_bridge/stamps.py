"""builtin_interfaces/Time <-> integer nanoseconds."""
from __future__ import annotations

from builtin_interfaces.msg import Time

NS_PER_S = 1_000_000_000


def time_to_ns(stamp: Time) -> int:
    """Nanoseconds since the clock's epoch of a Time message."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    """Time message for integer nanoseconds (non-negative)."""
    ns = int(ns)
    if ns < 0:
        raise ValueError(f'a ROS time cannot be negative ({ns} ns)')
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)
