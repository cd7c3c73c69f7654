"""spin.executor_for: the EventsExecutor only for nodes it runs as the SingleThreadedExecutor."""
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from snake_msgs_bridge import topics
from snake_msgs_bridge.on_demand import OnDemandSubscription
from snake_msgs_bridge.spin import events_executor_can_run, executor_for


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def test_plain_node_gets_the_events_executor_and_it_runs_callbacks(context):
    node = Node('plain_node', context=context)
    got = []
    node.create_subscription(JointState, topics.JOINT_STATES.name, got.append,
                             topics.JOINT_STATES.qos, raw=True)
    ticks = []
    node.create_timer(0.01, lambda: ticks.append(1))
    assert events_executor_can_run(node)
    assert isinstance(executor_for(node, context=context), SingleThreadedExecutor)
    executor = executor_for(node, events=True, context=context)
    assert not isinstance(executor, SingleThreadedExecutor)
    executor.add_node(node)
    pub = node.create_publisher(JointState, topics.JOINT_STATES.name, topics.JOINT_STATES.qos)
    pub.publish(JointState(name=['a'], position=[1.0]))
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not (got and len(ticks) > 3):
        executor.spin_once(timeout_sec=0.05)
    assert got and isinstance(got[0], bytes) and len(ticks) > 3
    executor.shutdown()
    node.destroy_node()


def test_on_demand_or_guard_condition_keeps_the_single_threaded_executor(context):
    node = Node('on_demand_node', context=context)
    OnDemandSubscription(node, topics.JOINT_STATES)
    assert not events_executor_can_run(node)
    assert isinstance(executor_for(node, events=True, context=context), SingleThreadedExecutor)
    node.destroy_node()
    node = Node('guard_node', context=context)
    node.create_guard_condition(lambda: None)
    assert not events_executor_can_run(node)
    assert isinstance(executor_for(node, events=True, context=context), SingleThreadedExecutor)
    node.destroy_node()
