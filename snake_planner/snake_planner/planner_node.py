"""
planner_node: collision-free cycloidal trajectories through tip via-points, streamed.

- /snake/plan/request (geometry_msgs/PoseArray, base_link, orientations ignored): plan from
  the current /joint_states (while streaming: from where the current motion comes to rest,
  so the new request pre-empts it without a jump in position or velocity; right after our
  motion ended: from its last setpoint, which the robot is still settling on) through the
  points, avoiding the obstacles of /snake/obstacles.
- Time law (parameter `profile`): 'stop_at_via_points' (default, the paper's) streams the
  plan as planned, one rest-to-rest cycloid per segment; 'smooth' re-times the same
  waypoints as one cycloid-timed C2 spline at rest only at its ends (smooth.timed_plan:
  limits and clearance proven before anything streams). When smoothing refuses a plan, the
  per-via-point motion streams instead and the status says so (profile
  'stop_at_via_points', smooth_refused: the reason). Pre-emption, obstacle re-checks,
  last-setpoint resume and the watchdog below work the same for both.
- /snake/plan/trajectory (JointTrajectory, latched): the motion, sampled every sample_dt s
  (positions, velocities, accelerations; smooth.sample_times), stamped like the request.
- /snake/plan/status (DiagnosticArray, stamped like the request): OK with the plan report
  (planning time, min clearance and where, duration, peak speed/acceleration fractions of
  the motion streamed; with profile 'smooth' also `profile`, the one that ran, and the
  smooth_* report or smooth_refused; the default's values are unchanged) or
  ERROR with 'reason' (e.g. wrong_frame, non_finite, no_joint_state, stale_joint_states,
  robot_moving, no_obstacles, blocked, no_transition, unreachable, planning_timeout),
  'via_index', 'link',
  'obstacle', 'best_clearance_m'. Every request gets exactly one answer; every status carries
  'request_seq' (the n-th request received, from 1: stamps may repeat), and a later status
  for a request already answered (its motion stopped or re-planned) says 'follow_up' true.
- /snake/joint_command (JointState: position + velocity) at rate_hz (50-1000 Hz) while a
  motion runs, from its own thread (stream.SetpointStream; SCHED_FIFO where allowed):
  planning runs in a child process (plan_process.PlanProcess) fed by a worker thread, so
  a plan never pauses the stream. A request brings the running motion to rest from the
  next setpoint on (within the acceleration limits); the new plan starts where that stop
  ends and replaces it at a setpoint boundary, continuous in position and velocity; while
  it is still being planned the stream holds the rest pose. A request that arrives while
  an older one waits or is being planned supersedes it: the older one gets WARN
  'superseded' (a planning failure of the older one is still reported as such). A request
  whose motion a newer one pre-empts gets one follow-up, WARN 'preempted' ('preempted_by'
  and 'preempted_by_seq' name the newer one; after its answer, never instead of it).
- When /snake/obstacles changes so that the rest of the running motion would come closer
  than the margin, the motion is brought to rest within the acceleration limits and the
  remaining via-points are re-planned: a second status for the same request, reason
  'replanned' (OK) or the planning failure (ERROR, the robot stays stopped). The check
  runs in its own thread.
- Controlled stops: when /joint_states fall silent for longer than joint_state_timeout
  (reception times: the longest gap since the motion started, or the age of the newest),
  when an obstacle set is rejected (the obstacles are unknown) or when an empty request
  cancels the motion, the planner streams a stop within the acceleration limits to rest,
  then stops sending and publishes one ERROR for the running request: reason
  'stale_joint_states', 'obstacles_unknown' or 'cancelled', with stop_duration_s and
  stop_distance (largest joint travel). The empty request itself gets OK 'cancelled' (or
  ERROR 'empty_request' when nothing runs). After stale states the rest setpoint is
  forgotten: the next request is planned from fresh /joint_states (a restarted robot
  reports its initial pose). A motion planned from /joint_states starts only once they
  show the robot at rest (no joint faster than SETTLED_SPEED, by the reported velocities,
  else by the change of position between states; a robot still playing an earlier stop
  would otherwise be commanded back to where it was): the request waits for that up to
  SETTLE_TIMEOUT_S, then gets ERROR 'robot_moving' (joint_speed). Requests while the
  states are stale, or the obstacles unknown, are refused with that reason. robot_node's
  own behaviour on a silent command stream (coast velocity_timeout, then hold) stays the
  last line of defence.
- Idle cost: /joint_states and /snake/joint_command are read on demand
  (snake_msgs_bridge.on_demand): taken at a request, at every streamed setpoint and, while
  our last setpoint is held for resuming, every joint_state_timeout / 4; no timer runs
  while nothing is commanded.
"""
from __future__ import annotations

import dataclasses
import sys
import threading
import time

from diagnostic_msgs.msg import KeyValue
import numpy as np
from rclpy.node import Node
from snake_description.model_file import declare_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.cdr_trajectory import encode_joint_trajectory, view_of_arrays
from snake_msgs_bridge.diagnostics import bad_stamp_status, ERROR, make_status, OK, WARN
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import check_frame, point_to_array
from snake_msgs_bridge.joint_state import arrays_to_joint_state, joint_state_to_arrays
from snake_msgs_bridge.node_inputs import positions_or_log
from snake_msgs_bridge.on_demand import header_stamp, OnDemandSubscription
from snake_msgs_bridge.parameters import NodeParameters
from snake_msgs_bridge.spin import spin_node
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.topics import deeper

from .collision import CollisionWorld
from .obstacle_topic import obstacles_from_marker_array
from .obstacles import same_obstacles
from .plan_process import PlanProcess, PlanTimeout
from .planner_state import (Job, JobSlot, JointStateWatch, MotionOutcome, OwnCommands,
                            PREEMPTED)
from .planning import PlannerOptions, PlanningError
from .smooth import PROFILES, rest_is_clear, then
from .stream import favour_threads, Halt, SetpointStream
from .timing import Trajectory


REQUEST_SEQ = 'request_seq'   # status key: the n-th plan request this node received (from 1)
#: a robot whose fastest joint is no faster (m/s or rad/s) is at rest: a motion from idle
#: starts at its /joint_states only then (at 0.01 rad/s the start is a velocity step of
#: 0.01 and an acceleration of 1 rad/s^2 at 100 Hz, well inside the limits)
SETTLED_SPEED = 0.01
SETTLE_TIMEOUT_S = 2.0   # longest wait (s) for that before a request is refused
REPLANS = 20   # plans of one request at most while the obstacles keep changing under them
HALT_WAIT_S = 5.0   # longest wait (s) for the stream to apply the stop a request began
COMMAND_HISTORY_S = 0.2   # /snake/joint_command writer history (s of setpoints at rate_hz)


class PlannerNode(Node):

    def __init__(self, **kwargs):
        super().__init__('planner_node', **kwargs)
        params = NodeParameters(self)
        declare = params.declare
        self.model = declare_model(params)
        rate_hz = declare(
            'rate_hz',
            100.0,
            'Rate of /snake/joint_command setpoints while streaming (Hz)',
            lo=50.0,
            hi=1000.0,
        )
        self.thread_nice = declare(
            'thread_nice',
            0,
            'Nice value the executable gives every thread of its process but the real-time '
            'stream thread at start, where allowed (0: left as they are). A negative value '
            'favours the executor and DDS threads the stream thread waits on over every other '
            "process of the machine, the robot controller and this node's planning child "
            'included: only for a machine that runs little else (docs/streaming.md)',
            lo=-20,
            hi=19,
        )
        self.options = PlannerOptions()

        def option(name, cast):
            def apply(value):
                self.options = dataclasses.replace(self.options, **{name: cast(value)})

            return apply

        def attribute(name, cast):
            def apply(value):
                setattr(self, name, cast(value))

            return apply

        option('speed_scale', float)(
            declare(
                'speed_scale',
                1.0,
                'Fraction of every joint velocity and acceleration limit the cycloids may use '
                '(for the next plan)',
                lo=0.01,
                hi=1.0,
                apply=option('speed_scale', float),
            )
        )
        self.margin = declare(
            'margin',
            float(self.model.clearance_margin),
            'Clearance kept between every link '
            'capsule and every obstacle (m; for the next plan and obstacle re-check)',
            lo=0.0,
            hi=0.05,
            apply=self._set_margin,
        )
        option('n_h', int)(
            declare(
                'n_h',
                12,
                'IK candidates sampled per family member (heights h of the mid-point; for the '
                'next plan)',
                lo=2,
                hi=200,
                apply=option('n_h', int),
            )
        )

        def held(value):
            return None if value < 0 else float(value)

        option('insertion', held)(
            declare(
                'insertion',
                -1.0,
                'Insertion held while planning (m; for the next plan); negative: hold the '
                'current insertion',
                lo=-1.0,
                hi=1.0,
                apply=option('insertion', held),
            )
        )
        self.sample_dt = declare(
            'sample_dt',
            0.01,
            'Sample period of the published /snake/plan/trajectory (s)',
            lo=0.001,
            hi=1.0,
            apply=attribute('sample_dt', float),
        )
        self.plan_timeout = declare(
            'plan_timeout',
            20.0,
            'Longest wait for the planning child (s): a plan not ready by then is answered '
            "ERROR 'planning_timeout', the child's stacks are logged and a new child serves the "
            'next request',
            lo=1.0,
            hi=600.0,
            apply=attribute('plan_timeout', float),
        )
        self.max_via_points = declare(
            'max_via_points',
            1000,
            'Largest number of via-points one request may hold (planning blocks the node '
            'for about 1-2 ms per via-point)',
            lo=1,
            hi=100000,
            apply=attribute('max_via_points', int),
        )
        self.resume_tolerance = declare(
            'resume_tolerance',
            0.5,
            "A request after our motion ended starts from that motion's last setpoint "
            'when every joint of /joint_states is within this of it (m or rad; the robot is '
            'still settling) and '
            'no other node has commanded the robot since; else from /joint_states',
            lo=0.0,
            hi=1.0,
            apply=attribute('resume_tolerance', float),
        )
        self.joint_state_timeout = declare(
            'joint_state_timeout',
            0.5,
            'Longest silence of /joint_states (s, valid messages only) before they '
            'count as stale: a running motion stops streaming (ERROR stale_joint_states), the '
            'last setpoint is '
            'forgotten and requests are refused until /joint_states arrive again',
            lo=0.05,
            hi=60.0,
            apply=self._set_joint_state_timeout,
        )
        self.require_obstacles = declare(
            'require_obstacles',
            True,
            'Refuse to plan until /snake/obstacles has ' 'been received',
            apply=attribute('require_obstacles', bool),
        )
        self.profile = declare(
            'profile',
            PROFILES[0],
            f'Time law of the streamed motion (for the next plan), one of {list(PROFILES)}: '
            "stop_at_via_points (the paper's: a cycloid per segment, at rest at every via-point) "
            'or smooth (one '
            'cycloid-timed spline through the same waypoints, at rest only at its ends; a plan '
            'it refuses '
            'streams stop_at_via_points, status value smooth_refused)',
            choices=PROFILES,
            apply=self._set_profile,
        )
        self._set_profile(self.profile)
        self._period_ns = int(round(1e9 / float(rate_hz)))

        self.world = CollisionWorld(self.model, (), margin=self.margin)
        # 'none' received yet, 'known', or 'unknown' (a set was rejected)
        self._obstacles = 'none'
        # freshness of /joint_states and where the next motion starts: our last motion's rest
        # pose while no other node has commanded the robot since (the robot settles on it, so
        # the setpoint stream stays continuous), else the newest /joint_states
        self._states = JointStateWatch(self.joint_state_timeout)
        self._own = OwnCommands()   # stamps of our setpoints (to tell another commander's)
        self._requests = 0   # plan requests received: every status names its request by this
        self._answered = 0   # ... and answered (one status each, follow-ups not counted)
        self._jobs = JobSlot()   # the stream holds its rest pose while a job waits or runs

        self._traj_pub = self.create_publisher(topics.PLAN_TRAJECTORY.msg_class,
                                               topics.PLAN_TRAJECTORY.name,
                                               topics.PLAN_TRAJECTORY.qos)
        self._status_pub = self.create_publisher(topics.PLAN_STATUS.msg_class,
                                                 topics.PLAN_STATUS.name,
                                                 topics.PLAN_STATUS.qos)
        # the writer keeps COMMAND_HISTORY_S of setpoints: a reliable reader that missed one
        # has it resent only while the writer still holds it, and it learns of the miss at
        # the writer's next heartbeat (every 20 ms, the shipped DDS profile); the topic's
        # depth of 10 is 10 ms at 1000 Hz (depth is local to the writer: every reader of the
        # topic's profile still matches)
        self._cmd_pub = self.create_publisher(
            topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name,
            deeper(topics.JOINT_COMMAND.qos, int(COMMAND_HISTORY_S * float(rate_hz))))
        # read when needed (a request, a streamed setpoint, the idle watch), not per message
        self._joint_states = OnDemandSubscription(self, topics.JOINT_STATES)
        self._commands = OnDemandSubscription(self, topics.JOINT_COMMAND)
        self.create_subscription(topics.OBSTACLES.msg_class, topics.OBSTACLES.name,
                                 self._on_obstacles,
                                 topics.OBSTACLES.qos)
        self.create_subscription(topics.PLAN_REQUEST.msg_class, topics.PLAN_REQUEST.name,
                                 self._on_request,
                                 topics.PLAN_REQUEST.qos)
        self._stream = SetpointStream(self.model, self._period_ns, self._now_ns,
                                      self._publish_setpoint,
                                      self._check_inputs, self._on_stream_end,
                                      on_halt=self._on_halt)
        model_file = self.get_parameter('model_file').value or None   # the child loads it too
        self._planner = PlanProcess(model_file, self.margin, self.options, self.profile)
        self._jobs.on_active = self._stream.set_busy
        self._worker = threading.Thread(target=self._work, name='planner_worker', daemon=True)
        self._worker.start()
        # swept checks of the running motion against a changed obstacle set take up to some
        # 100 ms: off the executor, so requests (and in-process test peers) keep being served
        self._recheck = threading.Event()
        self._closing = False
        self._checker = threading.Thread(
            target=self._check_loop,
            name='planner_obstacle_check',
            daemon=True)
        self._checker.start()

    def _set_profile(self, profile: str) -> None:
        self.profile = str(profile)
        if self.profile == 'smooth':
            # a smooth reply unpickles a scipy spline: imported now (0.85 CPU-s; before the
            # planning child's fork at start), not inside the worker's first receive
            import scipy.interpolate  # noqa: F401

    def _set_joint_state_timeout(self, timeout: float) -> None:
        self.joint_state_timeout = float(timeout)
        if hasattr(self, '_states'):
            self._states.timeout_s = self.joint_state_timeout

    def _set_margin(self, margin: float) -> None:
        """Apply a new clearance margin: the collision world rebuilt around the same obstacles."""
        self.margin = float(margin)
        self.world = CollisionWorld(self.model, self.world.obstacles, margin=self.margin)

    def _check_loop(self) -> None:
        while True:
            self._recheck.wait()
            self._recheck.clear()
            if self._closing:
                return
            try:
                self._check_running_motion()
            except Exception as e:   # a checking bug must not end the thread: say so
                self.get_logger().error(f'obstacle re-check failed ({type(e).__name__}): {e}')

    def destroy_node(self):
        self.get_logger().info(f'{self._requests} plan requests received, {self._answered} '
                               'answered')
        self._closing = True
        self._recheck.set()
        self._jobs.close()
        self._stream.close()
        self._worker.join(timeout=2.0)
        self._planner.close()
        return super().destroy_node()

    # --- inputs ----------------------------------------------------------------------------

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _poll_joint_states(self) -> bool:
        """
        Take the /joint_states waiting; the newest valid one becomes the current state.

        True when a valid one was taken.
        """
        if not self._joint_states.poll():
            return False
        msg = self._joint_states.latest()
        q = positions_or_log(msg, self.model.joint_names, self.get_logger())
        if q is None:
            return False
        try:
            qd = joint_state_to_arrays(msg, self.model.joint_names).velocity
        except MessageError:
            qd = None   # positions valid, velocities not: the speed comes from positions
        if self._states.took(q, qd, self._joint_states.received_ns):
            self.get_logger().info(f'{topics.JOINT_STATES.name} arrive again')
        return True

    @staticmethod
    def _describe_silence(values: dict) -> str:
        return (f'no valid {topics.JOINT_STATES.name} for {values["joint_state_age_s"]:.3f} s '
                f'(joint_state_timeout {values["joint_state_timeout_s"]:g} s)')

    def _check_inputs(self, now: int) -> Halt | None:
        """
        Every streamed setpoint (stream thread).

        Stale /joint_states bring the motion to a controlled stop (final: nothing is streamed after
        it), once per silence.
        """
        self._poll_joint_states()
        # the silence: the longest gap between receptions since the watch began (the stream
        # started, or our motion came to rest) or the age of the newest
        values = self._states.at_setpoint(self._joint_states.silence_ns())
        if values is None:
            return None
        self._joint_states.reset_gap()
        self._jobs.cancel(
            'stale_joint_states',
            f'refused: {self._describe_silence(values)}',
            values)
        self.get_logger().warning(f'{self._describe_silence(values)}: stopping within the limits')
        return Halt('stale_joint_states', {**values, 'event': 'stale_inputs'}, final=True)

    def _watch_inputs(self) -> bool:
        """
        While idle at our last setpoint (stream thread, every joint_state_timeout / 4).

        Forget it when /joint_states fall silent or another node commands the robot.
        """
        if self._states.rest is None:
            return False
        self._poll_joint_states()
        foreign = self._own.foreign(header_stamp(raw) for raw, _ in self._commands.poll())
        keep, values = self._states.while_resting(self._joint_states.silence_ns(), foreign)
        if values is not None:
            self.get_logger().warning(f'{self._describe_silence(values)}: the next request '
                                      'starts from fresh '
                                      f'{topics.JOINT_STATES.name}')
        return keep

    def _on_obstacles(self, msg) -> None:
        try:
            obstacles = obstacles_from_marker_array(msg)
        except MessageError as e:
            self.get_logger().error(f'rejected /snake/obstacles ({e.reason}): {e}; the obstacles '
                                    'are unknown '
                                    f'until a valid set arrives')
            first_unknown = self._obstacles != 'unknown'
            self._obstacles = 'unknown'
            if first_unknown:
                values = {'obstacle_error': e.reason, 'event': 'obstacles_unknown'}
                self._jobs.cancel(
                    'obstacles_unknown',
                    f'refused: the obstacle set is unknown ({e.reason})',
                    values)
                self._stream.halt(Halt('obstacles_unknown', values, final=True))
            return
        first = self._obstacles == 'none'
        was_known = self._obstacles == 'known'
        self._obstacles = 'known'
        if was_known and same_obstacles(obstacles, self.world.obstacles):
            return
        self.world = CollisionWorld(self.model, obstacles, margin=self.margin)
        self.get_logger().info(f'{len(obstacles)} obstacles')
        if not first:
            self._recheck.set()   # the obstacle checker thread looks at the running motion

    def _on_request(self, msg) -> None:
        self._requests += 1
        seq = self._requests   # stamps may repeat: each status also names its request by seq
        if (bad := bad_stamp_status(self.get_name(), msg.header.stamp)) is not None:
            bad.status[0].values.append(KeyValue(key=REQUEST_SEQ, value=str(seq)))
            self._status_pub.publish(bad)   # not a ROS time: answered with the stamp as sent
            return
        stamp = time_to_ns(msg.header.stamp)
        try:
            check_frame(msg.header.frame_id, topics.BASE_FRAME)
            if not msg.poses:
                self._cancel(stamp, seq)
                return
            if len(msg.poses) > self.max_via_points:
                raise MessageError('too_many_via_points',
                                   f'the request holds {len(msg.poses)} via-points; '
                                   f'at most {self.max_via_points} (max_via_points)')
            P = np.array([point_to_array(pose.position) for pose in msg.poses])
        except MessageError as e:
            self._error(stamp, seq, e.reason, f'rejected plan request: {e}')
            return
        if self._obstacles == 'unknown':
            self._error(stamp, seq, 'obstacles_unknown',
                        'refused plan request: the last obstacle set was rejected; '
                        'waiting for a valid one')
            return
        if self.require_obstacles and self._obstacles == 'none':
            self._error(
                stamp,
                seq,
                'no_obstacles',
                f'no obstacle set received on {topics.OBSTACLES.name} yet')
            return
        self._poll_joint_states()
        received = self._joint_states.received_ns
        age = None if received is None else (time.time_ns() - received) * 1e-9
        if (values := self._states.refusal(age)) is not None:
            self._error(stamp, seq, 'stale_joint_states',
                        f'refused plan request: {self._describe_silence(values)}',
                        values)
            return
        # the running motion starts coming to rest at the next setpoint; the plan starts there
        # (the halt names this request: the stopped motion's request is told, _on_halt)
        halt = Halt(values={'preempted_by': stamp, 'preempted_by_seq': seq})
        job = Job(P, stamp, seq, {}, 'ok', self._stream.halt(halt))
        self._jobs.submit(job, lambda old: self._superseded(old, stamp))

    def _on_halt(self, halt: Halt, meta) -> None:
        """
        Handle a halt applied to the motion `meta` describes (stream thread).

        A newer request's halt (not final, 'preempted_by' set) ends that motion: its request
        gets one follow-up, WARN 'preempted', once its answer is out (_end).
        """
        if meta is None or halt.final or 'preempted_by' not in halt.values:
            return
        try:
            self._say_preempted(meta, halt)
        except Exception as e:   # the stream thread must go on: report, never raise
            self.get_logger().error(f'could not report a pre-emption ({type(e).__name__}): {e}')

    def _say_preempted(self, meta: dict, halt: Halt) -> None:
        values = {k: halt.values[k] for k in ('preempted_by', 'preempted_by_seq')}
        self._end(meta['outcome'], PREEMPTED, lambda: self._status(
            meta['stamp'], meta['seq'], WARN,
            f'pre-empted by the request {values["preempted_by"]}: its motion comes to rest '
            'within the limits, where the new plan starts', PREEMPTED, values,
            follow_up=True))

    def _end(self, outcome: MotionOutcome, how: str, say) -> None:
        """Say how a motion ended (say()), the first time only, after its answer."""
        if outcome.end(how, say):
            say()

    def _cancel(self, stamp: int, seq: int) -> None:
        """Cancel the running motion (and any plan pending): an empty request."""
        _, motion, _, meta, _ = self._stream.snapshot()
        by = {'cancelled_by': stamp, 'cancelled_by_seq': seq}
        cancelled = self._jobs.cancel('cancelled', f'cancelled by the empty request {stamp}', by)
        if motion is None and not cancelled:
            self._error(
                stamp,
                seq,
                'empty_request',
                'the request holds no via-points (and nothing runs to cancel)')
            return
        if motion is not None:
            self._stream.halt(Halt('cancelled', {**by, 'event': 'cancelled'}, final=True))
        running = meta if motion is not None and meta is not None else {'stamp': -1, 'seq': -1}
        self._status(stamp, seq, OK,
                     'cancelling: the running motion comes to rest within the limits'
                     if motion is not None else 'cancelled the pending plan', 'cancelled',
                     {'cancelled_stamp': running['stamp'], 'cancelled_seq': running['seq'],
                      'pending_cancelled': len(cancelled)})

    def _superseded(self, job: Job, by: int) -> None:
        """
        Answer a job superseded before its motion streamed (or its cancellation).

        A superseded re-plan of a request already answered (job.follow_up) says nothing: the
        newer request's halt pre-empted that request's motion, which says so itself
        (_on_halt), and a newer re-plan after another obstacle change reports for it.
        """
        if not job.answer():
            return
        if job.cancelled is not None and job.cancelled[0] != 'superseded':
            reason, message, values = job.cancelled
            self._error(job.stamp, job.seq, reason, message, {
                        **values, **job.extra}, job.follow_up)
            return
        if job.follow_up:
            return
        self._status(job.stamp, job.seq, WARN,
                     f'superseded by the request {by} before it streamed', 'superseded',
                     {'superseded_by': by, **job.extra}, job.follow_up)

    # --- planning (worker thread) and streaming -------------------------------------------

    def _work(self) -> None:
        while (job := self._jobs.take()) is not None:
            try:
                self._run(job)
            except Exception as e:   # a planning bug must not end the worker: report it
                self.get_logger().error(f'planning failed unexpectedly ({type(e).__name__}): {e}')
                self._job_error(job, 'internal_error', f'planning failed unexpectedly: {e}', {})
            finally:
                self._jobs.done(job)

    def _run(self, job: 'Job') -> None:
        """
        Plan one job from where the stream comes to rest and install it at a setpoint boundary.

        Re-planned from the new stop when the obstacles change meanwhile.
        """
        for _ in range(REPLANS):
            if not self._stream.wait_applied(job.halt_seq, HALT_WAIT_S):
                if job.cancelled is None:   # the stream thread stalled: never leave it silent
                    self._job_error(job, 'internal_error',
                                    f'refused: the setpoint stream did not apply the stop this '
                                    f'request began within {HALT_WAIT_S:g} s', {})
                break
            if job.cancelled is not None:
                break
            world = self.world
            done = self._plan_and_install(job, world)
            if job.cancelled is not None:
                break
            if done or self.world is world:
                return
            job.halt_seq = self._stream.halt()   # the world changed while planning: again
        else:
            self._job_error(job, 'obstacles_changing',
                            f'refused: the obstacles changed while each of {REPLANS} plans for '
                            'this request ran', {})
        if job.cancelled is not None:
            self._report_cancelled(job)

    def _report_cancelled(self, job: 'Job') -> None:
        reason, message, values = job.cancelled
        if reason == 'superseded':
            self._superseded(job, values.get('superseded_by', -1))
        else:
            self._job_error(job, reason, message, values)

    def _plan_and_install(self, job: 'Job', world: CollisionWorld) -> bool:
        generation, motion, _, _, stopping = self._stream.snapshot()
        if job.outcome is not None and (motion is None or (stopping is not None
                                                           and stopping.final)):
            # a re-plan of a motion that a final stop (a cancel, stale inputs) ended since it
            # was decided (a cancel handled while the obstacle re-check ran): nothing to go on
            # with, and that stop tells the request how its motion ended. Planned and
            # installed over the final stop, the re-plan streamed on after the cancel (seen:
            # test_a_replan_cancelled_tells_its_request_once heard only 'replanned')
            job.answer()
            return True
        extra = dict(job.extra)
        if motion is not None:
            prefix = motion   # the stop the request began (or its rest pose, held)
            extra.setdefault('start', 'preempted')
        else:
            start = self._states.start(self.resume_tolerance)
            if start is None:
                self._job_error(
                    job,
                    'no_joint_state',
                    f'no {topics.JOINT_STATES.name} received yet',
                    {})
                return True
            if start[1] == 'joint_states' and (start := self._settled_start(job)) is None:
                return True   # answered: still moving, or cancelled meanwhile
            prefix = Trajectory(self.model.joint_names, start[0], [])
            extra.setdefault('start', start[1])
            self._joint_states.reset_gap()   # the stream watches for silences from here on
        try:
            result, timed = self._planner.plan(world.obstacles, prefix.end, job.P, self.margin,
                                               self.options, self.profile, self.plan_timeout)
        except PlanTimeout as e:
            self.get_logger().error(f'{e} (children replaced so far: {self._planner.restarts})')
            if job.cancelled is not None and job.cancelled[0] != 'superseded':
                return True   # cancelled: reported as such
            job.cancelled = None   # superseded meanwhile: as for a planning failure, this is it
            self._job_error(job, 'planning_timeout', f'refused: {e}',
                            {'plan_timeout_s': e.timeout_s, **extra})
            return True
        except PlanningError as e:
            if self.world is not world:
                return False
            if job.cancelled is not None and job.cancelled[0] != 'superseded':
                return True   # cancelled: reported as such
            job.cancelled = None   # a newer request came in meanwhile: this failure is the answer
            self._job_error(job, e.reason, str(e), {'via_index': e.via_index, 'link': e.link,
                                                    'obstacle': e.obstacle,
                                                    'best_clearance_m': e.best_clearance_m,
                                                    **extra})
            return True
        if self.world is not world:
            return False
        if job.cancelled is not None:
            return True
        if timed.refused is not None:
            self.get_logger().warning(f'smooth profile refused ({timed.refused.reason}): '
                                      f'{timed.refused}; '
                                      f'streaming the motion that stops at every via-point')
        self._states.moving()
        meta = {'stamp': job.stamp, 'seq': job.seq, 'via': job.P, 'outcome': MotionOutcome()}
        if motion is None:
            offset = 0.0 if self._stream.start_from_rest(
                generation, timed.trajectory, meta) else None
            shown = timed.trajectory
        else:
            offset = self._stream.install(generation, timed.trajectory, meta)
            shown = then(prefix, timed.trajectory)
        if offset is None:
            if job.cancelled is None:
                self._superseded(job, -1)
            return True
        meta['via_times'] = offset + timed.via_times
        if self._report_plan(job, result, timed, shown, extra):
            say = meta['outcome'].answered()
            if say is not None:
                say()   # the motion ended before the answer went out: its follow-up now
        return True

    def _settled_start(self, job: 'Job') -> tuple[np.ndarray, str] | None:
        """
        Wait (planning thread) until /joint_states show the robot at rest; return the start.

        A motion from idle that starts at /joint_states (not at our own last setpoint)
        starts from rest, so it starts only from a robot at rest: no joint faster than
        SETTLED_SPEED, by the reported velocities (else by the change of position between
        states). A robot still catching up with an earlier stop, or moved by another node,
        would otherwise be commanded from a pose it has already left, a step back in
        the command stream. After SETTLE_TIMEOUT_S the request is refused ('robot_moving').
        """
        deadline = time.monotonic() + SETTLE_TIMEOUT_S
        while True:
            self._poll_joint_states()
            start = self._states.start(self.resume_tolerance)
            if start is not None and (start[1] == 'last_setpoint'
                                      or self._states.settled(SETTLED_SPEED)):
                return start
            if job.cancelled is not None:
                return None   # _run reports it
            if time.monotonic() >= deadline:
                speed = self._states.speed
                self._job_error(job, 'robot_moving',
                                f'refused: {topics.JOINT_STATES.name} show the robot moving '
                                f'for {SETTLE_TIMEOUT_S:g} s (fastest joint '
                                f'{"unknown" if speed is None else f"{speed:.4f}"}); a motion '
                                'from idle starts only from a robot at rest',
                                {'joint_speed': -1.0 if speed is None else speed,
                                 'settled_speed': SETTLED_SPEED})
                return None
            time.sleep(0.01)

    def _report_plan(self, job, result, timed, motion, extra: dict) -> bool:
        """Publish the plan's trajectory and OK status; False if the job was answered already."""
        if not job.answer():
            return False
        sampled = motion.sample(self.sample_dt)
        # CDR made in numpy (cdr_trajectory.view_of_arrays): rclpy's message of 500 points
        # took 5 ms to build and 1.3-2 ms to publish with the GIL held, which the stream
        # thread waits for
        self._traj_pub.publish(encode_joint_trajectory(view_of_arrays(
            self.model.joint_names, sampled.t,
            {'positions': sampled.q, 'velocities': sampled.qd, 'accelerations': sampled.qdd},
            stamp_ns=job.stamp)))
        r, v = result.report, timed.values
        message = (f'{len(job.P)} via-points planned in {r.planning_time_s * 1e3:.1f} ms: '
                   f'{v["duration_s"]:.3f} s '
                   f'of motion, min clearance {v["min_clearance_m"] * 1e3:.2f} mm '
                   f'({v["min_clearance_link"]} to '
                   f'{v["min_clearance_obstacle"] or "nothing"}), {r.n_intermediate} '
                   'intermediate configurations')
        if self.profile != PROFILES[0]:
            v = {**v, 'profile': timed.profile}
            message += (f'; smooth ({r.duration_s:.3f} s stopping at every via-point)'
                        if timed.refused is None
                        else '; stopping at every via-point: smooth refused '
                             f'({timed.refused.reason})')

        def say():
            self._status(job.stamp, job.seq, OK, message, job.ok_reason,
                         {**v, 'motion_duration_s': motion.duration, **extra}, job.follow_up)

        if job.outcome is None:
            say()
        else:   # a re-plan: the motion it continues ended 'replanned' (unless told otherwise)
            self._end(job.outcome, job.ok_reason, say)
        return True

    def _status(self, stamp: int, seq: int, level: int, message: str, reason: str,
                values: dict | None = None,
                follow_up: bool = False) -> None:
        """
        Publish a status for the request stamped `stamp` (ns), the seq-th received.

        Every request gets exactly one answer; a request whose motion ran gets at most one
        follow-up per motion it started (how it ended: pre-empted, stopped, re-planned),
        which says so (follow_up: true).
        """
        values = {**(values or {}), REQUEST_SEQ: seq}
        if follow_up:
            values['follow_up'] = 'true'
        else:
            self._answered += 1
        self._status_pub.publish(make_status(self.get_name(), stamp, level, message, reason,
                                             values,
                                             topics.BASE_FRAME))

    def _error(self, stamp: int, seq: int, reason: str, message: str, values: dict | None = None,
               follow_up: bool = False) -> None:
        self.get_logger().error(message)
        self._status(stamp, seq, ERROR, message, reason, values, follow_up)

    def _job_error(self, job: Job, reason: str, message: str, values: dict) -> None:
        """Answer a job with an ERROR; a re-plan's says how the motion it continues ended."""
        if not job.answer():
            return

        def say():
            self._error(job.stamp, job.seq, reason, message, {**values, **job.extra},
                        job.follow_up)

        if job.outcome is None:
            say()
        else:
            self._end(job.outcome, reason, say)

    def _check_running_motion(self) -> None:
        """
        After an obstacle change.

        If the rest of the motion would break the margin, stop within limits and re-plan the
        via-points not reached yet (a plan already pending is re-planned with the new obstacles by
        the worker instead).
        """
        _, motion, t0, meta, stopping = self._stream.snapshot()
        if motion is None or self._jobs.active():
            return
        t = (self._now_ns() - t0) * 1e-9
        if not 0.0 <= t <= motion.duration or rest_is_clear(self.world, motion, t):
            return
        if stopping is not None or meta is None or 'via_times' not in meta:
            self.get_logger().warning('obstacles changed: the motion already coming to rest '
                                      'breaks the margin')
            return
        remaining = meta['via'][meta['via_times'] > t]
        if len(remaining) == 0:
            remaining = meta['via'][-1:]
        self.get_logger().warning(f'obstacles changed: the running motion would break the margin; '
                                  f'stopping and re-planning {len(remaining)} via-points')
        job = Job(remaining, meta['stamp'], meta['seq'], {'event': 'obstacles_changed'},
                  'replanned',
                  self._stream.halt())
        job.outcome = meta['outcome']   # the request was answered when its motion was planned
        self._jobs.submit(job, lambda old: self._superseded(old, meta['stamp']))

    def _publish_setpoint(self, now: int, q: np.ndarray, qd: np.ndarray) -> None:
        msg = arrays_to_joint_state(self.model.joint_names, q, qd, stamp_ns=now)
        self._own.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
        self._cmd_pub.publish(msg)

    def _on_stream_end(self, halt: Halt | None, meta, q_end: np.ndarray) -> None:
        """Handle the stream's end (stream thread): a motion's end, or a final stop's."""
        self._commands.poll()   # our own setpoints (and any before them) are history now
        if halt is not None and halt.final:
            values = {
                **halt.values,
                'stop_duration_s': halt.duration_s,
                'stop_distance': halt.distance}
            what = {'stale_joint_states': self._describe_silence(halt.values)
                    if 'joint_state_age_s' in halt.values
                    else 'stale joint states', 'cancelled': 'cancelled',
                    'obstacles_unknown': 'the obstacle set became unknown'}.get(halt.reason,
                                                                                halt.reason)
            message = (f'{what}: stopped within the limits in {halt.duration_s:.3f} s '
                       f'(largest joint travel {halt.distance:.4g}) and stopped streaming '
                       f'{topics.JOINT_COMMAND.name}')
            if halt.reason == 'stale_joint_states':
                message += f'; the next request starts from fresh {topics.JOINT_STATES.name}'
            if meta is not None:
                self._end(meta['outcome'], halt.reason, lambda: self._error(
                    meta['stamp'], meta['seq'], halt.reason, message, values, follow_up=True))
            if meta is None or meta['outcome'].ended != halt.reason:
                # no request to tell, or it was told how its motion ended before (pre-empted:
                # a cancel's own answer names it, a stale or unknown input is said below)
                self.get_logger().error(message)
            if halt.reason == 'stale_joint_states':
                return
        self._states.rested(q_end)
        self._joint_states.reset_gap()
        self._stream.watch(self._watch_inputs, self.joint_state_timeout / 4)


def started_for_streaming(**kwargs) -> PlannerNode:
    """
    Build the node, then make its process fit to stream (the executable's start-up).

    The stream thread's stalls, measured with timestamps inside it (docs/streaming.md): a
    full garbage collection (up to 100 ms with every object of the start-up in the
    oldest generation; it runs in whichever thread allocates) and a GIL or DDS lock held
    by a thread of this process that the OS descheduled. So the start-up's objects are
    frozen out of the collector (spin_node's gc.freeze, right after this: only objects made
    later are ever scanned; the start-up's garbage, if any, is kept); with the read-only
    parameter thread_nice < 0 the other threads get that nice value (stream.favour_threads)
    where allowed. Not done for a node built inside another process (tests), whose threads
    are not its own.
    """
    node = PlannerNode(**kwargs)
    if node.thread_nice != 0:
        favoured = favour_threads(int(node.thread_nice))
        node.get_logger().info(f'{favoured} threads at nice {node.thread_nice}; the stream '
                               f'thread real-time: {node._stream.realtime}')
    return node


def main(args=None) -> None:
    # the stream thread waits at most this long (s) for the GIL the planning worker holds
    sys.setswitchinterval(2e-4)
    spin_node(started_for_streaming, args, fatal_what='cannot start', logger_name='planner_node')


if __name__ == '__main__':
    main()
