"""
The checks of a teleoperation setpoint candidate, compiled or by numpy (no rclpy).

A candidate setpoint q_c (model order, m / rad) after the last setpoint q (velocity qd) is
sent only if it keeps every bound (teleop.py's module docstring, step 3):

- joint limits; velocity |q_c - q| / dt <= v_max and the velocity change <= a_max dt (each
  with the relative safety SAFETY);
- the verified stop: the joint-space braking sequence after q_c (every joint decelerated
  together within its acceleration limit, n = ceil(max |qd_c| / (a_max dt)) steps) stays
  inside the limits;
- the tip step (base_link, m) of every step of [q, q_c, plan...] <= max_tip_speed dt;
- on a line: the plan's tips stay within PLAN_TOLERANCE of it and travel <= STOP_DISTANCE;
- clearance >= margin for q_c and the plan, q_c with a look-ahead on top while closing in;
  with the links already inside the margin of some obstacles (a set that arrived or moved
  onto them), >= the floor the core sets for those (`Checker.set_floor`: about the
  clearance they were found at, so they go no deeper) and the margin as above from the
  others.

`verify_numpy` is the reference; `Checker` runs it, or (compiled=True, the default) the
same checks in teleop_kernels.py, and gives the cycle's other kinematics (tip FK, the local
projection, the setpoint's clearance) by the same engine; compiled, `search_line` runs a
cycle's speed search on a line in one kernel call (teleop_motions.LineSearch uses it).
"""
from __future__ import annotations

import math

import numpy as np
from snake_description.model import RobotModel

from . import compiled as clearance_kernels
from . import teleop_kernels as K
from .collision import CollisionWorld
from .teleop_config import CLEARANCE, JOINT_LIMITS, TeleopConfig
from .teleop_guide import project
from .tip_kinematics import tip_jacobian, tip_positions

K.start_warm_up()

PLAN_TOLERANCE = 5e-5      # m: a braking sequence stays this close to the line
STOP_DISTANCE = 4e-4       # m: ... and stops the tip within this distance (a turn's overshoot)
SAFETY = 1.0 - 1e-6        # checks keep this relative distance from every bound
FLOOR_SLACK = 1e-9         # m: a setpoint this far below the margin still counts as on it
#: the failed check of each kernel code (teleop_kernels.CODE_*; None: passed)
KINDS = (None, JOINT_LIMITS, 'velocity', 'acceleration', 'tip_speed', 'line', CLEARANCE)


def line_distance(anchor: np.ndarray, u: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Return the distances (K,) m of points P (K, 3) from the line anchor + s u (base_link)."""
    d = np.atleast_2d(P) - anchor
    return np.linalg.norm(d - np.outer(d @ u, u), axis=1)


def verify_numpy(model: RobotModel, config: TeleopConfig, world: CollisionWorld, dt: float,
                 q_c: np.ndarray, q: np.ndarray, qd: np.ndarray,
                 line, margin: float | None = None) -> tuple[np.ndarray, str | None]:
    """
    Check sending q_c after q (velocity qd, m/s or rad/s), by numpy: (plan, None) or (_, kind).

    plan (n, 6): the braking sequence after q_c; kind: the failed check (KINDS). line: an
    object with `anchor` and `u` (the tip line, base_link) or None (no line check).
    margin: the clearance to keep (m; default config.margin).
    """
    cfg, m = config, model
    margin = cfg.margin if margin is None else margin
    empty = np.empty((0, q.size))
    if np.any(q_c < m.lower) or np.any(q_c > m.upper):
        return empty, JOINT_LIMITS
    qd_c = (q_c - q) / dt
    if np.any(np.abs(qd_c) > cfg.velocity_limit * SAFETY):
        return empty, 'velocity'
    a_dt = cfg.acceleration_limit * dt * SAFETY
    if np.any(np.abs(qd_c - qd) > a_dt):
        return empty, 'acceleration'
    n = int(math.ceil(float(np.max(np.abs(qd_c) / a_dt)) - 1e-12)) if np.any(qd_c) else 0
    plan = []
    p = q_c
    for k in range(1, n + 1):
        p = p + qd_c * (1.0 - k / n) * dt
        plan.append(p)
    seq = np.array([q, q_c] + plan)
    if plan and (np.any(seq[2:] < m.lower) or np.any(seq[2:] > m.upper)):
        return empty, JOINT_LIMITS
    tips = tip_positions(m, seq)
    steps = np.linalg.norm(np.diff(tips, axis=0), axis=1)
    if np.any(steps > cfg.max_tip_speed * dt * SAFETY):
        return empty, 'tip_speed'
    if line is not None and plan and (
            np.any(line_distance(line.anchor, line.u, tips[2:]) > PLAN_TOLERANCE)
            or float(steps[1:].sum()) > STOP_DISTANCE):
        return empty, 'line'
    if world.obstacles:
        ahead = look_ahead(world, cfg, dt, q_c - q)
        c = world.clearance(seq, cap=margin + ahead + 1e-3).distance
        if not clearance_kept(c, margin, ahead):
            return empty, CLEARANCE
    return seq[2:], None


def look_ahead(world: CollisionWorld, config: TeleopConfig, dt: float, dq: np.ndarray) -> float:
    """
    Return the clearance (m) a candidate keeps on top of the margin while closing in.

    Two cycles of its link motion plus its braking distance at the tip acceleration (a robot
    extrapolating a setpoint's velocity while the next one is late must not eat into the
    margin); dq: the step (model order, m / rad).
    """
    move = world.displacement_bound(dq)
    return 2.0 * move + (move / dt) ** 2 / (2.0 * config.tip_acceleration)


def clearance_kept(c: np.ndarray, margin: float, ahead: float) -> bool:
    """
    Tell whether the clearances c of [q, q_c, plan...] (m) keep the margin.

    c[1:] >= margin, and c[1] >= margin + ahead when closing in (c[1] < c[0]).
    """
    need = np.full(len(c) - 1, margin)
    if c[1] < c[0]:
        need[0] += ahead                 # only while closing in: moving away is free
    return not np.any(c[1:] < need)


class Checker:
    """
    A robot's candidate checks and per-cycle kinematics, compiled or by numpy.

    compiled: teleop_kernels (True, the default; its entries compiled or loaded before the
    first use) or the numpy reference (False). Joint vectors in model order (m, rad), tips
    in base_link (m), dt the control period (s).
    """

    def __init__(self, model: RobotModel, config: TeleopConfig, world: CollisionWorld,
                 dt: float, compiled: bool = True):
        self.model, self.config, self.dt = model, config, float(dt)
        self.compiled = bool(compiled)
        self.weights = np.asarray(config.velocity_limit, float) ** 2
        n = model.n_joints
        self.chain = np.ascontiguousarray(np.stack([model.dh_a, model.dh_d, model.dh_theta]),
                                          dtype=float)
        self.lim = np.empty((K.LIM_ROWS, n))
        self.lim[K.LIM_LOWER], self.lim[K.LIM_UPPER] = model.lower, model.upper
        self.lim[K.LIM_VEL] = config.velocity_limit * SAFETY
        self.lim[K.LIM_ACC] = config.acceleration_limit * dt * SAFETY
        self.lim[K.LIM_W] = self.weights
        self.par = np.zeros(K.PAR_SIZE)
        self.par[K.PAR_DT] = dt
        self.par[K.PAR_TIP_STEP] = config.max_tip_speed * dt * SAFETY
        self.par[K.PAR_PLAN_TOL], self.par[K.PAR_STOP] = PLAN_TOLERANCE, STOP_DISTANCE
        self.par[K.PAR_TIP_ACC], self.par[K.PAR_MARGIN] = config.tip_acceleration, config.margin
        # the longest braking sequence a passing velocity can need, and [q, q_c] before it
        cycles_to_stop = config.velocity_limit / (config.acceleration_limit * dt)
        rows = int(math.ceil(float(np.max(cycles_to_stop)))) + 3
        self.seq, self.tips_buf = np.empty((rows, n)), np.empty((rows, 3))
        self.info = np.empty(7)
        self.best_bufs = (np.empty_like(self.seq), np.empty(7), np.empty(5))
        self.goal_buf = np.zeros(3)
        # the last passing candidate with its clearance and tip, the last tip asked for (the
        # core never changes a setpoint array in place: identity names the configuration)
        self.known = (None, math.inf, None, None)
        self.recent = ()                # the last few passing candidates (known's)
        self.last_tip = (None, None, None, None)
        self.line = None                # the line whose anchor and direction are in par
        self.margin = config.margin     # the clearance the checks keep now (set_floor)
        self.others: CollisionWorld | None = None   # kept at the margin under a floor
        self.set_world(world)
        if self.compiled:
            K.wait_warm()

    def set_world(self, world: CollisionWorld) -> None:
        """Check clearance against `world` from now on (a compiled world for compiled)."""
        self.world = world
        self.par[K.PAR_OBSTACLES] = 1.0 if world.obstacles else 0.0
        # the last candidate's clearance was of the old world (its tips stay true)
        self.known = self.known[:1] + (math.nan,) + self.known[2:]
        if not self.compiled:
            return
        if world.kernel_arrays is None:
            raise ValueError('a compiled Checker needs a compiled CollisionWorld')
        self.lim[K.LIM_DISP] = world.displacement_weights
        self.world_args = world.kernel_arrays
        n, m, rows = self.model.n_joints, len(world.obstacles), len(self.seq)
        # clearance_rows' outputs (scratch) for a candidate's sequence and for one row
        self.scratch = (np.empty((rows, n + 1, 3)), np.empty((rows, n * m)),
                        np.empty((rows, n * m), dtype=np.uint8), np.empty(rows),
                        np.empty(rows, dtype=np.int64))
        self.clear_bufs = tuple(a[:1] for a in self.scratch)

    def set_floor(self, floor: float | None, others: CollisionWorld | None = None) -> None:
        """
        Keep min(margin, floor) (m) from now on, and the margin from `others`; None: the margin.

        The teleop core sets a floor while the links are inside the margin of some obstacles
        (a set that arrived or moved onto them): the kernels then check every obstacle
        against the floor, and `others` (a CollisionWorld of the obstacles the links were
        not inside, or None) is checked against the margin after them, look-ahead included.
        A line search then takes the general path (one kernel call per speed).
        """
        margin = self.config.margin if floor is None else min(self.config.margin, float(floor))
        self.others = others if floor is not None and others is not None and others.obstacles \
            else None
        if margin != self.margin:
            self.margin = margin
            self.par[K.PAR_MARGIN] = margin

    def _verify_numpy(self, q_c, q, qd, line) -> tuple[np.ndarray, str | None]:
        """verify_numpy at the current margin, then the margin from `others`."""
        plan, kind = verify_numpy(self.model, self.config, self.world, self.dt, q_c, q, qd,
                                  line, self.margin)
        if kind is None and not self._others_kept(np.vstack([q, q_c, plan])):
            return plan[:0], CLEARANCE
        return plan, kind

    def _others_kept(self, seq: np.ndarray) -> bool:
        """Tell whether [q, q_c, plan...] keep the margin (and look-ahead) from `others`."""
        if self.others is None:
            return True
        ahead = look_ahead(self.others, self.config, self.dt, seq[1] - seq[0])
        c = self.others.clearance(seq, cap=self.config.margin + ahead + 1e-3).distance
        return clearance_kept(c, self.config.margin, ahead)

    # --- kinematics --------------------------------------------------------------------------

    def tips(self, Q: np.ndarray) -> np.ndarray:
        """Return the tip positions of configurations Q (K, 6): (K, 3) m, base_link."""
        if not self.compiled:
            return tip_positions(self.model, Q)
        Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=float)
        out = np.empty((Q.shape[0], 3))
        K.tip_fk(self.chain, Q, out)
        return out

    def tip(self, q: np.ndarray) -> np.ndarray:
        """
        Return the tip position of one configuration q (6,): (3,) m, base_link.

        Compiled, a read-only array: that of the last passing candidate or of the last two
        calls when q is that very array (q never changed in place), else computed.
        """
        if not self.compiled:
            return tip_jacobian(self.model, q)[0]
        last = self.last_tip
        if q is last[0]:
            return last[1]
        if q is last[2]:
            return last[3]
        if q is self.known[0]:
            out = self.known[2]
        else:
            out = np.empty(3)
            K.tip_point(self.chain, q, out)
            out.flags.writeable = False
        self.last_tip = (q, out, last[0], last[1])
        return out

    def tip_velocity(self, q_prev: np.ndarray, q: np.ndarray) -> np.ndarray:
        """
        Return the tip velocity (3,) m/s of the step q_prev -> q over dt (base_link).

        tip_positions' arithmetic (the tip FK the step's report always used), compiled with
        the passing candidate's tip from its kernel call when q is that array.
        """
        if not self.compiled:
            tips = tip_positions(self.model, np.stack([q_prev, q]))
            return (tips[1] - tips[0]) / self.dt
        ends = []
        for c in (q_prev, q):
            hit = next((k[3] for k in self.recent if k[0] is c), None)
            ends.append(self.tips(c)[0] if hit is None else hit)
        return (ends[1] - ends[0]) / self.dt

    def project(self, q_seed: np.ndarray, p: np.ndarray, iterations: int = 8):
        """teleop_guide.project from q_seed onto tip p (m): q (6,), or None."""
        if not self.compiled:
            return project(self.model, q_seed, p, self.weights, iterations=iterations)
        q = np.empty(q_seed.size)
        ok = K.project_point(self.chain, self.lim, np.ascontiguousarray(q_seed, dtype=float),
                             np.ascontiguousarray(p, dtype=float), iterations, q)
        return q if ok else None

    def clearance(self, q: np.ndarray) -> float:
        """Return the exact clearance of one configuration, m (inf without obstacles)."""
        if not self.world.obstacles:
            return math.inf
        if not self.compiled:
            return float(self.world.clearance(q[None]).distance[0])
        if q is self.known[0] and not math.isnan(self.known[1]):
            return self.known[1]
        pts, exact, need, dist, arg = self.clear_bufs
        if clearance_kernels.clearance_rows(q.reshape(1, -1), *self.world_args, math.inf,
                                            -math.inf, pts, exact, need, dist, arg):
            return float(self.world.clearance(q[None]).distance[0])   # coal decides a pair
        return float(dist[0])

    # --- the checks --------------------------------------------------------------------------

    def verify(self, q_c: np.ndarray, q: np.ndarray, qd: np.ndarray,
               line) -> tuple[np.ndarray, str | None]:
        """
        Check sending q_c after q (velocity qd): (plan (n, 6), None) or (_, the failed kind).

        line: the tip line (`anchor`, `u`) the plan must keep, or None.
        """
        if not self.compiled:
            return self._verify_numpy(q_c, q, qd, line)
        self._set_line(line)
        code, n = K.verify(self.chain, self.lim, self.par, np.ascontiguousarray(q_c, float), q,
                           qd, *self.world_args, self.seq, self.tips_buf, self.info,
                           *self.scratch)
        return self._result(code, n, q_c, q)

    def try_point(self, q_seed: np.ndarray, p: np.ndarray, iterations: int, q: np.ndarray,
                  qd: np.ndarray, line):
        """
        Project q_seed onto tip p (m), then verify the result after q (velocity qd).

        (None, None, None) where the projection does not reach p, else (q_c, plan, kind) as
        verify gives them.
        """
        if not self.compiled:
            q_c = project(self.model, q_seed, p, self.weights, iterations=iterations)
            if q_c is None:
                return None, None, None
            return (q_c, *self._verify_numpy(q_c, q, qd, line))
        self._set_line(line)
        code, n = K.try_point(self.chain, self.lim, self.par, q_seed, p, iterations, q, qd,
                              *self.world_args, self.seq, self.tips_buf, self.info,
                              *self.scratch)
        if code < 0:
            return None, None, None
        q_c = self.seq[1].copy()
        plan, kind = self._result(code, n, q_c, q)
        return q_c, plan, kind

    def search_line(self, speeds, start: int, q: np.ndarray, qd: np.ndarray, line, goal,
                    to_goal: bool, family_first: bool, ik_arrays):
        """
        Run a cycle's speed search on a line without a guide in one call (compiled).

        From speeds[start] on (m/s; the ones before failed).

        teleop_motions.LineSearch.search's answer: None where the general path is needed
        (the caller then runs it), else (found, q_c, plan, point, landed, speed, failure kind,
        family): the last failed check's kind of the speeds from start before the best (None:
        none),
        found False where none passed. ik_arrays:
        IkSolver.fast_arguments() of the family IK.
        """
        if self.others is not None:
            return None                 # under a floor: each speed through _result's check
        self._set_line(line)
        along = line.parameter(goal) - line.s if to_goal else 0.0
        g = self.goal_buf           # a writable float64 copy: the types the kernel was made for
        if to_goal:
            g[:] = goal
        best, best_info, out = self.best_bufs
        status, n, failure, family = K.search_line(
            self.chain, self.lim, self.par, np.array(speeds, dtype=float), start, q, qd, line.s,
            along,
            g, to_goal, family_first, *ik_arrays, *self.world_args, self.seq, self.tips_buf,
            self.info, *self.scratch, best, best_info, out)
        if status == K.SEARCH_BAIL:
            return None
        kind = KINDS[failure] if failure >= 0 else None
        if status == K.SEARCH_NONE:
            return False, None, None, None, False, 0.0, kind, family
        q_c = best[1].copy()
        self._keep(self._known(q_c, best_info))
        return (True, q_c, best[2:n + 2].copy(), out[:3].copy(), bool(out[3]), float(out[4]),
                kind, family)

    def _keep(self, known: tuple) -> None:
        """Make `known` the last passing candidate; keep the last few for tip_velocity."""
        self.known = known
        self.recent = (known,) + self.recent[:3]

    @staticmethod
    def _known(q_c: np.ndarray, info: np.ndarray) -> tuple:
        """(q_c, clearance, tip, fk tip) of a passing candidate from its kernel info."""
        tip, fk = info[1:4].copy(), info[4:7].copy()
        tip.flags.writeable = fk.flags.writeable = False
        return q_c, float(info[0]), tip, fk

    def _set_line(self, line) -> None:
        if line is self.line:
            return                      # a Line's anchor and direction never change
        self.line = line
        par = self.par
        if line is None:
            par[K.PAR_LINE] = 0.0
        else:
            par[K.PAR_LINE] = 1.0
            par[K.PAR_ANCHOR:K.PAR_ANCHOR + 3] = line.anchor
            par[K.PAR_U:K.PAR_U + 3] = line.u

    def _result(self, code: int, n: int, q_c: np.ndarray, q: np.ndarray):
        """(plan, kind) of a kernel code; CODE_COAL: the clearance finished with coal."""
        if code == K.CODE_COAL:
            seq = self.seq[:n + 2]
            ahead = look_ahead(self.world, self.config, self.dt, q_c - q)
            c = self.world.clearance(seq, cap=self.margin + ahead + 1e-3).distance
            if not clearance_kept(c, self.margin, ahead) or not self._others_kept(seq):
                return self.seq[:0].copy(), CLEARANCE
            return self.seq[2:n + 2].copy(), None    # (info not written: nothing cached)
        if code != K.CODE_OK:
            return self.seq[:0].copy(), KINDS[code]
        if not self._others_kept(self.seq[:n + 2]):
            return self.seq[:0].copy(), CLEARANCE
        self._keep(self._known(q_c, self.info))
        return self.seq[2:n + 2].copy(), None
