"""
Redundancy guides of teleoperation (no rclpy).

Redundancy guides of teleoperation (no rclpy): which configuration the tip's straight line runs
through, where the nearest one will not do.

The tip line p(s) = anchor + s u (base_link, s in m) fixes the tip; the robot's six joints
leave a three-dimensional self-motion (the IK family's branch, elbows, mid-point height h
and insertion, and more). The teleop core normally takes the least-joint-time step
(`project` from the last setpoint). That fails in two places this module handles:

- the nearest configurations run into an obstacle while others on the same line keep the
  clearance (`plan_line_guide`: the IK family sampled along the line, the clearance-keeping
  candidates chained by dynamic programming at least joint time, the chain interpolated
  monotonically (PCHIP, pchip.py) and checked densely);
- the current family member ends at a joint limit while another one goes on
  (`transition_guide`: a straight joint line to that member, projected onto the tip line).

A guide is a seed path q_seed(s), s in [s0, s1]; a setpoint on it is `project(q_seed(s),
p(s))`: exact on the line (1e-12 m), inside the joint limits, next to the seed. Joint
vectors in model order (m, rad).
"""
from __future__ import annotations

import math

import numpy as np
from snake_kinematics import family_samples, solve, UnreachableError

from .collision import CollisionWorld
from .pchip import Pchip
from .tip_kinematics import tip_jacobian

#: m between the line samples of a planned guide
GUIDE_STEP = 4.5e-3
#: m of clearance the planned samples keep on top of the margin (room for the look-ahead)
GUIDE_SLACK = 1.5e-3
#: m between the dense checks of a planned guide
CHECK_STEP = 1e-3
#: m of line over which a setpoint off its guide is pulled back onto it
PULL_LENGTH = 2e-3
_H_SAMPLES = 10
_EASY = 0.2
_ROUNDS = 12


def project(model, q_seed: np.ndarray, p: np.ndarray, weights: np.ndarray,
            iterations: int = 8) -> np.ndarray | None:
    """
    Project q_seed onto tip p inside the joint limits.

    The configuration next to q_seed whose tip is p (m, base_link), inside the joint limits:
    Gauss-Newton with the joint-time metric (weights: v_max^2 per joint), joints pressed
    against a limit frozen (an active set). None where it does not reach p to 1e-12 m.
    """
    lo, hi = model.lower, model.upper
    q = np.minimum(np.maximum(q_seed, lo), hi)
    free = np.ones(q.size, bool)
    for _ in range(iterations):
        tip, J = tip_jacobian(model, q)
        err = p - tip
        if float(err @ err) < 1e-24:
            return q
        JW = J * np.where(free, weights, 0.0)
        try:
            dq = JW.T @ np.linalg.solve(JW @ J.T + 1e-12 * np.eye(3), err)
        except np.linalg.LinAlgError:
            return None
        q_new = q + dq
        out = (q_new < lo) | (q_new > hi)
        if out.any():
            free &= ~out
            if free.sum() < 3:
                return None
            q_new = np.minimum(np.maximum(q_new, lo), hi)
        q = q_new
    err = p - tip_jacobian(model, q)[0]
    return q if float(err @ err) < 1e-24 else None


class Guide:
    """
    A seed path q_seed(s) over the line parameter s.

    A seed path over the line parameter: q_seed(s) for s in [s0, s1] (m), the line's own key
    (what it was made for) and its kind ('planned' or 'transition').
    """

    def __init__(self, s: np.ndarray, Q: np.ndarray, key, kind: str):
        self.s0, self.s1, self.key, self.kind = float(s[0]), float(s[-1]), key, kind
        self._f = Pchip(s, Q) if len(s) > 2 else None
        self._s, self._Q = np.asarray(s, float), np.asarray(Q, float)

    def covers(self, s: float) -> bool:
        return self.s0 - 1e-12 <= s <= self.s1 + 1e-12

    def follow(self, q: np.ndarray, s: float, s_new: float) -> np.ndarray:
        """
        Return the seed of the step from q (at s) to s_new.

        The seed of the step from q (at s) to s_new: q moved on by the guide's own change,
        and pulled onto the guide over PULL_LENGTH of line (continuous in s_new: the step
        from q shrinks to nothing with s_new - s).
        """
        target = self.seed(s_new)
        base = q + (target - self.seed(s))
        k = min(1.0, abs(s_new - s) / PULL_LENGTH)
        return base + k * (target - base)

    def seeds(self, S: np.ndarray) -> np.ndarray:
        """seed() of many line parameters (K,) at once: (K, n)."""
        S = np.clip(np.asarray(S, float), self.s0, self.s1)
        if self._f is not None:
            return self._f(S)
        span = self.s1 - self.s0
        lam = np.zeros_like(S) if span <= 0.0 else (S - self.s0) / span
        return self._Q[0] + lam[:, None] * (self._Q[-1] - self._Q[0])

    def seed(self, s: float) -> np.ndarray:
        """Return the seed configuration at line parameter s (m), clamped into [s0, s1]."""
        s = min(max(s, self.s0), self.s1)
        if self._f is not None:
            return self._f(s)
        span = self.s1 - self.s0
        lam = 0.0 if span <= 0.0 else (s - self.s0) / span
        return self._Q[0] + lam * (self._Q[-1] - self._Q[0])


def _dense_ok(model, world: CollisionWorld, guide: Guide, anchor, u, weights, margin) -> float:
    """Return the first s where the guide fails (projection, limits, clearance), or inf."""
    n = max(2, int(math.ceil((guide.s1 - guide.s0) / CHECK_STEP)) + 1)
    S = np.linspace(guide.s0, guide.s1, n)
    Q = []
    for s, seed in zip(S, guide.seeds(S)):
        q = project(model, seed, anchor + s * u, weights)
        if q is None:
            return float(s)
        Q.append(q)
    Q = np.array(Q)
    step = np.max(np.abs(np.diff(Q, axis=0)) / np.sqrt(weights), axis=1)
    jump = np.nonzero(step > 0.5)[0]               # > 0.5 s of joint time per check: a jump
    if jump.size:
        return float(S[jump[0]])
    if world.obstacles:
        c = world.clearance(Q, cap=margin + 1e-3).distance
        bad = np.nonzero(c < margin)[0]
        if bad.size:
            return float(S[bad[0]])
    return math.inf


def plan_line_guide(model, world: CollisionWorld, q_start: np.ndarray, anchor: np.ndarray,
                    u: np.ndarray, s_start: float, s_goal: float, weights: np.ndarray, key,
                    max_tip_speed: float) -> Guide | None:
    """
    Plan a clearance-keeping guide along the line through the IK family.

    A clearance-keeping guide from q_start (tip at s_start) to s_goal along the line (the IK
    family sampled at q_start's insertion every GUIDE_STEP), or None if the sampled family has
    no chain that keeps margin + GUIDE_SLACK (then the line is blocked for this core: the
    caller moves in joint space or stops with the reason).
    """
    margin = world.margin
    length = s_goal - s_start
    if length <= 0.0:
        return None
    n = max(1, int(math.ceil(length / GUIDE_STEP)))
    S = np.linspace(s_start, s_goal, n + 1)
    layers, clear = [q_start[None, :]], [np.zeros(1)]
    for s in S[1:]:
        try:
            Q = family_samples(model, anchor + s * u, insertion=float(q_start[0]),
                               n_h=_H_SAMPLES).q
        except UnreachableError:
            return None
        if not len(Q):
            return None                          # no member at this insertion
        c = world.clearance(Q, cap=margin + 0.01).distance if world.obstacles else \
            np.full(len(Q), np.inf)
        keep = c >= margin + GUIDE_SLACK
        if not keep.any():
            return None
        layers.append(Q[keep])
        clear.append(c[keep])
    inv_v = 1.0 / np.sqrt(weights)
    banned: set = set()
    for _ in range(_ROUNDS):
        path = _chain(layers, clear, inv_v, S, max_tip_speed, margin, banned)
        if path is None:
            return None
        Q = np.array([layers[i][j] for i, j in enumerate(path)])
        guide = Guide(S, Q, key, 'planned')
        bad = _dense_ok(model, world, guide, anchor, u, weights, margin)
        if not math.isfinite(bad):
            return guide
        i = int(np.clip(np.searchsorted(S, bad), 1, n))
        banned.add((i, path[i - 1], path[i]))
    return None


def _chain(layers, clear, inv_v, S, cap, margin, banned):
    """
    Chain one candidate per layer by dynamic programming.

    Indices of one candidate per layer, least joint time (beyond what the cap takes anyway)
    plus a clearance penalty; `banned` edges (layer, from, to) excluded.
    """
    cost = np.zeros(1)
    back = []
    for i in range(1, len(layers)):
        A, B = layers[i - 1], layers[i]
        t = np.max(np.abs(B[None, :, :] - A[:, None, :]) * inv_v, axis=2)   # (|A|, |B|)
        ds = (S[i] - S[i - 1]) / cap
        # joints fast beyond a fifth of their limit at the capped tip speed brake too long to
        # keep a stop on the line (the core's verified stop): they are what slows the tip
        edge = t + 4.0 * np.maximum(t - _EASY * ds, 0.0)
        for (k, a, b) in banned:
            if k == i:
                edge[a, b] = np.inf
        total = cost[:, None] + edge
        arg = np.argmin(total, axis=0)
        cost = total[arg, np.arange(B.shape[0])]
        cost = cost + 0.05 * np.maximum(0.0, 1.0 - (clear[i] - margin) / 0.01)
        back.append(arg)
    if not np.isfinite(cost).any():
        return None
    j = int(np.argmin(cost))
    path = [j]
    for arg in reversed(back):
        j = int(arg[j])
        path.append(j)
    return path[::-1]


def transition_guide(model, world: CollisionWorld, q: np.ndarray, anchor: np.ndarray,
                     u: np.ndarray, s: float, weights: np.ndarray, key,
                     aheads=(5e-4, 2e-3, 5e-3)) -> Guide | None:
    """
    Make a guide to another IK family member where the member of q ends.

    Where the member of q ends at a joint limit: a straight joint line from q to another member
    a little further on the line (the IK family's member nearest to q there), projected onto
    the line; None if no such transition keeps the limits and clearance.
    """
    for ahead in aheads:
        p = anchor + (s + ahead) * u
        try:
            q_b = solve(model, p, seed=q).q
        except UnreachableError:
            continue
        guide = Guide(np.array([s, s + ahead]), np.stack([q, q_b]), key, 'transition')
        if not math.isfinite(_dense_ok(model, world, guide, anchor, u, weights, world.margin)):
            return guide
    return None


def nearest_chain_clear(model, world: CollisionWorld, q: np.ndarray, anchor: np.ndarray,
                        u: np.ndarray, s_start: float, s_goal: float, weights: np.ndarray) -> bool:
    """
    Check the least-joint-time chain along the line for clearance.

    Whether the least-joint-time chain from q along the line (what the core follows without a
    guide), sampled every GUIDE_STEP, keeps margin + GUIDE_SLACK; no obstacles: True.
    """
    if not world.obstacles:
        return True
    n = max(1, int(math.ceil((s_goal - s_start) / GUIDE_STEP)))
    Q = []
    for s in np.linspace(s_start, s_goal, n + 1)[1:]:
        p = anchor + s * u
        q_next = project(model, q, p, weights)
        if q_next is None:
            try:
                q_next = solve(model, p, seed=q).q
            except UnreachableError:
                return False
        q = q_next
        Q.append(q)
    c = world.clearance(np.array(Q), cap=world.margin + GUIDE_SLACK + 1e-3).distance
    return bool(np.all(c >= world.margin + GUIDE_SLACK))
