"""
ik_node: geometric IK on standard topics.

/snake/ik/request (geometry_msgs/PointStamped, base_link) -> /snake/ik/solution
(sensor_msgs/JointState, named joints, the request's stamp) and exactly one
/snake/ik/status (diagnostic_msgs/DiagnosticArray, the request's stamp) per request:
OK with error_m, solve_time_us, branch, elbows, h, insertion, method; or ERROR with reason,
a sentence, and for unreachable targets distance_to_workspace_m and nearest_point.

The seed is the latest valid /joint_states when one has arrived (continuity for a live
robot; read on demand at each request, snake_msgs_bridge.on_demand, so an idle node does
no work per state), else the `seed` parameter (or, with `seed_from_last_solution`, the
previous answer).
Requests are answered in arrival order, bad input never stopping the node, through a
snake_msgs_bridge.backlog.RequestBacklog (its docstring states the guarantees): beyond
`queue_depth` waiting requests (default 1000) the oldest gets an ERROR status with reason
'shed', so under a flood nothing is lost silently.
"""
from __future__ import annotations

import array
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from snake_description.model_file import declare_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.backlog import declare_queue_depth, RequestBacklog
from snake_msgs_bridge.diagnostics import bad_stamp_status, ERROR, make_status, OK
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import check_frame
from snake_msgs_bridge.node_inputs import positions_or_log
from snake_msgs_bridge.on_demand import OnDemandSubscription
from snake_msgs_bridge.parameters import NodeParameters
from snake_msgs_bridge.spin import spin_node
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.topics import deeper

from .geometric import chain_of, default_weights, solve, UnreachableError

INSERTION_MODES = ('free', 'held')
#: Keys of an OK status, in order (the values are rewritten per answer).
OK_KEYS = ('reason', 'error_m', 'solve_time_us', 'branch', 'elbows', 'h', 'insertion', 'method')
#: Failure keys of a shed request's status (not solved: no time spent, no distance known).
SHED_VALUES = {'solve_time_us': 0.0, 'distance_to_workspace_m': float('nan')}


# /joint_states (the seed) are read at a request at most this often (ns): at 100 Hz a state
# is 10 ms apart, so a seed is never more than one state behind
SEED_POLL_NS = 5_000_000


class IkNode(Node):

    def __init__(self, **kwargs):
        super().__init__('ik_node', **kwargs)
        params = NodeParameters(self)
        self.model = declare_model(params)
        m = self.model
        self._settings = {}

        def setting(name):
            def apply(value):
                self._settings[name] = value
                self._weights = tuple(float(v) for v in self._settings['weights'])
                self._seed_param = np.asarray(self._settings['seed'], dtype=float)

            return apply

        declare = params.declare
        s = self._settings
        s['insertion_mode'] = declare(
            'insertion_mode',
            'free',
            "'free': the insertion joint is a free variable inside its range "
            "(the seed's value is kept when it works); 'held': it is held at insertion_value",
            choices=INSERTION_MODES,
            apply=setting('insertion_mode'),
        )
        s['insertion_value'] = declare(
            'insertion_value',
            float(m.lower[0]),
            'Insertion (m) used when insertion_mode is held',
            lo=float(m.lower[0]),
            hi=float(m.upper[0]),
            apply=setting('insertion_value'),
        )
        s['weights'] = declare(
            'weights',
            [float(v) for v in default_weights(m)],
            'Joint-distance weights (ordered as the '
            'joints; default 1/v_max^2, so the distance to the seed is squared seconds at full '
            'speed)',
            size=m.n_joints,
            lo=0.0,
            hi=1e12,
            apply=setting('weights'),
        )
        s['seed'] = declare(
            'seed',
            [0.0] * m.n_joints,
            'Seed configuration (ordered as the joints; m, rad) used until '
            '/joint_states arrives',
            size=m.n_joints,
            apply=setting('seed'),
        )
        s['seed_from_last_solution'] = declare(
            'seed_from_last_solution',
            False,
            'Without /joint_states, seed each request with the previous '
            'answer instead of `seed`',
            apply=setting('seed_from_last_solution'),
        )
        s['tolerance_m'] = declare(
            'tolerance_m',
            1e-9,
            'Largest accepted position error of an answer (m); above it the request '
            'fails (0: only exact answers)',
            lo=0.0,
            hi=1e-2,
            apply=setting('tolerance_m'),
        )
        s['dls_fallback'] = declare(
            'dls_fallback',
            True,
            'Try damped-least-squares refinement where no geometric family member ' 'is in limits',
            apply=setting('dls_fallback'),
        )
        depth = declare_queue_depth(params)
        self._weights = tuple(float(v) for v in s['weights'])
        self._seed_param = np.asarray(s['seed'], dtype=float)
        chain_of(self.model)   # the chain's constants, once, before the first request

        self._joint_seed: np.ndarray | None = None
        self._last_solution: np.ndarray | None = None
        self._solution_pub = self.create_publisher(
            topics.IK_SOLUTION.msg_class, topics.IK_SOLUTION.name, deeper(topics.IK_SOLUTION.qos,
                                                                          depth))
        self._status_pub = self.create_publisher(
            topics.IK_STATUS.msg_class, topics.IK_STATUS.name, deeper(topics.IK_STATUS.qos, depth))
        # answers are built in place in two reused messages (publish serialises them at once);
        # every value written into them has its field's type, so the per-field checks are off
        self._solution = JointState(name=list(self.model.joint_names), check_fields=False)
        self._ok_values = [KeyValue(key=k, check_fields=False) for k in OK_KEYS]
        self._ok_values[0].value = 'ok'
        self._ok_status = DiagnosticStatus(level=bytes([OK]), name=self.get_name(),
                                           hardware_id='snake',
                                           values=self._ok_values, check_fields=False)
        self._ok_array = DiagnosticArray(status=[self._ok_status])
        self._ok_array.header.frame_id = topics.BASE_FRAME
        self._requests = RequestBacklog(self, topics.IK_REQUEST, self._answer, self._status_pub,
                                        depth,
                                        shed_values=lambda _msg: SHED_VALUES,
                                        frame_id=topics.BASE_FRAME)
        # the seed is read on demand (at a request), not built as a message 100 times a second
        self._joint_states = OnDemandSubscription(self, topics.JOINT_STATES)
        self._polled_ns = -SEED_POLL_NS

    # ---------------------------------------------------------------- callbacks
    def _take_joint_states(self) -> None:
        """
        Make the newest valid /joint_states waiting the seed.

        Invalid ones are warned about and skipped, newest first. Read at most every
        SEED_POLL_NS, so that a flood of requests does not pay for it per request.
        """
        now = time.monotonic_ns()
        if now - self._polled_ns < SEED_POLL_NS:
            return
        self._polled_ns = now
        for raw, _ in reversed(self._joint_states.poll()):
            q = positions_or_log(deserialize_message(raw, JointState), self.model.joint_names,
                                 self.get_logger(), 'ignored /joint_states as seed', warn=True)
            if q is not None:
                self._joint_seed = q
                return

    def _seed(self) -> np.ndarray:
        self._take_joint_states()
        if self._joint_seed is not None:
            return self._joint_seed
        if self._settings['seed_from_last_solution'] and self._last_solution is not None:
            return self._last_solution
        return self._seed_param

    def _answer(self, msg) -> None:
        if (bad := bad_stamp_status(self.get_name(), msg.header.stamp)) is not None:
            self._status_pub.publish(bad)   # not a ROS time: answered with the stamp as sent
            return
        t0 = time.perf_counter_ns()
        s = self._settings
        try:
            check_frame(msg.header.frame_id, topics.BASE_FRAME)
            p = msg.point
            insertion = float(s['insertion_value']) if s['insertion_mode'] == 'held' else None
            sol = solve(self.model, (p.x, p.y, p.z), seed=self._seed(), weights=self._weights,
                        insertion=insertion, refine=bool(s['dls_fallback']))
        except MessageError as e:
            self._fail(time_to_ns(msg.header.stamp), t0, e.reason, str(e))
            return
        except UnreachableError as e:
            values = {'distance_to_workspace_m': e.distance_to_workspace_m}
            if e.nearest_point is not None:
                values['nearest_point'] = [float(v) for v in e.nearest_point]
            self._fail(time_to_ns(msg.header.stamp), t0, e.reason, str(e), values)
            return
        except ValueError as e:   # a bad parameter combination or a malformed seed
            self._fail(time_to_ns(msg.header.stamp), t0, 'bad_request', str(e))
            return
        elapsed_us = (time.perf_counter_ns() - t0) / 1e3
        if not sol.error_m <= s['tolerance_m']:
            self._fail(time_to_ns(msg.header.stamp), t0, 'tolerance',
                       f'best answer misses the target by '
                       f'{sol.error_m:.3g} m (tolerance {s["tolerance_m"]:.3g} m)',
                       {'error_m': sol.error_m})
            return
        self._last_solution = sol.q
        sec, nanosec = msg.header.stamp.sec, msg.header.stamp.nanosec
        js = self._solution
        js.header.stamp.sec, js.header.stamp.nanosec = sec, nanosec
        js.position = array.array('d', sol.q.tobytes())
        self._solution_pub.publish(js)
        # the OK status: the same keys and texts as snake_msgs_bridge.diagnostics.make_status
        e1, e2 = sol.elbows
        kv = self._ok_values
        kv[1].value = repr(sol.error_m)
        kv[2].value = repr(round(elapsed_us, 3))
        kv[3].value = str(sol.branch)
        kv[4].value = f'{e1},{e2}'
        kv[5].value = repr(sol.h)
        kv[6].value = repr(sol.insertion)
        kv[7].value = sol.method
        self._ok_status.message = (f'solved ({sol.method}, branch {sol.branch:+d}, elbows '
                                   f'{e1:+d}/{e2:+d}, '
                                   f'error {sol.error_m:.2e} m)')
        arr = self._ok_array
        arr.header.stamp.sec, arr.header.stamp.nanosec = sec, nanosec
        self._status_pub.publish(arr)

    def _fail(self, stamp: int, t0: int, reason: str, message: str,
              values: dict | None = None) -> None:
        elapsed_us = (time.perf_counter_ns() - t0) / 1e3
        kv = {'solve_time_us': round(elapsed_us, 3), **(values or {})}
        kv.setdefault('distance_to_workspace_m', float('nan'))
        self._status_pub.publish(make_status(self.get_name(), stamp, ERROR, message, reason, kv,
                                             frame_id=topics.BASE_FRAME))
        self.get_logger().warning(
            f'IK request failed ({reason}): {message}',
            throttle_duration_sec=1.0)


def main(args=None) -> None:
    # spin_node freezes the start-up's objects out of the garbage collector: with them in, a
    # full collection took 54-180 ms here on the loaded 2-core machine, delaying every
    # request arriving meanwhile at 1000/s
    spin_node(IkNode, args, logger_name='ik_node')


if __name__ == '__main__':
    main()
