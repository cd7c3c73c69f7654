"""
Fuzzing the bridge conversions and description_node with hostile messages (hypothesis).

A conversion either returns finite arrays of the promised shapes or raises MessageError
(with a reason); nothing else ever escapes. description_node receives >= 500 fuzzed
/joint_states in bursts; after each burst it has published exactly one tip per valid
message (in order, with its stamp) and answers the next good message correctly.
"""
import math
import os

from fuzz_messages import (canonical, joint_states, joint_trajectories, marker_arrays, NodeHarness,
                           point_stampeds, pose_arrays)
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from snake_description import default_model, frame_poses
from snake_description.description_node import DescriptionNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import check_frame, point_to_array, pose_to_matrix
from snake_msgs_bridge.joint_state import arrays_to_joint_state, joint_state_to_arrays
from snake_msgs_bridge.markers import marker_array_to_specs
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.trajectory import joint_trajectory_to_arrays

MODEL = default_model()
NAMES = MODEL.joint_names
FUZZ = settings(max_examples=150, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def finite_joint_state(msg) -> bool:
    """Our own oracle: a JointState the description must accept."""
    if sorted(msg.name) != sorted(NAMES) or len(set(msg.name)) != len(msg.name):
        return False
    n = len(NAMES)
    if len(msg.position) != n or not all(math.isfinite(v) for v in msg.position):
        return False
    return all(len(f) == 0 or (len(f) == n and all(math.isfinite(v) for v in f))
               for f in (msg.velocity, msg.effort))


@FUZZ
@given(joint_states(NAMES))
def test_joint_state_conversion_returns_finite_arrays_or_a_message_error(msg):
    try:
        arrays = joint_state_to_arrays(msg, NAMES, require=('position',))
    except MessageError as e:
        assert e.reason and str(e)
        assert not finite_joint_state(msg)
        return
    assert finite_joint_state(msg)
    assert arrays.position.shape == (len(NAMES),) and np.all(np.isfinite(arrays.position))
    for k, name in enumerate(NAMES):
        assert arrays.position[k] == msg.position[list(msg.name).index(name)]


@FUZZ
@given(joint_trajectories(NAMES))
def test_trajectory_conversion_returns_finite_arrays_or_a_message_error(msg):
    try:
        arrays = joint_trajectory_to_arrays(msg, NAMES,
                                            require=('positions', 'velocities', 'accelerations'))
    except MessageError as e:
        assert e.reason and str(e)
        return
    count = len(msg.points)
    assert count > 0 and np.all(np.diff(arrays.times) > 0) and arrays.times[0] >= 0
    for values in (arrays.positions, arrays.velocities, arrays.accelerations):
        assert values.shape == (count, len(NAMES)) and np.all(np.isfinite(values))


@FUZZ
@given(marker_arrays())
def test_marker_conversion_splits_into_valid_specs_and_rejections_with_reasons(msg):
    specs, rejected = marker_array_to_specs(msg, topics.BASE_FRAME)
    assert len(specs) + len(rejected) == len(msg.markers)
    for r in rejected:
        assert isinstance(r.error, MessageError) and r.error.reason
    for spec in specs:
        if spec.action != 'add':
            continue
        assert np.all(np.isfinite(spec.pose)) and np.allclose(
            spec.pose[:3, :3] @ spec.pose[:3, :3].T, np.eye(3))
        assert np.all(np.isfinite(spec.scale)) and np.all(spec.scale > 0)
        assert np.all(np.isfinite(spec.points))


@FUZZ
@given(st.one_of(point_stampeds(), pose_arrays()))
def test_point_and_pose_conversions_return_finite_values_or_a_message_error(msg):
    items = [msg.point] if hasattr(msg, 'point') else list(msg.poses)
    try:
        check_frame(msg.header.frame_id, topics.BASE_FRAME)
        values = [point_to_array(p) if hasattr(msg, 'point') else pose_to_matrix(p) for p in items]
    except MessageError as e:
        assert e.reason and str(e)
        return
    assert msg.header.frame_id == topics.BASE_FRAME
    assert all(np.all(np.isfinite(v)) for v in values)


# ----------------------------------------------------------------- description_node

BURST = 10          # /joint_states history depth: a burst never exceeds what the reader keeps
FULL_COUNTS = os.environ.get('SNAKE_FULL_COUNTS') == '1'   # ./snake bench full_counts
BURSTS = 200 if FULL_COUNTS else 50   # 2000 or 500 fuzzed messages


@pytest.fixture(scope='module')
def description():
    harness = NodeHarness(DescriptionNode, 'fuzz_description_probe')
    harness.tips = harness.probe.subscribe(topics.TIP)
    assert harness.probe.wait_for_subscribers(topics.JOINT_STATES)
    assert harness.probe.wait_for_publishers(topics.TIP)
    yield harness
    harness.close()


def test_description_node_survives_fuzzed_joint_states(description):
    h, sent = description, []
    good_q = np.array([0.001, 0.4, -0.3, 0.5, 0.2, -0.6])
    expected_tip = frame_poses(MODEL, good_q)[-1, :3, 3]

    @settings(max_examples=BURSTS, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(st.lists(joint_states(NAMES), min_size=BURST, max_size=BURST))
    def burst(messages):
        start = len(h.tips)
        valid = [m for m in messages if finite_joint_state(m) and canonical(m.header.stamp)]
        assert h.send_all(topics.JOINT_STATES, messages)
        sent.extend(messages)
        good_stamp = 10 ** 9 + len(sent)
        assert h.send_all(topics.JOINT_STATES,
                          [arrays_to_joint_state(NAMES, good_q, stamp_ns=good_stamp)])
        assert h.probe.spin_until(lambda: len(h.tips) >= start + len(valid) + 1, 10.0)
        got = h.tips[start:]
        assert len(got) == len(valid) + 1, 'a rejected message produced a tip, or a valid one none'
        assert [time_to_ns(t.header.stamp) for t in got[:-1]] == [time_to_ns(m.header.stamp)
                                                                  for m in valid]
        for tip, m in zip(got[:-1], valid):
            q = joint_state_to_arrays(m, NAMES).position
            np.testing.assert_allclose([tip.point.x, tip.point.y, tip.point.z],
                                       frame_poses(MODEL, q)[-1, :3, 3], rtol=1e-12, atol=1e-12)
        last = got[-1]
        assert time_to_ns(last.header.stamp) == good_stamp
        np.testing.assert_allclose([last.point.x, last.point.y, last.point.z], expected_tip,
                                   atol=1e-12)

    burst()
    assert len(sent) >= BURST * BURSTS
    assert h.received[topics.JOINT_STATES.name] == len(sent) + BURSTS
    assert sum(not finite_joint_state(m) for m in sent) > len(sent) // 4, (
        'the fuzz must be mostly hostile')
