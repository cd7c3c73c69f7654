"""
positions_or_log: /joint_states parsed, or one throttled log line with the reason.

A usable message gives positions in the caller's order whatever the message order.
"""
import math

import numpy as np
from sensor_msgs.msg import JointState
from snake_msgs_bridge.node_inputs import positions_or_log, THROTTLE_S

NAMES = ('a', 'b', 'c')


class Logger:
    """Records what an rclpy logger would print (level, text, throttle)."""

    def __init__(self):
        self.lines = []

    def error(self, text, throttle_duration_sec=None):
        self.lines.append(('error', text, throttle_duration_sec))

    def warning(self, text, throttle_duration_sec=None):
        self.lines.append(('warning', text, throttle_duration_sec))


def state(names, position, sec=0, nanosec=0):
    msg = JointState(name=list(names), position=[float(v) for v in position])
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    return msg


def test_positions_come_in_the_callers_order_whatever_the_message_order():
    log = Logger()
    q = positions_or_log(state(('c', 'a', 'b'), (3.0, 1.0, 2.0)), NAMES, log)
    assert q.tolist() == [1.0, 2.0, 3.0] and log.lines == []


def test_each_bad_message_is_one_throttled_line_naming_its_reason():
    cases = [(state(('a', 'b'), (1, 2)), 'missing_joint'),
             (state(('a', 'b', 'x'), (1, 2, 3)), 'unknown_joint'),
             (state(NAMES, (1, math.nan, 3)), 'non_finite'),
             (state(NAMES, (1, 2)), 'length_mismatch')]
    for msg, reason in cases:
        log = Logger()
        assert positions_or_log(msg, NAMES, log) is None
        assert len(log.lines) == 1
        level, text, throttle = log.lines[0]
        assert level == 'error' and text.startswith(f'rejected /joint_states ({reason}): ')
        assert throttle == THROTTLE_S


def test_a_stamp_that_is_no_ros_time_is_rejected_only_when_asked():
    msg = state(NAMES, (1, 2, 3), sec=0, nanosec=1_500_000_000)
    log = Logger()
    assert positions_or_log(msg, NAMES, log, check_stamp=True) is None
    assert log.lines[0][1].startswith('rejected /joint_states (bad_stamp): ')
    assert '1500000000 ns' in log.lines[0][1]
    assert np.array_equal(positions_or_log(msg, NAMES, Logger()), [1, 2, 3])
    negative = state(NAMES, (1, 2, 3), sec=-1)
    assert positions_or_log(negative, NAMES, Logger(), check_stamp=True) is None


def test_warn_and_what_name_the_line_for_an_optional_input():
    log = Logger()
    assert positions_or_log(state(('a',), (1,)), NAMES, log, 'ignored /joint_states as seed',
                            warn=True) is None
    assert log.lines[0][0] == 'warning'
    assert log.lines[0][1].startswith('ignored /joint_states as seed (missing_joint): ')
