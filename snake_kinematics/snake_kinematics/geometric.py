"""Exact geometric inverse kinematics of the P5R snake robot over its whole redundancy family.

The construction is the paper's Section 3.2.1 as written in ROBOT.md, done exactly:

1. the insertion joint holds a value d (held, or free inside its range);
2. the plane angle phi = atan2(y, x) (branch +1) or atan2(-y, -x) (branch -1) puts the
   target in the operational plane, where its coordinates are (r, z) with r = branch * rho;
3. in that plane the four bend links start at P_R2 = (a_2, d_1 + d) and must reach
   P_T = (r, z); D = |P_T - P_R2| is the chord;
4. the mid-point P_R4 lies on the perpendicular bisector of the chord at signed height h
   (positive to the left of P_R2 -> P_T, i.e. towards the chord direction turned by +90 deg);
   each half P_R2 -> P_R4 and P_R4 -> P_T is an isosceles triangle of two links whose apex
   (P_R3, P_R5) lies on the side given by the elbow sign e1, e2 (+1: left of the half's base);
5. the bend angles are the turning angles between consecutive link directions.

In closed form, with alpha = atan2(h, D/2), s = sqrt(D^2/4 + h^2) (half base),
beta = acos(s / (2 L)) and gamma the chord's direction in the plane:

    theta_1 = gamma + alpha + e1*beta      theta_2 = -2*e1*beta
    theta_3 = -2*alpha + (e1 + e2)*beta    theta_4 = -2*e2*beta

Every member (branch, e1, e2, h, d) with D <= 4L and |h| <= sqrt(4L^2 - D^2/4) reaches the
target exactly (rounding only, ~1e-16 m). Which h keep every bend inside its limits is found
analytically: each limit crossing theta_k(h) = bound is a closed-form root (the theta_1 and
theta_3 equations reduce to cos(2*alpha - c) = D/(2L) - cos(c)), so the admissible h-set is
a union of closed intervals between those roots.

Public API (stable names; units SI, joint vectors ordered as `model.joint_names`):

- `ik_family(model, target, insertion=None) -> IkFamily`
- `configuration(model, target, branch, elbows, h, insertion) -> q (6,)`
- `solve(model, target, seed=None, weights=None, score=None, insertion=None) -> IkSolution`
- `solve_batch(model, targets (N, 3), seeds=None, ...) -> BatchSolution`
- `UnreachableError(ValueError)` with `.reason`, `.distance_to_workspace_m`, `.nearest_point`

No rclpy here (ROS-free core).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import itemgetter
from typing import Callable, NamedTuple, Sequence

import numpy as np

__all__ = [
    'UnreachableError', 'REASONS', 'FamilyMember', 'FamilySamples', 'IkFamily', 'IkSolution',
    'BatchSolution', 'ik_family', 'configuration', 'solve', 'solve_batch', 'default_weights',
    'chain_of', 'GeometricChain',
]

#: Machine-readable failure reasons of `UnreachableError.reason`.
REASONS = ('out_of_reach', 'inside_core', 'joint_limits', 'non_finite', 'bad_shape')

_TWO_PI = 2.0 * math.pi
# A half whose base is within 1e-14 of its two links' length is straight (beta = 0): acos
# near 1 would turn rounding into ~1e-8 rad of spurious bend; the tip moves < 2e-15 m.
_C_STRAIGHT = 1.0 - 1e-14
_LIMIT_SNAP = 1e-9   # rad: rounding at an interval end is snapped onto the limit


class UnreachableError(ValueError):
    """No in-limit configuration reaches the target (or the target is not a finite 3-vector).

    reason: one of REASONS —
        'out_of_reach'  farther than the four bend links (4 L) from every P_R2;
        'inside_core'   closer to P_R2 than the folded chain can come within the bend limits;
        'joint_limits'  within reach, but every configuration reaching it violates a limit;
        'non_finite'    NaN or infinite coordinates;
        'bad_shape'     not a 3-vector.
    distance_to_workspace_m: distance (m) from the target to the nearest point the robot
        reaches within its limits (nan for 'non_finite' / 'bad_shape').
    nearest_point: (3,) that nearest reachable point in base_link (None for bad input).
    nearest_q: (6,) an in-limit configuration reaching nearest_point (None for bad input).
    """

    def __init__(self, reason: str, message: str, distance_to_workspace_m: float = math.nan,
                 nearest_point: np.ndarray | None = None, nearest_q: np.ndarray | None = None):
        super().__init__(message)
        if reason not in REASONS:
            raise ValueError(f'unknown reason {reason!r}')
        self.reason = reason
        self.distance_to_workspace_m = float(distance_to_workspace_m)
        self.nearest_point = None if nearest_point is None else np.array(nearest_point, dtype=float)
        self.nearest_q = None if nearest_q is None else np.array(nearest_q, dtype=float)


# --------------------------------------------------------------------------------------------
# The chain's numbers, read once from the RobotModel (never repeated here)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GeometricChain:
    """What the construction needs from the model, as plain floats (checked to fit it).

    z0: d of joint 1 at q1 = 0 (m); a2: length of link 2 (m); L: each bend link (m);
    d_lo, d_hi: insertion range (m); phi_lo, phi_hi: plane-angle limits (rad, DH angle);
    off: DH theta offsets of joints 2..6 (joint value = DH angle - offset);
    bend_lo, bend_hi: (4,) bend limits as DH angles (rad); core_radius: the least distance
    from P_R2 the folded bend chain reaches within limits (m).
    """

    z0: float
    a2: float
    L: float
    d_lo: float
    d_hi: float
    phi_lo: float
    phi_hi: float
    off: tuple
    bend_lo: tuple
    bend_hi: tuple
    core_radius: float
    home: tuple = field(repr=False)
    lower: np.ndarray = field(repr=False)
    upper: np.ndarray = field(repr=False)

    @property
    def reach(self) -> float:
        return 4.0 * self.L


_CHAINS: dict[int, tuple[object, GeometricChain]] = {}


def chain_of(model) -> GeometricChain:
    """The GeometricChain of a RobotModel (cached per model object); raises ValueError if the
    model is not a prismatic + plane + four equal parallel bends chain."""
    hit = _CHAINS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    chain = _build_chain(model)
    _CHAINS[id(model)] = (model, chain)
    return chain


def _build_chain(model) -> GeometricChain:
    types = tuple(model.joint_types)
    if types != ('prismatic',) + ('revolute',) * 5:
        raise ValueError(f'geometric IK needs a prismatic joint and five revolute joints, got {types}')
    a, d, alpha, theta = (np.asarray(v, dtype=float) for v in
                          (model.dh_a, model.dh_d, model.dh_alpha, model.dh_theta))
    L = float(a[2])
    if not (abs(a[0]) < 1e-15 and abs(alpha[0]) < 1e-15 and abs(theta[0]) < 1e-15
            and abs(alpha[1] - math.pi / 2) < 1e-12 and np.all(np.abs(alpha[2:]) < 1e-12)
            and np.all(np.abs(d[1:]) < 1e-15) and np.all(np.abs(a[2:] - L) < 1e-15) and L > 0):
        raise ValueError('geometric IK needs the ROBOT.md DH layout: a1 = 0, alpha2 = pi/2, '
                         'four equal bend links with alpha = 0 and d = 0')
    lo, hi = np.asarray(model.lower, float), np.asarray(model.upper, float)
    off = tuple(float(t) for t in theta[1:])
    bend_lo = tuple(float(lo[k] + theta[k]) for k in range(2, 6))
    bend_hi = tuple(float(hi[k] + theta[k]) for k in range(2, 6))
    core = _core_radius(L, bend_lo[1:], bend_hi[1:])
    return GeometricChain(z0=float(d[0]), a2=float(a[1]), L=L, d_lo=float(lo[0]), d_hi=float(hi[0]),
                          phi_lo=float(lo[1] + theta[1]), phi_hi=float(hi[1] + theta[1]), off=off,
                          bend_lo=bend_lo, bend_hi=bend_hi, core_radius=core,
                          home=tuple(float(v) for v in np.clip(np.zeros(6), lo, hi)),
                          lower=lo.copy(), upper=hi.copy())


def _core_radius(L: float, lo: Sequence[float], hi: Sequence[float]) -> float:
    """Least |tip - P_R2| of four links of length L whose last three turning angles stay in
    [lo, hi] (theta_1 only rotates the chain). Zero when the chain can fold onto P_R2."""
    g = [np.linspace(lo[k], hi[k], 61) for k in range(3)]
    t2, t3, t4 = np.meshgrid(*g, indexing='ij')

    def dist(t2, t3, t4):
        c1 = t2
        c2 = t2 + t3
        c3 = c2 + t4
        x = 1 + np.cos(c1) + np.cos(c2) + np.cos(c3)
        y = np.sin(c1) + np.sin(c2) + np.sin(c3)
        return L * np.hypot(x, y)

    v = dist(t2, t3, t4)
    k = np.unravel_index(np.argmin(v), v.shape)
    best = np.array([t2[k], t3[k], t4[k]])
    step = np.array([(hi[j] - lo[j]) / 60 for j in range(3)])
    for _ in range(40):   # pattern search refinement inside the box
        improved = False
        for j in range(3):
            for sgn in (1, -1):
                cand = best.copy()
                cand[j] = min(max(cand[j] + sgn * step[j], lo[j]), hi[j])
                if dist(*cand) < dist(*best):
                    best, improved = cand, True
        if not improved:
            step /= 2
    r = float(dist(*best))
    return 0.0 if r < 1e-9 else r


def default_weights(model) -> np.ndarray:
    """Default joint-distance weights: 1 / v_max^2 per joint, so that the weighted distance
    sum_k w_k (q_k - seed_k)^2 is the squared time each joint needs at full speed (s^2)."""
    return 1.0 / np.asarray(model.velocity_limit, dtype=float) ** 2


# --------------------------------------------------------------------------------------------
# Value types
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FamilyMember:
    """One admissible member of the family: branch (+1/-1), elbows (e1, e2), insertion (m),
    and the closed h-intervals (m) on which every joint is inside its limits.

    phi: the plane joint value of this branch (rad); D: chord |P_R2 P_T| (m);
    gamma: chord direction in the plane (rad); h_max: |h| bound from geometry alone (m).
    """

    branch: int
    elbows: tuple[int, int]
    insertion: float
    intervals: tuple[tuple[float, float], ...]
    phi: float
    D: float
    gamma: float
    h_max: float

    @property
    def h_length(self) -> float:
        """Total length of the admissible h-set (m)."""
        return float(sum(hi - lo for lo, hi in self.intervals))


class FamilySamples(NamedTuple):
    """Configurations sampled across a family, one row each: q (K, 6) ordered as
    model.joint_names, branch (K,), elbows (K, 2), h (K,) m, insertion (K,) m, and member (K,)
    the index of the row's member in IkFamily.members."""

    q: np.ndarray
    branch: np.ndarray
    elbows: np.ndarray
    h: np.ndarray
    insertion: np.ndarray
    member: np.ndarray


@dataclass(frozen=True)
class IkFamily:
    """Every admissible (branch, elbows, insertion, h-interval) for one target.

    target: (3,) base_link (m); insertions: the insertion values the family was built at
    (the held value, or a grid over the range when insertion is free); members: the
    admissible members (empty tuple if none is inside the limits).
    """

    model: object = field(repr=False)
    target: np.ndarray
    insertions: tuple[float, ...]
    members: tuple[FamilyMember, ...]

    def __len__(self) -> int:
        return len(self.members)

    def __bool__(self) -> bool:
        return bool(self.members)

    def configurations(self, n_h: int = 16) -> FamilySamples:
        """Configurations sampled across all members and intervals: each interval gets
        max(2, round(n_h * its share of the member's admissible length)) equally spaced h
        values including both ends (an interval of zero length gets one). Every row is
        exact (reaches the target) and within the joint limits."""
        rows_b, rows_e, rows_h, rows_d, rows_m = [], [], [], [], []
        for m_index, m in enumerate(self.members):
            total = m.h_length
            for lo, hi in m.intervals:
                if hi - lo <= 0.0:
                    hs = np.array([lo])
                else:
                    k = max(2, int(round(n_h * (hi - lo) / total))) if total > 0 else 2
                    hs = np.linspace(lo, hi, k)
                rows_h.append(hs)
                rows_b.append(np.full(hs.size, m.branch))
                rows_e.append(np.tile(m.elbows, (hs.size, 1)))
                rows_d.append(np.full(hs.size, m.insertion))
                rows_m.append(np.full(hs.size, m_index))
        if not rows_h:
            z = np.zeros(0)
            return FamilySamples(np.zeros((0, 6)), z.astype(int), np.zeros((0, 2), int), z, z, z.astype(int))
        h = np.concatenate(rows_h)
        branch = np.concatenate(rows_b).astype(int)
        elbows = np.concatenate(rows_e).astype(int)
        ins = np.concatenate(rows_d)
        member = np.concatenate(rows_m).astype(int)
        q = _configurations_vec(chain_of(self.model), np.broadcast_to(self.target, (h.size, 3)),
                                branch, elbows[:, 0], elbows[:, 1], h, ins)
        return FamilySamples(q, branch, elbows, h, ins, member)


@dataclass(frozen=True)
class IkSolution:
    """One IK answer. q (6,) ordered as model.joint_names; branch, elbows, h (m) and
    insertion (m) name its family member; error_m = |FK(q) - target| (m); method
    'geometric' (a family member) or 'dls' (damped-least-squares refinement, used only when
    no family member is inside the limits; then h is nan); cost the policy's objective."""

    q: np.ndarray
    branch: int
    elbows: tuple[int, int]
    h: float
    insertion: float
    error_m: float
    method: str = 'geometric'
    cost: float = 0.0


class BatchSolution(NamedTuple):
    """solve_batch's answer, row i for target i: q (N, 6), branch (N,), elbows (N, 2),
    h (N,), insertion (N,), error_m (N,), method (N,) str, ok (N,) bool; errors (N,) holds
    the UnreachableError of a failed row (None where ok)."""

    q: np.ndarray
    branch: np.ndarray
    elbows: np.ndarray
    h: np.ndarray
    insertion: np.ndarray
    error_m: np.ndarray
    method: np.ndarray
    ok: np.ndarray
    errors: list


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------

def _check_target(target) -> tuple[float, float, float]:
    if type(target) in (tuple, list) and len(target) == 3:
        try:
            x, y, z = float(target[0]), float(target[1]), float(target[2])
        except (TypeError, ValueError):
            raise UnreachableError('bad_shape', f'target {target!r} is not a 3-vector of numbers') from None
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise UnreachableError('non_finite', f'target {[x, y, z]} has NaN or infinite coordinates')
        return x, y, z
    if isinstance(target, np.ndarray) and target.shape == (3,) and target.dtype.kind in 'fiu':
        return _check_target(target.tolist())
    try:
        p = np.asarray(target, dtype=float)
    except (TypeError, ValueError):
        raise UnreachableError('bad_shape', f'target {target!r} is not a 3-vector of numbers') from None
    if p.shape != (3,):
        raise UnreachableError('bad_shape', f'target must be a 3-vector (x, y, z) in metres; got shape {p.shape}')
    x, y, z = float(p[0]), float(p[1]), float(p[2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise UnreachableError('non_finite', f'target {[x, y, z]} has NaN or infinite coordinates')
    return x, y, z


def _check_insertion(ch: GeometricChain, insertion) -> float | None:
    if insertion is None:
        return None
    d = float(insertion)
    if not math.isfinite(d) or d < ch.d_lo - 1e-15 or d > ch.d_hi + 1e-15:
        raise ValueError(f'insertion {d!r} m is outside its range [{ch.d_lo}, {ch.d_hi}] m')
    return min(max(d, ch.d_lo), ch.d_hi)


_GRIDS: dict[tuple, tuple[float, ...]] = {}


def _insertion_grid(ch: GeometricChain, n: int = 5) -> tuple[float, ...]:
    """n equally spaced insertions over the range (m), cached per (range, n)."""
    key = (ch.d_lo, ch.d_hi, n)
    grid = _GRIDS.get(key)
    if grid is None:
        grid = (ch.d_lo,) if ch.d_hi - ch.d_lo <= 0 else tuple(float(v) for v in np.linspace(ch.d_lo, ch.d_hi, n))
        _GRIDS[key] = grid
    return grid


# --------------------------------------------------------------------------------------------
# The construction (scalar)
# --------------------------------------------------------------------------------------------

def _wrap(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    a = math.fmod(a + math.pi, _TWO_PI)
    if a <= 0.0:
        a += _TWO_PI
    return a - math.pi


def _phi_of(ch: GeometricChain, x: float, y: float, branch: int, phi_hint: float = 0.0) -> float | None:
    """Plane angle of a branch (DH angle), or None if outside the plane joint's limits.
    On the insertion axis (x = y = 0) the plane angle is free: phi_hint is used."""
    if x == 0.0 and y == 0.0:
        phi = phi_hint if branch > 0 else _wrap(phi_hint + math.pi)
    else:
        phi = math.atan2(y, x) if branch > 0 else math.atan2(-y, -x)
    if phi < ch.phi_lo or phi > ch.phi_hi:
        # an angle at exactly +-pi may be representable at the other end
        alt = phi - _TWO_PI if phi > 0 else phi + _TWO_PI
        if ch.phi_lo <= alt <= ch.phi_hi:
            return alt
        return None
    if abs(abs(phi) - math.pi) < 1e-15:   # +pi and -pi are the same plane: stay near the hint
        alt = -phi
        if ch.phi_lo <= alt <= ch.phi_hi and abs(alt - phi_hint) < abs(phi - phi_hint):
            return alt
    return phi


def _chord(ch: GeometricChain, x: float, y: float, z: float, branch: int, d: float):
    """(D, gamma, cr, cz): chord from P_R2 to the in-plane target for a branch and insertion."""
    r = math.hypot(x, y) * branch
    cr = r - ch.a2
    cz = z - ch.z0 - d
    D = math.hypot(cr, cz)
    gamma = math.atan2(cz, cr) if D > 0.0 else 0.0
    return D, gamma, cr, cz


def _angles(ch: GeometricChain, D: float, gamma: float, e1: int, e2: int, h: float):
    """Bend angles (DH angles theta_1..theta_4) of a member at height h, or None if |h| is
    beyond the geometric range (a half longer than its two links)."""
    hd = 0.5 * D
    s = math.hypot(hd, h)
    c = s / (2.0 * ch.L)
    if c > _C_STRAIGHT:
        if c > 1.0 + 1e-12:
            return None
        c = 1.0
    beta = math.acos(c)
    al = math.atan2(h, hd)
    t1 = _wrap(gamma + al + e1 * beta)
    return t1, -2.0 * e1 * beta, -2.0 * al + (e1 + e2) * beta, -2.0 * e2 * beta


def _in_bend_limits(ch: GeometricChain, t) -> bool:
    lo, hi = ch.bend_lo, ch.bend_hi
    return (lo[0] <= t[0] <= hi[0] and lo[1] <= t[1] <= hi[1]
            and lo[2] <= t[2] <= hi[2] and lo[3] <= t[3] <= hi[3])


def _snap(ch: GeometricChain, t) -> tuple | None:
    """Angles snapped onto a limit when rounding put them outside by < _LIMIT_SNAP; None if
    outside by more."""
    out = []
    for k in range(4):
        v = t[k]
        lo, hi = ch.bend_lo[k], ch.bend_hi[k]
        if v < lo:
            if v < lo - _LIMIT_SNAP:
                return None
            v = lo
        elif v > hi:
            if v > hi + _LIMIT_SNAP:
                return None
            v = hi
        out.append(v)
    return tuple(out)


def _q_of(ch: GeometricChain, d: float, phi: float, t) -> np.ndarray:
    off = ch.off
    return np.array([d, phi - off[0], t[0] - off[1], t[1] - off[2], t[2] - off[3], t[3] - off[4]])


def _h_max(ch: GeometricChain, D: float) -> float:
    v = 4.0 * ch.L * ch.L - 0.25 * D * D
    return math.sqrt(v) if v > 0.0 else 0.0


def _alpha_roots(D: float, L: float, c: float, out: list, hmax: float) -> None:
    """h where cos(alpha) cos(alpha - c) = D / (4L), alpha = atan2(h, D/2) in (-pi/2, pi/2)."""
    k = D / (2.0 * L) - math.cos(c)
    if k < -1.0 - 1e-12 or k > 1.0 + 1e-12:
        return
    a = math.acos(min(1.0, max(-1.0, k)))
    for base in (c + a, c - a):
        for m in (-2, -1, 0, 1, 2):
            two_al = base + m * _TWO_PI
            if -math.pi < two_al < math.pi:
                h = 0.5 * D * math.tan(0.5 * two_al)
                if -hmax <= h <= hmax:
                    out.append(h)


def _beta_roots_h(D: float, L: float, beta: float, out: list, hmax: float) -> None:
    """h where the half-angle beta takes a given value (both signs of h)."""
    if not (0.0 <= beta <= 0.5 * math.pi):
        return
    s = 2.0 * L * math.cos(beta)
    v = s * s - 0.25 * D * D
    if v >= 0.0:
        h = math.sqrt(v)
        if h <= hmax:
            out.append(h)
            out.append(-h)


def _member_intervals(ch: GeometricChain, D: float, gamma: float, e1: int, e2: int) -> tuple:
    """Closed h-intervals on which all four bends are inside their limits (analytic roots,
    each sub-interval between consecutive roots classified at its mid-point)."""
    L = ch.L
    if D > 4.0 * L * (1 + 1e-15):
        return ()
    hmax = _h_max(ch, D)
    pts = [-hmax, hmax, 0.0]
    lo, hi = ch.bend_lo, ch.bend_hi
    degenerate = D < 1e-9
    for b in (lo[1], hi[1]):                      # theta_2 = -2 e1 beta
        _beta_roots_h(D, L, -e1 * b / 2.0, pts, hmax)
    for b in (lo[3], hi[3]):                      # theta_4 = -2 e2 beta
        _beta_roots_h(D, L, -e2 * b / 2.0, pts, hmax)
    if degenerate:
        # alpha = +-pi/2 on either side of h = 0: theta_1, theta_3 are functions of beta alone
        for sgn in (1.0, -1.0):
            al = sgn * math.pi / 2
            for b in (lo[0], hi[0]):
                for m in (-1, 0, 1):
                    _beta_roots_h(D, L, e1 * (b - gamma - al + m * _TWO_PI), pts, hmax)
            if e1 + e2 != 0:
                for b in (lo[2], hi[2]):
                    _beta_roots_h(D, L, (b + 2 * al) / (e1 + e2), pts, hmax)
    else:
        for b in (lo[2], hi[2]):                  # theta_3
            if e1 != e2:
                al = -b / 2.0
                if abs(al) < math.pi / 2:
                    h = 0.5 * D * math.tan(al)
                    if -hmax <= h <= hmax:
                        pts.append(h)
            else:                                 # e*beta - alpha = b/2
                _alpha_roots(D, L, -b / 2.0, pts, hmax)
        for b in (lo[0], hi[0]):                  # theta_1 = gamma + alpha + e1 beta (mod 2 pi)
            _alpha_roots(D, L, b - gamma, pts, hmax)
    pts = sorted(set(pts))
    intervals: list[list[float]] = []
    n = len(pts)
    if n == 1:
        t = _angles(ch, D, gamma, e1, e2, pts[0])
        return ((pts[0], pts[0]),) if t is not None and _in_bend_limits(ch, t) else ()
    for i in range(n - 1):
        a, b = pts[i], pts[i + 1]
        if b - a < 1e-15:
            continue
        t = _angles(ch, D, gamma, e1, e2, 0.5 * (a + b))
        if t is not None and _in_bend_limits(ch, t):
            if intervals and abs(intervals[-1][1] - a) <= 1e-15:
                intervals[-1][1] = b
            else:
                intervals.append([a, b])
    return tuple((a, b) for a, b in intervals)


# --------------------------------------------------------------------------------------------
# Public: family and one member
# --------------------------------------------------------------------------------------------

def ik_family(model, target, insertion: float | None = None, n_insertion: int = 5) -> IkFamily:
    """The admissible family for `target` (3,) in base_link (m).

    Each member is (branch +1/-1, elbows (e1, e2) in {+1, -1}^2, insertion (m)) with the
    closed h-intervals (m) on which every joint is inside its limits, found from closed-form
    limit crossings (see the module docstring). insertion: a float holds the insertion
    joint there; None builds the family at `n_insertion` equally spaced insertion values
    over its range. Members without any admissible h are left out, so an empty family means
    no member of the construction is inside the limits at those insertions.
    Raises UnreachableError('bad_shape' / 'non_finite') for a bad target.
    """
    ch = chain_of(model)
    x, y, z = _check_target(target)
    held = _check_insertion(ch, insertion)
    ds = (held,) if held is not None else _insertion_grid(ch, n_insertion)
    members = []
    for d in ds:
        for branch in (1, -1):
            phi = _phi_of(ch, x, y, branch)
            if phi is None:
                continue
            D, gamma, _, _ = _chord(ch, x, y, z, branch, d)
            if D > ch.reach * (1 + 1e-15):
                continue
            hmax = _h_max(ch, D)
            for e1, e2 in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                iv = _member_intervals(ch, D, gamma, e1, e2)
                if iv:
                    members.append(FamilyMember(branch, (e1, e2), d, iv, phi, D, gamma, hmax))
    return IkFamily(model=model, target=np.array([x, y, z]), insertions=tuple(ds), members=tuple(members))


def configuration(model, target, branch: int, elbows: Sequence[int], h: float,
                  insertion: float) -> np.ndarray:
    """q (6,) of one member at height h (m): exact for the target, NOT checked against the
    bend limits (use `model.within_limits(q)` or pick h inside the member's intervals).
    Raises UnreachableError('out_of_reach') if the chord is longer than 4L or |h| exceeds
    sqrt(4L^2 - D^2/4), ValueError for a bad branch, elbow or insertion."""
    ch = chain_of(model)
    x, y, z = _check_target(target)
    if branch not in (1, -1) or len(elbows) != 2 or any(e not in (1, -1) for e in elbows):
        raise ValueError(f'branch must be +1 or -1 and elbows two of +1/-1; got {branch}, {elbows}')
    d = _check_insertion(ch, insertion)
    phi = _phi_of(ch, x, y, branch)
    if phi is None:
        raise UnreachableError('joint_limits', f'branch {branch} needs a plane angle outside its limits')
    D, gamma, _, _ = _chord(ch, x, y, z, branch, d)
    if D > ch.reach * (1 + 1e-15):
        raise UnreachableError('out_of_reach', f'chord {D:.6g} m is longer than the four bend links ({ch.reach} m)',
                               *_nearest_outside(ch, x, y, z))
    t = _angles(ch, D, gamma, int(elbows[0]), int(elbows[1]), float(h))
    if t is None:
        raise UnreachableError('out_of_reach', f'|h| = {abs(h):.6g} m exceeds {_h_max(ch, D):.6g} m for this target')
    return _q_of(ch, d, phi, t)


# --------------------------------------------------------------------------------------------
# Vectorised construction (numpy)
# --------------------------------------------------------------------------------------------

def _wrap_vec(a):
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def _configurations_vec(ch: GeometricChain, targets, branch, e1, e2, h, d) -> np.ndarray:
    """q (N, 6) for N member rows (no limit check; |h| beyond the range is clipped)."""
    targets = np.asarray(targets, float)
    x, y, z = targets[:, 0], targets[:, 1], targets[:, 2]
    branch = np.asarray(branch, float)
    e1 = np.asarray(e1, float)
    e2 = np.asarray(e2, float)
    h = np.asarray(h, float)
    d = np.asarray(d, float)
    axis = (x == 0) & (y == 0)
    phi = np.where(branch > 0, np.arctan2(y, x), np.arctan2(-y, -x))
    phi = np.where(axis & (branch < 0), np.pi, np.where(axis, 0.0, phi))
    r = np.hypot(x, y) * branch
    cr = r - ch.a2
    cz = z - ch.z0 - d
    D = np.hypot(cr, cz)
    gamma = np.where(D > 0, np.arctan2(cz, cr), 0.0)
    hd = 0.5 * D
    s = np.hypot(hd, h)
    c = s / (2 * ch.L)
    beta = np.arccos(np.where(c > _C_STRAIGHT, 1.0, c))
    al = np.arctan2(h, hd)
    t = np.empty((h.size, 4))
    t[:, 0] = _wrap_vec(gamma + al + e1 * beta)
    t[:, 1] = -2 * e1 * beta
    t[:, 2] = -2 * al + (e1 + e2) * beta
    t[:, 3] = -2 * e2 * beta
    lo, hi = np.array(ch.bend_lo), np.array(ch.bend_hi)
    snap = (t >= lo - _LIMIT_SNAP) & (t <= hi + _LIMIT_SNAP)
    t = np.where(snap, np.clip(t, lo, hi), t)
    off = np.array(ch.off)
    q = np.empty((h.size, 6))
    q[:, 0] = d
    q[:, 1] = phi - off[0]
    q[:, 2:] = t - off[1:]
    return q


# --------------------------------------------------------------------------------------------
# Forward kinematics of the chain (scalar, for the reported error)
# --------------------------------------------------------------------------------------------

def _tip(ch: GeometricChain, q) -> tuple[float, float, float]:
    off = ch.off
    phi = q[1] + off[0]
    psi = 0.0
    r = ch.a2
    zz = ch.z0 + q[0]
    L = ch.L
    for k in range(4):
        psi += q[2 + k] + off[1 + k]
        r += L * math.cos(psi)
        zz += L * math.sin(psi)
    return r * math.cos(phi), r * math.sin(phi), zz


def _error(ch: GeometricChain, q, x: float, y: float, z: float) -> float:
    px, py, pz = _tip(ch, q)
    return math.sqrt((px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2)


# --------------------------------------------------------------------------------------------
# Unreachable targets: distance and nearest reachable point
# --------------------------------------------------------------------------------------------

def _stretched_q(ch: GeometricChain, phi: float, d: float, gamma: float) -> np.ndarray:
    return _q_of(ch, d, phi, (gamma, 0.0, 0.0, 0.0))


def _nearest_outside(ch: GeometricChain, x: float, y: float, z: float, held: float | None = None):
    """(distance, nearest point, q) for a target beyond 4L of every P_R2: the stretched chain
    pointing at it from the nearest P_R2 (branch +1, insertion clipped to the target height
    or held)."""
    d = held if held is not None else min(max(z - ch.z0, ch.d_lo), ch.d_hi)
    phi = _phi_of(ch, x, y, 1) if (x or y) else 0.0
    if phi is None:
        phi = 0.0
    D, gamma, cr, cz = _chord(ch, x, y, z, 1, d)
    q = _stretched_q(ch, phi, d, gamma)
    p = np.array(_tip(ch, q))
    return float(np.linalg.norm(p - np.array([x, y, z]))), p, q


def _min_chord(ch: GeometricChain, x: float, y: float, z: float, held: float | None = None) -> float:
    d = held if held is not None else min(max(z - ch.z0, ch.d_lo), ch.d_hi)
    return _chord(ch, x, y, z, 1, d)[0]


def _classify_unreachable(model, ch: GeometricChain, x, y, z, seed_q, held=None) -> UnreachableError:
    """The error for a target that no in-limit family member reaches (after the DLS fallback
    failed too): out of reach, inside the core, or blocked by the joint limits."""
    Dmin = _min_chord(ch, x, y, z, held)
    if Dmin > ch.reach:
        dist, p, q = _nearest_outside(ch, x, y, z, held)
        return UnreachableError(
            'out_of_reach',
            f'target {[x, y, z]} is {dist * 1e3:.3f} mm beyond the workspace: {Dmin * 1e3:.3f} mm from the '
            f'nearest P_R2, the four bend links reach {ch.reach * 1e3:.3f} mm', dist, p, q)
    from .jacobian import nearest_reachable
    p, q = nearest_reachable(model, np.array([x, y, z]), seed_q, insertion=held)
    dist = float(np.linalg.norm(p - np.array([x, y, z])))
    ds = (held,) if held is not None else (ch.d_lo, ch.d_hi)
    Dmax = max(_chord(ch, x, y, z, b, d)[0] for b in (1, -1) for d in ds)
    if ch.core_radius > 0 and Dmax < ch.core_radius:
        return UnreachableError(
            'inside_core',
            f'target {[x, y, z]} is {Dmax * 1e3:.3f} mm from P_R2, inside the unreachable core of radius '
            f'{ch.core_radius * 1e3:.3f} mm (the bend limits stop the chain folding closer); '
            f'nearest reachable point {dist * 1e3:.3f} mm away', dist, p, q)
    return UnreachableError(
        'joint_limits',
        f'target {[x, y, z]} is within reach but every configuration reaching it violates a joint limit; '
        f'nearest reachable point {dist * 1e3:.3f} mm away', dist, p, q)


# --------------------------------------------------------------------------------------------
# The policy: closest to a seed (weighted), optional score hook
# --------------------------------------------------------------------------------------------

_ELBOWS = ((1, 1), (1, -1), (-1, 1), (-1, -1))
_FIRST = itemgetter(0)


#: Newton iterations per member (a fixed budget, the same in solve and solve_batch).
NEWTON_ITERS = 6
_STEP_TOL = 1e-12   # rad of u: a Newton step shorter than this ends the iteration
_COST_TOL = 1e-13   # relative: a later iterate replaces the best only if clearly lower (not by rounding)


def _newton(L2, D, gam, e1, e2, h, lo, hi, w, st, base, hmax, iters=NEWTON_ITERS):
    """Minimise base + sum_k w_{k+2} (theta_k(h) - st_k)^2 over h in [lo, hi] from h.

    The search runs in u with h = h_max sin(u): there sin(beta) = h_max cos(u) / (2L), so the
    angles are smooth in u up to the straight-half ends h = +-h_max (in h, d beta/dh is
    infinite there). Safeguarded Newton (Gauss-Newton where the Hessian is not positive;
    steps capped at half the interval, clipped into it). Returns (cost, h, angles) of the
    best iterate. Inlined arithmetic: this is the hot loop of `solve`; batch.py mirrors it."""
    asin, atan2, sin, cos, pi, tp = math.asin, math.atan2, math.sin, math.cos, math.pi, _TWO_PI
    w2, w3, w4, w5 = w[2], w[3], w[4], w[5]
    s1, s2, s3, s4 = st
    hd = 0.5 * D
    es = e1 + e2
    if hmax <= 0.0:
        t = _angles_u(hd, 0.0, 0.0, L2, gam, e1, e2)
        r = (t[0] - s1, t[1] - s2, t[2] - s3, t[3] - s4)
        return (base + w2 * r[0] ** 2 + w3 * r[1] ** 2 + w4 * r[2] ** 2 + w5 * r[3] ** 2, 0.0, t)
    v = lo / hmax
    ulo = asin(-1.0 if v < -1.0 else (1.0 if v > 1.0 else v))
    v = hi / hmax
    uhi = asin(-1.0 if v < -1.0 else (1.0 if v > 1.0 else v))
    v = h / hmax
    u = asin(-1.0 if v < -1.0 else (1.0 if v > 1.0 else v))
    u = ulo if u < ulo else (uhi if u > uhi else u)
    cap = 0.5 * (uhi - ulo)
    k = hmax / L2
    hd2 = hd * hd
    hdm = hd * hmax
    e1x2, e2x2 = -2.0 * e1, -2.0 * e2
    best_c = math.inf
    it = 0
    while True:
        su, cu = sin(u), cos(u)
        hh = hmax * su
        sb = k * cu
        if sb > 1.0:
            sb = 1.0
        beta = asin(sb)
        cb = cos(beta)
        q2 = hd2 + hh * hh
        al = atan2(hh, hd)
        t1 = gam + al + e1 * beta
        if t1 > pi:
            t1 -= tp
        elif t1 <= -pi:
            t1 += tp
        t2 = e1x2 * beta
        t3 = -2.0 * al + es * beta
        t4 = e2x2 * beta
        r1, r2, r3, r4 = t1 - s1, t2 - s2, t3 - s3, t4 - s4
        cost = base + w2 * r1 * r1 + w3 * r2 * r2 + w4 * r3 * r3 + w5 * r4 * r4
        if it == 0 or cost < best_c - _COST_TOL * (1.0 + best_c):
            best_c, best_h, best_t = cost, hh, (t1, t2, t3, t4)
        if it == iters or q2 <= 0.0 or cb < 1e-12:
            break
        it += 1
        # d/du of alpha and beta, first and second order
        N = hdm * cu
        a1 = N / q2
        a2 = (-hdm * su * q2 - N * 2.0 * hmax * hmax * su * cu) / (q2 * q2)
        b1 = -k * su / cb
        b2 = -k * (cu / cb + su * (sb / (cb * cb)) * b1)
        j1, j2, j3, j4 = a1 + e1 * b1, e1x2 * b1, -2.0 * a1 + es * b1, e2x2 * b1
        wr1, wr2, wr3, wr4 = w2 * r1, w3 * r2, w4 * r3, w5 * r4
        g = wr1 * j1 + wr2 * j2 + wr3 * j3 + wr4 * j4
        Hg = w2 * j1 * j1 + w3 * j2 * j2 + w4 * j3 * j3 + w5 * j4 * j4
        H = Hg + wr1 * (a2 + e1 * b2) + wr2 * (e1x2 * b2) + wr3 * (-2.0 * a2 + es * b2) + wr4 * (e2x2 * b2)
        if H > 0.0:
            step = -g / H
        elif Hg > 0.0:
            step = -g / Hg
        else:
            break
        if step > cap:
            step = cap
        elif step < -cap:
            step = -cap
        un = u + step
        un = ulo if un < ulo else (uhi if un > uhi else un)
        if abs(un - u) < _STEP_TOL:
            break
        u = un
    return best_c, best_h, best_t


def _angles_u(hd, hh, beta, L2, gam, e1, e2):
    al = math.atan2(hh, hd)
    return (_wrap(gam + al + e1 * beta), -2.0 * e1 * beta, -2.0 * al + (e1 + e2) * beta, -2.0 * e2 * beta)


def _seed_info(ch: GeometricChain, seed):
    """Plane angle, bend angles and the 3-D position of P_R4 of a seed configuration."""
    off = ch.off
    phi = seed[1] + off[0]
    t = (seed[2] + off[1], seed[3] + off[2], seed[4] + off[3], seed[5] + off[4])
    psi2 = t[0] + t[1]
    r = ch.a2 + ch.L * (math.cos(t[0]) + math.cos(psi2))
    zz = ch.z0 + seed[0] + ch.L * (math.sin(t[0]) + math.sin(psi2))
    return phi, t, (r * math.cos(phi), r * math.sin(phi), zz)


def _seed_h(ch, pR4, phi, D, cr, cz, d):
    """The seed's mid-point P_R4 expressed as a height over this member's chord (m)."""
    if D <= 0.0:
        return 0.0
    r4 = pR4[0] * math.cos(phi) + pR4[1] * math.sin(phi)
    mr = ch.a2 + 0.5 * cr
    mz = ch.z0 + d + 0.5 * cz
    return ((r4 - mr) * (-cz) + (pR4[2] - mz) * cr) / D


def _member_slow(ch, D, gamma, e1, e2, hu, w, st, base):
    """Best (cost, h, angles) inside the analytic admissible h-intervals of one member (Newton
    from hu, the member's out-of-limit optimum, clipped into each), or None if none."""
    L2 = 2.0 * ch.L
    hmax = _h_max(ch, D)
    best = None
    for lo, hi in _member_intervals(ch, D, gamma, e1, e2):
        c, h, t = _newton(L2, D, gamma, e1, e2, hu, lo, hi, w, st, base, hmax)
        t = _snap(ch, t)
        if t is None:
            continue
        if best is None or c < best[0]:
            best = (c, h, t)
    return best


_STRAIGHT = 1e-12   # rad: a bend this small is straight (its elbow sign is undefined)


def _elbow_signs(t) -> tuple[int, int]:
    """Elbow signs (e1, e2) of bend angles: theta_2 = -2 e1 beta, theta_4 = -2 e2 beta; 0 if straight."""
    e1 = -1 if t[1] > _STRAIGHT else (1 if t[1] < -_STRAIGHT else 0)
    e2 = -1 if t[3] > _STRAIGHT else (1 if t[3] < -_STRAIGHT else 0)
    return e1, e2


def _candidates(ch, x, y, z, sq, w, st, phi_s, ds, e1s, e2s):
    """(lower bound, branch, phi, e1, e2, d, base cost) for every member at insertions ds,
    sorted by the lower bound: plane-angle and insertion distance plus, for an elbow whose
    sign differs from the seed's (e1s, e2s; 0 where the seed is straight), the seed's own
    bend (a flipped bend has the other sign)."""
    f1 = w[3] * st[1] ** 2
    f2 = w[5] * st[3] ** 2
    out = []
    for branch in (1, -1):
        phi = _phi_of(ch, x, y, branch, phi_s)
        if phi is None:
            continue
        for d in ds:
            base = w[1] * (phi - phi_s) ** 2 + w[0] * (d - sq[0]) ** 2
            for e1, e2 in _ELBOWS:
                lb = base
                if e1s and e1 != e1s:
                    lb += f1
                if e2s and e2 != e2s:
                    lb += f2
                out.append((lb, branch, phi, e1, e2, d, base))
    out.sort(key=_FIRST)
    return out


def _best_member(ch, x, y, z, sq, w, held):
    """(cost, branch, e1, e2, d, h, phi, angles) of the closest admissible member, or None.

    Pass 1 visits the members in lower-bound order (stopping once the bound reaches the best
    cost) and minimises each over its whole geometric h-range; pass 2 searches the analytic
    admissible intervals of those whose optimum left the limits, but only where that
    out-of-limit optimum is below the best admissible cost (a member whose free optimum is
    already worse is not searched further). The insertion is the held value, or (free) the
    seed's insertion clipped to its range; only if no member is admissible there are the
    other insertions of the grid searched."""
    phi_s, st, pR4 = _seed_info(ch, sq)
    e1s, e2s = _elbow_signs(st)
    d0 = held if held is not None else min(max(sq[0], ch.d_lo), ch.d_hi)
    L2 = 2.0 * ch.L
    reach = ch.reach * (1 + 1e-15)
    lo1, lo2, lo3, lo4 = ch.bend_lo
    hi1, hi2, hi3, hi4 = ch.bend_hi
    for stage in (0, 1):
        if stage == 0:
            ds = (d0,)
        else:   # nothing admissible at the seed's insertion: the rest of the grid (free insertion)
            ds = () if held is not None else tuple(v for v in _insertion_grid(ch) if v != d0)
            if not ds:
                break
        best = None
        pending = []
        chords = {}
        for lb, branch, phi, e1, e2, d, base in _candidates(ch, x, y, z, sq, w, st, phi_s, ds, e1s, e2s):
            if best is not None and lb >= best[0]:
                break
            key = (branch, d)
            hit = chords.get(key)
            if hit is None:
                D, gamma, cr, cz = _chord(ch, x, y, z, branch, d)
                hit = chords[key] = (D, gamma, _seed_h(ch, pR4, phi, D, cr, cz, d), _h_max(ch, D))
            D, gamma, h0, hmax = hit
            if D > reach:
                continue
            # the member over its whole geometric range |h| <= h_max, limits ignored
            c, h, t = _newton(L2, D, gamma, e1, e2, h0, -hmax, hmax, w, st, base, hmax)
            if (lo1 <= t[0] <= hi1 and lo2 <= t[1] <= hi2 and lo3 <= t[2] <= hi3 and lo4 <= t[3] <= hi4):
                if best is None or c < best[0]:
                    best = (c, branch, e1, e2, d, h, phi, t)
            else:
                pending.append((lb, c, h, branch, phi, e1, e2, d, base, D, gamma))
        for lb, cu, hu, branch, phi, e1, e2, d, base, D, gamma in pending:
            if best is not None and (lb >= best[0] or cu >= best[0]):
                continue
            r = _member_slow(ch, D, gamma, e1, e2, hu, w, st, base)
            if r is not None and (best is None or r[0] < best[0]):
                best = (r[0], branch, e1, e2, d, r[1], phi, r[2])
        if best is not None:
            c, branch, e1, e2, d, h, phi, t = best
            if abs(t[1]) <= _STRAIGHT:
                # straight halves (beta = 0) are the same pose for every elbow sign: report the
                # seed's labels (+1 where the seed is straight too), so labels never flicker
                best = (c, branch, e1s or 1, e2s or 1, d, h, phi, t)
            return best
    return None


def _prepare(model, target, seed, weights, insertion):
    global _checked_weights
    ch = chain_of(model)
    x, y, z = _check_target(target)
    held = _check_insertion(ch, insertion)
    if seed is None:
        sq = ch.home
    elif isinstance(seed, np.ndarray) and seed.shape == (6,) and seed.dtype.kind == 'f':
        sq = tuple(seed.tolist())
        if not all(math.isfinite(v) for v in sq):
            raise ValueError(f'seed must be 6 finite joint values ordered as the model; got {seed!r}')
    else:
        seed_q = np.asarray(seed, dtype=float)
        if seed_q.shape != (6,) or not np.all(np.isfinite(seed_q)):
            raise ValueError(f'seed must be 6 finite joint values ordered as the model; got {seed!r}')
        sq = tuple(float(v) for v in seed_q)
    if weights is None:
        w = _default_weights_tuple(model)
    elif weights is _checked_weights[0]:   # the same tuple as last time (a node's parameter)
        w = _checked_weights[1]
    elif type(weights) in (tuple, list) and len(weights) == 6 and all(
            type(v) in (float, int) and math.isfinite(v) and v >= 0 for v in weights):
        w = tuple(float(v) for v in weights)
        if type(weights) is tuple:
            _checked_weights = (weights, w)
    else:
        wa = np.asarray(weights, dtype=float)
        if wa.shape != (6,) or not np.all(np.isfinite(wa)) or np.any(wa < 0):
            raise ValueError(f'weights must be 6 non-negative numbers; got {weights!r}')
        w = tuple(float(v) for v in wa)
    return ch, x, y, z, held, sq, w


_WEIGHTS: dict[int, tuple] = {}
_checked_weights: tuple = (None, None)   # (a caller's weights tuple, its checked float tuple), one object


def _default_weights_tuple(model) -> tuple:
    hit = _WEIGHTS.get(id(model))
    if hit is None or hit[0] is not model:
        hit = (model, tuple(float(v) for v in default_weights(model)))
        _WEIGHTS[id(model)] = hit
    return hit[1]


def solve(model, target, seed=None, weights=None, score: Callable | None = None,
          insertion: float | None = None, score_weight: float = 1.0, n_h: int = 32,
          refine: bool = True) -> IkSolution:
    """One IK answer for `target` (3,) in base_link (m).

    seed: (6,) configuration to stay close to (default: the zero pose clipped to the limits).
    weights: (6,) w in the distance sum_k w_k (q_k - seed_k)^2 (default `default_weights`:
        1/v_max^2, i.e. squared seconds at full speed).
    insertion: None = free inside its range: the seed's insertion (clipped) is kept when a
        family member is admissible there, else the insertion grid of `ik_family` is
        searched; a float = held there.
    score: optional hook score(Q (K, 6)) -> (K,), lower is better (e.g. negative obstacle
        clearance). With it the answer is the row of the sampled family (`n_h` samples per
        member at every insertion of the family, plus the distance-optimal one) minimising
        distance + score_weight * score; rows scored inf or nan are rejected.
    refine: allow the damped-least-squares fallback where no family member is in limits.

    Default policy (no score): the admissible member and h minimising the weighted distance
    to the seed. Members are visited in order of a lower bound on their distance (plane
    angle, insertion and elbow flips) and skipped once the bound exceeds the best found;
    within a member h is found by safeguarded Newton from the seed's own mid-point height
    (so consecutive targets of a path stay on the same branch and elbows), and if that
    optimum leaves the limits, inside each analytic admissible h-interval.
    Raises UnreachableError (reason, distance to the workspace, nearest reachable point).
    """
    ch, x, y, z, held, sq, w = _prepare(model, target, seed, weights, insertion)
    best = _best_member(ch, x, y, z, sq, w, held)
    if score is not None:
        return _solve_scored(model, ch, x, y, z, sq, w, held, score, score_weight, n_h, best)
    if best is None:
        return _fallback(model, ch, x, y, z, np.array(sq), w, held, refine)
    c, branch, e1, e2, d, h, phi, t = best
    off = ch.off
    qt = (d, phi - off[0], t[0] - off[1], t[1] - off[2], t[2] - off[3], t[3] - off[4])
    return IkSolution(np.array(qt), branch, (e1, e2), h, d, _error(ch, qt, x, y, z), 'geometric', c)


def _solve_scored(model, ch, x, y, z, sq, w, held, score, score_weight, n_h, best) -> IkSolution:
    fam = ik_family(model, (x, y, z), insertion=held)
    samples = fam.configurations(n_h)
    Q = samples.q
    meta = [(int(samples.branch[i]), (int(samples.elbows[i, 0]), int(samples.elbows[i, 1])),
             float(samples.h[i]), float(samples.insertion[i])) for i in range(Q.shape[0])]
    if best is not None:
        c, branch, e1, e2, d, h, phi, t = best
        Q = np.vstack([Q, _q_of(ch, d, phi, t)[None, :]])
        meta.append((branch, (e1, e2), h, d))
    if Q.shape[0] == 0:
        return _fallback(model, ch, x, y, z, np.array(sq), np.array(w), held, True)
    dist = (np.asarray(w) * (Q - np.asarray(sq)) ** 2).sum(axis=1)
    sc = np.asarray(score(Q), dtype=float).reshape(-1)
    if sc.shape != (Q.shape[0],):
        raise ValueError(f'score returned shape {sc.shape}; expected ({Q.shape[0]},)')
    total = dist + score_weight * np.where(np.isfinite(sc), sc, np.inf)
    k = int(np.argmin(total))
    if not np.isfinite(total[k]):
        raise UnreachableError('joint_limits', 'every family member was rejected by the score hook',
                               0.0, np.array([x, y, z]), Q[k])
    branch, elbows, h, d = meta[k]
    q = Q[k].copy()
    return IkSolution(q, branch, elbows, h, d, _error(ch, q, x, y, z), 'geometric', float(total[k]))


def _fallback(model, ch, x, y, z, seed_q, w, held, refine) -> IkSolution:
    """No admissible family member: damped least squares inside the limits, else raise.
    A DLS answer has h = nan; its branch and elbows are read off the configuration (the
    plane angle's side of the target, the signs of bend_2 and bend_4; 0 when straight)."""
    if _min_chord(ch, x, y, z, held) > ch.reach:
        raise _classify_unreachable(model, ch, x, y, z, seed_q, held)
    if refine:
        from .jacobian import dls_refine
        res = dls_refine(model, np.array([x, y, z]), seed_q, insertion=held)
        if res is not None:
            q, err = res
            phi = q[1] + ch.off[0]
            branch = 1 if math.cos(phi) * x + math.sin(phi) * y >= 0 else -1
            t2, t4 = q[3] + ch.off[2], q[5] + ch.off[4]
            elbows = (-int(np.sign(t2)), -int(np.sign(t4)))
            return IkSolution(q, branch, elbows, math.nan, float(q[0]), err, 'dls',
                              float((np.asarray(w) * (q - seed_q) ** 2).sum()))
    raise _classify_unreachable(model, ch, x, y, z, seed_q, held)


# --------------------------------------------------------------------------------------------
# Batch
# --------------------------------------------------------------------------------------------

def solve_batch(model, targets, seeds=None, weights=None, insertion: float | None = None,
                refine: bool = True) -> BatchSolution:
    """solve() for N targets (N, 3): row i equals solve(model, targets[i], seed=seeds[i]).

    seeds: None (the default seed for every row), one (6,) seed for all rows, or (N, 6).
    Failed rows have ok False, nan q and their UnreachableError in `errors`; a target array
    that is not (N, 3) raises UnreachableError('bad_shape').
    """
    from .batch import solve_batch as _impl
    return _impl(model, targets, seeds=seeds, weights=weights, insertion=insertion, refine=refine)
