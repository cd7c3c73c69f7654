"""RequestBacklog in process, with a slow answer: every request gets exactly one status, in
the order sent, across budget yields and guard-condition resumes; the oldest beyond the depth
are shed; an answer that raises still gets its status (a bad stamp, which this fake answer
does not handle, gets 'bad_stamp' with the stamp as sent)."""
import time

from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from snake_msgs_bridge import topics
from snake_msgs_bridge.backlog import RequestBacklog
from snake_msgs_bridge.diagnostics import ERROR, OK, make_status, status_level, status_values
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe

N, DEPTH, ANSWER_S, FAILING = 60, 10, 0.005, 55   # 10 answers at 5 ms: three budget yields


def request(k: int) -> PointStamped:
    msg = PointStamped()
    msg.header.frame_id = 'base_link'
    msg.header.stamp.sec, msg.header.stamp.nanosec = (-1, k) if k == 57 else (1, k)   # 57: not a ROS time
    return msg


def test_a_slow_answer_keeps_order_sheds_the_oldest_and_survives_a_defect():
    with Probe('backlog_probe') as probe:
        node = Node('backlog_node', context=probe.context)
        status_pub = node.create_publisher(topics.IK_STATUS.msg_class, topics.IK_STATUS.name, topics.IK_STATUS.qos)
        answered = []

        def answer(msg):
            k = msg.header.stamp.nanosec
            time.sleep(ANSWER_S)
            if k == FAILING:
                raise RuntimeError('deliberate defect')
            status = make_status('backlog_node', time_to_ns(msg.header.stamp), OK, 'answered')   # raises for 57
            answered.append(k)
            status_pub.publish(status)

        RequestBacklog(node, topics.IK_REQUEST, answer, status_pub, DEPTH)
        probe.add_node(node)
        statuses = probe.subscribe(topics.IK_STATUS)
        assert probe.wait_for_subscribers(topics.IK_REQUEST)
        for k in range(N):
            probe.publish(topics.IK_REQUEST, request(k))
        assert probe.spin_until(lambda: len(statuses) >= N, 20.0)
        probe.spin_for(0.2)
        assert len(statuses) == N, 'exactly one status per request'
        assert [s.header.stamp.nanosec for s in statuses] == list(range(N)), 'in the order sent'
        reasons = [status_values(s)['reason'] for s in statuses]
        assert reasons[57] == 'bad_stamp' and statuses[57].header.stamp.sec == -1
        assert reasons[FAILING] == 'internal_error' and 'deliberate defect' in statuses[FAILING].status[0].message
        shed = [k for k, r in enumerate(reasons) if r == 'shed']
        assert shed and shed == list(range(len(shed))), 'the oldest are shed'
        assert N - len(shed) <= DEPTH
        for k, s in enumerate(statuses):
            assert status_level(s) == (OK if k in answered else ERROR)
        assert answered and answered == sorted(answered) and min(answered) > max(shed)
        node.destroy_node()
