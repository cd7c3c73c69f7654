"""diff_messages: field paths, float tolerance, status key/values by key, ignored fields."""
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from snake_msgs_bridge.diagnostics import OK, make_status
from snake_msgs_bridge.testing.replay import stamp_of, diff_messages


def state(pos, names=('a', 'b')):
    return JointState(name=list(names), position=list(pos))


def test_equal_and_tolerance():
    assert diff_messages(state([1.0, 2.0]), state([1.0, 2.0])) == []
    assert diff_messages(state([1.0, 2.0]), state([1.0, 2.0 + 1e-13])) == ['.position[1]: 2.0 != 2.0000000000001']
    assert diff_messages(state([1.0, 2.0]), state([1.0, 2.0 + 1e-13]), atol=1e-12) == []
    assert diff_messages(state([1.0]), state([1.0, 2.0])) != []
    assert diff_messages(state([1.0, 2.0]), state([1.0, 2.0], names=('a', 'c'))) == [".name[1]: 'b' != 'c'"]
    assert diff_messages(state([math.nan]), state([math.nan])) == []
    assert diff_messages(state([math.nan]), state([0.0])) != []


def test_status_values_by_key_numbers_and_ignores():
    a = make_status('n', 5, OK, 'done in 3 ms', 'ok', {'error_m': 1e-16, 'solve_time_us': 12.5, 'branch': 1})
    b = make_status('n', 5, OK, 'done in 4 ms', 'ok', {'branch': 1, 'error_m': 1.0000001e-16, 'solve_time_us': 99.0})
    d = diff_messages(a, b)
    assert any('solve_time_us' in x for x in d) and any('.message' in x for x in d) and any('error_m' in x for x in d)
    assert diff_messages(a, b, atol=1e-20, ignore_fields=['message'], ignore_keys=['solve_time_us']) == []
    c = make_status('n', 5, OK, 'done in 3 ms', 'ok', {'error_m': 1e-16, 'solve_time_us': 12.5})
    assert any('keys' in x for x in diff_messages(a, c))
    text = DiagnosticArray(status=[DiagnosticStatus(values=[KeyValue(key='reason', value='ok')])])
    other = DiagnosticArray(status=[DiagnosticStatus(values=[KeyValue(key='reason', value='bad')])])
    assert diff_messages(text, other) == [".status[0].values[reason]: 'ok' != 'bad'"]


def test_stamp_of_header_and_marker_arrays():
    from visualization_msgs.msg import Marker, MarkerArray
    m = state([0.0])
    m.header.stamp.sec, m.header.stamp.nanosec = 2, 7
    assert stamp_of(m) == 2_000_000_007
    marker = Marker()
    marker.header.stamp.nanosec = 9
    assert stamp_of(MarkerArray(markers=[marker])) == 9 and stamp_of(MarkerArray()) is None
