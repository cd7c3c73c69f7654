"""description_node as its own process, from install/<pkg>/lib/<pkg>/, on a private domain."""
import os
from pathlib import Path

import numpy as np
import pytest
from snake_msgs_bridge import topics
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.testing.isolation import executable_path
from snake_msgs_bridge.testing.probe import Probe

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parent.parent


def test_executable_is_where_ros2_run_looks():
    path = executable_path('snake_description', 'description_node')
    assert path == ROOT / 'install' / 'snake_description' / 'lib' / 'snake_description' / 'description_node'
    assert os.access(path, os.X_OK)


def test_description_node_process_serves_and_stops_cleanly(start_node):
    proc = start_node('snake_description', 'description_node')
    with Probe('system_probe') as probe:
        urdfs = probe.subscribe(topics.ROBOT_DESCRIPTION)
        tips = probe.subscribe(topics.TIP)
        assert probe.spin_until(lambda: urdfs, timeout=20.0), proc.output()
        assert '<joint name="bend_4" type="revolute">' in urdfs[0].data
        assert probe.wait_for_subscribers(topics.JOINT_STATES, timeout=10.0)
        names = ['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'bend_4']
        probe.publish(topics.JOINT_STATES, arrays_to_joint_state(names, np.zeros(6), stamp_ns=99))
        assert probe.spin_until(lambda: tips, timeout=10.0)
        np.testing.assert_allclose([tips[0].point.x, tips[0].point.y, tips[0].point.z], [0.32, 0.0, 0.1],
                                   atol=1e-12)
    assert proc.alive()
    assert proc.stop() == 0, proc.output()
