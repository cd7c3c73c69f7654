"""ik_node: geometric IK on standard topics.

/snake/ik/request (geometry_msgs/PointStamped, base_link) -> /snake/ik/solution
(sensor_msgs/JointState, named joints, the request's stamp) and exactly one
/snake/ik/status (diagnostic_msgs/DiagnosticArray, the request's stamp) per request:
OK with error_m, solve_time_us, branch, elbows, h, insertion, method; or ERROR with reason,
a sentence, and for unreachable targets distance_to_workspace_m and nearest_point.

The seed is the latest /joint_states when one has arrived (continuity for a live robot),
else the `seed` parameter (or, with `seed_from_last_solution`, the previous answer).
Requests are answered in arrival order, bad input never stopping the node, through a
snake_msgs_bridge.backlog.RequestBacklog (its docstring states the guarantees): beyond
`queue_depth` waiting requests (default 1000) the oldest gets an ERROR status with reason
'shed', so under a flood nothing is lost silently.
"""
from __future__ import annotations

import array
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from snake_description import load_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.backlog import RequestBacklog, declare_queue_depth
from snake_msgs_bridge.diagnostics import ERROR, OK, bad_stamp_status, make_status
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import check_frame
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.spin import spin_node
from snake_msgs_bridge.topics import deeper

from .geometric import UnreachableError, chain_of, default_weights, solve

INSERTION_MODES = ('free', 'held')
#: Keys of an OK status, in order (the values are rewritten per answer).
OK_KEYS = ('reason', 'error_m', 'solve_time_us', 'branch', 'elbows', 'h', 'insertion', 'method')
#: Failure keys of a shed request's status (not solved: no time spent, no distance known).
SHED_VALUES = {'solve_time_us': 0.0, 'distance_to_workspace_m': float('nan')}


class IkNode(Node):

    def __init__(self, **kwargs):
        super().__init__('ik_node', **kwargs)
        self.declare_parameter('model_file', '', ParameterDescriptor(
            description='Robot YAML (empty: the built-in snake.yaml of snake_description)', read_only=True))
        self.model = load_model(self.get_parameter('model_file').value or None)
        m = self.model
        self.declare_parameter('insertion_mode', 'free', ParameterDescriptor(
            description="'free': the insertion joint is a free variable inside its range (the seed's "
                        "value is kept when it works); 'held': it is held at insertion_value"))
        self.declare_parameter('insertion_value', float(m.lower[0]), ParameterDescriptor(
            description='Insertion (m) used when insertion_mode is held',
            floating_point_range=[FloatingPointRange(from_value=float(m.lower[0]), to_value=float(m.upper[0]))]))
        self.declare_parameter('weights', [float(v) for v in default_weights(m)], ParameterDescriptor(
            description='Joint-distance weights (6, ordered as the joints; default 1/v_max^2, so the '
                        'distance to the seed is squared seconds at full speed); non-negative'))
        self.declare_parameter('seed', [0.0] * m.n_joints, ParameterDescriptor(
            description='Seed configuration (6, ordered as the joints) used until /joint_states arrives'))
        self.declare_parameter('seed_from_last_solution', False, ParameterDescriptor(
            description='Without /joint_states, seed each request with the previous answer instead of `seed`'))
        self.declare_parameter('tolerance_m', 1e-9, ParameterDescriptor(
            description='Largest accepted position error of an answer (m); above it the request fails',
            floating_point_range=[FloatingPointRange(from_value=1e-15, to_value=1e-2)]))
        self.declare_parameter('dls_fallback', True, ParameterDescriptor(
            description='Try damped-least-squares refinement where no geometric family member is in limits'))
        depth = declare_queue_depth(self)
        self._settings = {}
        for name in ('insertion_mode', 'insertion_value', 'weights', 'seed', 'seed_from_last_solution',
                     'tolerance_m', 'dls_fallback'):
            self._settings[name] = self.get_parameter(name).value
        problem = self._validate(self._settings)
        if problem:
            raise ValueError(f'ik_node: {problem}')
        self._weights = tuple(float(v) for v in self._settings['weights'])
        chain_of(self.model)   # the chain's constants, once, before the first request
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._joint_seed: np.ndarray | None = None
        self._last_solution: np.ndarray | None = None
        self._seed_param = np.asarray(self._settings['seed'], dtype=float)
        self._solution_pub = self.create_publisher(
            topics.IK_SOLUTION.msg_class, topics.IK_SOLUTION.name, deeper(topics.IK_SOLUTION.qos, depth))
        self._status_pub = self.create_publisher(
            topics.IK_STATUS.msg_class, topics.IK_STATUS.name, deeper(topics.IK_STATUS.qos, depth))
        # answers are built in place in two reused messages (publish serialises them at once);
        # every value written into them has its field's type, so the per-field checks are off
        self._solution = JointState(name=list(self.model.joint_names), check_fields=False)
        self._ok_values = [KeyValue(key=k, check_fields=False) for k in OK_KEYS]
        self._ok_values[0].value = 'ok'
        self._ok_status = DiagnosticStatus(level=bytes([OK]), name=self.get_name(), hardware_id='snake',
                                           values=self._ok_values, check_fields=False)
        self._ok_array = DiagnosticArray(status=[self._ok_status])
        self._ok_array.header.frame_id = topics.BASE_FRAME
        self._requests = RequestBacklog(self, topics.IK_REQUEST, self._answer, self._status_pub, depth,
                                        shed_values=lambda _msg: SHED_VALUES, frame_id=topics.BASE_FRAME)
        self.create_subscription(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name,
                                 self._on_joint_state, topics.JOINT_STATES.qos)

    # ---------------------------------------------------------------- parameters
    def _validate(self, s: dict) -> str:
        m = self.model
        if s['insertion_mode'] not in INSERTION_MODES:
            return f"insertion_mode must be one of {INSERTION_MODES}, got {s['insertion_mode']!r}"
        w = np.asarray(s['weights'], dtype=float)
        if w.shape != (m.n_joints,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            return f'weights must be {m.n_joints} non-negative numbers, got {list(s["weights"])}'
        q = np.asarray(s['seed'], dtype=float)
        if q.shape != (m.n_joints,) or not np.all(np.isfinite(q)):
            return f'seed must be {m.n_joints} finite numbers, got {list(s["seed"])}'
        return ''

    def _on_set_parameters(self, params) -> SetParametersResult:
        new = dict(self._settings)
        for p in params:
            if p.name in new:
                new[p.name] = p.value
        problem = self._validate(new)
        if problem:
            return SetParametersResult(successful=False, reason=problem)
        self._settings = new
        self._weights = tuple(float(v) for v in new['weights'])
        self._seed_param = np.asarray(new['seed'], dtype=float)
        return SetParametersResult(successful=True)

    # ---------------------------------------------------------------- callbacks
    def _on_joint_state(self, msg) -> None:
        try:
            self._joint_seed = joint_state_to_arrays(msg, self.model.joint_names).position
        except MessageError as e:
            self.get_logger().warning(f'ignored /joint_states as seed ({e.reason}): {e}',
                                      throttle_duration_sec=1.0)

    def _seed(self) -> np.ndarray:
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
            self._fail(time_to_ns(msg.header.stamp), t0, 'tolerance', f'best answer misses the target by '
                       f'{sol.error_m:.3g} m (tolerance {s["tolerance_m"]:.3g} m)', {'error_m': sol.error_m})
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
        self._ok_status.message = (f'solved ({sol.method}, branch {sol.branch:+d}, elbows {e1:+d}/{e2:+d}, '
                                   f'error {sol.error_m:.2e} m)')
        arr = self._ok_array
        arr.header.stamp.sec, arr.header.stamp.nanosec = sec, nanosec
        self._status_pub.publish(arr)

    def _fail(self, stamp: int, t0: int, reason: str, message: str, values: dict | None = None) -> None:
        elapsed_us = (time.perf_counter_ns() - t0) / 1e3
        kv = {'solve_time_us': round(elapsed_us, 3), **(values or {})}
        kv.setdefault('distance_to_workspace_m', float('nan'))
        self._status_pub.publish(make_status(self.get_name(), stamp, ERROR, message, reason, kv,
                                             frame_id=topics.BASE_FRAME))
        self.get_logger().warning(f'IK request failed ({reason}): {message}', throttle_duration_sec=1.0)


def main(args=None) -> None:
    spin_node(IkNode, args)


if __name__ == '__main__':
    main()
