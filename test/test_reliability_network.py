"""Network hygiene: the suite runs on its own ROS_DOMAIN_ID with localhost-only discovery,
node processes inherit both, and nothing crosses between domains in either direction.

A second domain is leased for the test; a listener on it (its own rclpy Context with that
domain id) must see none of our traffic while our probe sees all of it, and a node started
on the other domain stays invisible to our probe while that domain's listener sees it.
"""
import os
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from snake_description import default_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.testing.isolation import NodeProcess, isolate_environment, lease_domain
from snake_msgs_bridge.testing.probe import Probe

pytestmark = pytest.mark.system
NAMES = default_model().joint_names


class Listener:
    """A subscriber of /robot_description and /snake/tip on an explicit domain id."""

    def __init__(self, domain_id: int):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node('domain_listener', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.got = []
        for t in (topics.ROBOT_DESCRIPTION, topics.TIP):
            self.node.create_subscription(t.msg_class, t.name, self.got.append, t.qos)

    def spin_once(self) -> None:
        self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def other_domain(ros_domain_id):
    lease = lease_domain()
    assert lease.domain_id != ros_domain_id
    listener = Listener(lease.domain_id)
    yield lease.domain_id, listener
    listener.close()
    lease.release()


def test_the_session_is_isolated_and_node_processes_inherit_it(start_node, ros_domain_id):
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in os.environ and 'ROS_LOCALHOST_ONLY' not in os.environ
    proc = start_node('snake_description', 'description_node')
    with Probe('hygiene_probe') as probe:    # up (so that its SIGINT at teardown is a clean shutdown)
        urdfs = probe.subscribe(topics.ROBOT_DESCRIPTION)
        assert probe.spin_until(lambda: urdfs, timeout=20.0), proc.output()
    env = dict(kv.split('=', 1) for kv in Path(f'/proc/{proc.pid}/environ').read_text().split('\0') if '=' in kv)
    assert env['ROS_DOMAIN_ID'] == str(ros_domain_id)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_our_traffic_never_reaches_another_domain(start_node, other_domain):
    _, listener = other_domain
    proc = start_node('snake_description', 'description_node')
    with Probe('hygiene_probe') as probe:
        urdfs, tips = probe.subscribe(topics.ROBOT_DESCRIPTION), probe.subscribe(topics.TIP)
        assert probe.spin_until(lambda: urdfs, timeout=20.0), proc.output()
        assert probe.wait_for_subscribers(topics.JOINT_STATES, timeout=10.0)
        assert probe.wait_for_publishers(topics.TIP, timeout=10.0)
        for k in range(5):
            probe.publish(topics.JOINT_STATES, arrays_to_joint_state(NAMES, np.zeros(6), stamp_ns=k + 1))

        def ours_done():
            listener.spin_once()
            return len(tips) == 5
        assert probe.spin_until(ours_done, timeout=20.0), 'the control traffic on our domain must arrive'
        # as long again for anything that might leak, spinning both sides
        probe.spin_until(lambda: (listener.spin_once(), bool(listener.got))[1], timeout=3.0)
        assert listener.got == [], 'a listener on another domain received our traffic'
        assert 'description_node' not in listener.node.get_node_names()
        assert 'description_node' in probe.node.get_node_names()


def test_a_node_on_another_domain_stays_invisible_to_us(tmp_path, other_domain):
    domain, listener = other_domain
    env = isolate_environment(domain, dict(os.environ))
    proc = NodeProcess('snake_description', 'description_node', tmp_path / 'foreign.log',
                       remaps={'__node': 'foreign_description'}, env=env)
    try:
        with Probe('hygiene_probe') as probe:
            urdfs = probe.subscribe(topics.ROBOT_DESCRIPTION)

            def foreign_seen():
                listener.spin_once()
                return bool(listener.got) and 'foreign_description' in listener.node.get_node_names()
            assert probe.spin_until(foreign_seen, timeout=20.0), proc.output()
            probe.spin_until(lambda: bool(urdfs), timeout=3.0)
            assert urdfs == [], 'our probe received traffic of a node on another domain'
            assert 'foreign_description' not in probe.node.get_node_names()
    finally:
        assert proc.stop() == 0, proc.output()
