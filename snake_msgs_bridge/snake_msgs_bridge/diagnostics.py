"""
Query statuses as diagnostic_msgs/DiagnosticArray: one status per query, stamped like it.

level OK or ERROR, `message` a sentence, `values` key/value strings. Every status carries
the key 'reason' ('ok' on success, else a machine-readable code such as 'non_finite').
"""
from __future__ import annotations

from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from .stamps import NS_PER_S, ns_to_time

# Levels as ints (the message field itself is a single byte).
OK = DiagnosticStatus.OK[0]
WARN = DiagnosticStatus.WARN[0]
ERROR = DiagnosticStatus.ERROR[0]


def _text(value) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return ','.join(_text(v) for v in value)
    return str(value)


def make_status(node_name: str, stamp_ns: int, level: int, message: str, reason: str = 'ok',
                values: Mapping[str, object] | None = None, frame_id: str = '') -> DiagnosticArray:
    """Return a DiagnosticArray holding one status for the query stamped `stamp_ns`."""
    status = DiagnosticStatus(level=bytes([level]), name=node_name, message=message,
                              hardware_id='snake')
    kv = {'reason': reason, **(values or {})}
    status.values = [KeyValue(key=str(k), value=_text(v)) for k, v in kv.items()]
    array = DiagnosticArray(status=[status])
    array.header.stamp = ns_to_time(stamp_ns)
    array.header.frame_id = frame_id
    return array


def status_values(array: DiagnosticArray) -> dict[str, str]:
    """Return the key/value pairs of the first status of an array, as a dict."""
    return {kv.key: kv.value for kv in array.status[0].values}


def status_level(array: DiagnosticArray) -> int:
    """Return the level of the first status (OK, WARN or ERROR) as an int."""
    level = array.status[0].level
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def bad_stamp_status(node_name: str, stamp, what: str = 'header.stamp') -> DiagnosticArray | None:
    """
    Return an ERROR status (reason 'bad_stamp') if `stamp` is not a ROS time, else None.

    A builtin_interfaces/Time with negative seconds or nanoseconds ≥ 1 s cannot be turned
    into integer nanoseconds; the status carries the stamp exactly as sent so that the
    client can still match it to its query. `what` names the stamp in the message.
    """
    if stamp.sec >= 0 and stamp.nanosec < NS_PER_S:
        return None
    array = make_status(node_name, 0, ERROR, f'{what} ({stamp.sec} s, {stamp.nanosec} ns) is not '
                                             'a ROS time',
                        'bad_stamp')
    array.header.stamp = stamp
    return array
