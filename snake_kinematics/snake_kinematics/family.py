"""
The redundancy family of one target as values, and its configurations.

The redundancy family of one target as values: its members, their admissible h-intervals
and configurations sampled across them; one member's configuration at a given h.

Built from the scalar kernels (construction.py, intervals.py) that an `IkSolver` runs
compiled or as plain Python; the sampling (`IkFamily.configurations`) is numpy over rows.
Units SI; joint vectors ordered as `model.joint_names`. No rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

import numpy as np

from . import construction as K
from .chain import check_insertion, check_target, GeometricChain
from .errors import UnreachableError

__all__ = ['FamilyMember', 'FamilySamples', 'IkFamily', 'build_family', 'member_configuration',
           'configurations_of']


@dataclass(frozen=True)
class FamilyMember:
    """
    One admissible member of the family and its admissible h-intervals.

    One admissible member of the family: branch (+1/-1), elbows (e1, e2), insertion (m),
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
    """
    Configurations sampled across a family, one row each.

    Configurations sampled across a family, one row each: q (K, 6) ordered as
    model.joint_names, branch (K,), elbows (K, 2), h (K,) m, insertion (K,) m, and member (K,)
    the index of the row's member in IkFamily.members.
    """

    q: np.ndarray
    branch: np.ndarray
    elbows: np.ndarray
    h: np.ndarray
    insertion: np.ndarray
    member: np.ndarray


@dataclass(frozen=True)
class IkFamily:
    """
    Every admissible (branch, elbows, insertion, h-interval) for one target.

    target: (3,) base_link (m); insertions: the insertion values the family was built at
    (the held value, or a grid over the range when insertion is free); members: the
    admissible members (empty tuple if none is inside the limits); chain: the model's
    GeometricChain (for sampling).
    """

    model: object = field(repr=False)
    target: np.ndarray
    insertions: tuple[float, ...]
    members: tuple[FamilyMember, ...]
    chain: GeometricChain = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.members)

    def __bool__(self) -> bool:
        return bool(self.members)

    def configurations(self, n_h: int = 16) -> FamilySamples:
        """
        Sample configurations across all members and intervals.

        Configurations sampled across all members and intervals: each interval gets
        max(2, round(n_h * its share of the member's admissible length)) equally spaced h
        values including both ends (an interval of zero length gets one). Every row is
        exact (reaches the target) and within the joint limits.
        """
        lo, hi, count, branch, e1, e2, ins, member = [], [], [], [], [], [], [], []
        for m_index, m in enumerate(self.members):
            total = m.h_length
            for a, b in m.intervals:
                k = 1 if b - a <= 0.0 else (
                    max(2, int(round(n_h * (b - a) / total))) if total > 0 else 2)
                lo.append(a)
                hi.append(b)
                count.append(k)
                branch.append(m.branch)
                e1.append(m.elbows[0])
                e2.append(m.elbows[1])
                ins.append(m.insertion)
                member.append(m_index)
        if not count:
            z = np.zeros(0)
            return FamilySamples(np.zeros((0, 6)), z.astype(int), np.zeros((0, 2), int), z, z,
                                 z.astype(int))
        count = np.array(count)
        h = spaced(np.array(lo), np.array(hi), count)
        branch = np.repeat(np.array(branch, dtype=int), count)
        elbows = np.stack([np.repeat(np.array(e1, dtype=int), count),
                           np.repeat(np.array(e2, dtype=int), count)], axis=1)
        ins = np.repeat(np.array(ins, dtype=float), count)
        member = np.repeat(np.array(member, dtype=int), count)
        ch = self.chain if self.chain is not None else GeometricChain.of_model(self.model)
        q = configurations_of(ch, np.broadcast_to(self.target, (h.size, 3)), branch,
                              elbows[:, 0], elbows[:, 1], h, ins)
        return FamilySamples(q, branch, elbows, h, ins, member)


def spaced(lo, hi, count) -> np.ndarray:
    """
    Return numpy's linspace of every interval, concatenated.

    np.linspace(lo[j], hi[j], count[j]) for every interval j, concatenated (one value, lo,
    where count is 1): the same arithmetic as numpy's linspace (i * step + lo, the last value
    set to hi; i / div * delta + lo where the step underflows to 0), in a few array calls.
    """
    starts = np.cumsum(count) - count
    i = (np.arange(int(count.sum())) - np.repeat(starts, count)).astype(float)
    div = np.maximum(count - 1, 1).astype(float)
    delta = hi - lo
    step = delta / div
    rep = np.repeat
    tiny = rep(step == 0, count)
    h = np.where(tiny, i / rep(div, count) * rep(delta, count), i * rep(step, count))
    h += rep(lo, count)
    ends = count > 1
    h[(starts + count - 1)[ends]] = hi[ends]
    h[starts[~ends]] = lo[~ends]   # exactly lo (-0.0 included)
    return h


def build_family(model, ch: GeometricChain, target, insertion, grid, family_rows) -> IkFamily:
    """
    Build the IkFamily of one target at the held insertion or over a grid.

    The IkFamily of `target` (m) at the held insertion, or over `grid` (m) when it is None;
    family_rows(x, y, z, ds) runs intervals.family_rows, compiled or not (same answers).
    """
    x, y, z = check_target(target)
    held = check_insertion(ch, insertion)
    ds = (held,) if held is not None else tuple(grid)
    rows, ivs = family_rows(x, y, z, ds)
    members = []
    for d, branch, phi, D, gamma, hmax, e1, e2, first, count in rows:
        iv = tuple((float(ivs[k][0]), float(ivs[k][1]))
                   for k in range(int(first), int(first + count)))
        members.append(FamilyMember(int(branch), (int(e1), int(e2)), float(d), iv, float(phi),
                                    float(D), float(gamma), float(hmax)))
    return IkFamily(model=model, target=np.array([x, y, z]), insertions=ds,
                    members=tuple(members), chain=ch)


def member_configuration(ch: GeometricChain, target, branch: int, elbows: Sequence[int],
                         h: float, insertion: float, nearest_outside) -> np.ndarray:
    """
    Return q (6,) of one member at height h (m), limits not checked.

    q (6,) of one member at height h (m): exact for the target, NOT checked against the
    bend limits. Raises UnreachableError('out_of_reach') if the chord is longer than 4L or
    |h| exceeds sqrt(4L^2 - D^2/4), ValueError for a bad branch, elbow or insertion.
    nearest_outside(ch, x, y, z) gives the error's (distance, point, q).
    """
    x, y, z = check_target(target)
    if branch not in (1, -1) or len(elbows) != 2 or any(e not in (1, -1) for e in elbows):
        raise ValueError(f'branch must be +1 or -1 and elbows two of +1/-1; '
                         f'got {branch}, {elbows}')
    d = check_insertion(ch, insertion)
    cv = ch.vector
    ok, phi = K.phi_of(cv, x, y, branch, 0.0)
    if not ok:
        raise UnreachableError('joint_limits',
                               f'branch {branch} needs a plane angle outside its limits')
    D, gamma, _, _ = K.chord(cv, x, y, z, branch, d)
    if D > ch.reach * (1 + 1e-15):
        raise UnreachableError('out_of_reach', f'chord {D:.6g} m is longer than the four bend '
                                               f'links ({ch.reach} m)',
                               *nearest_outside(ch, x, y, z))
    ok, t1, t2, t3, t4 = K.angles(cv, D, gamma, int(elbows[0]), int(elbows[1]), float(h))
    if not ok:
        raise UnreachableError('out_of_reach', f'|h| = {abs(h):.6g} m exceeds '
                                               f'{K.h_max(cv, D):.6g} m for this target')
    return np.array(K.joint_values(cv, d, phi, t1, t2, t3, t4))


def _wrap_vec(a):
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def configurations_of(ch: GeometricChain, targets, branch, e1, e2, h, d) -> np.ndarray:
    """
    Return q (N, 6) for N member rows (numpy).

    q (N, 6) for N member rows (numpy; no limit check; |h| beyond the range is clipped;
    angles within LIMIT_SNAP outside a limit are snapped onto it).
    """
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
    beta = np.arccos(np.where(c > K.C_STRAIGHT, 1.0, c))
    al = np.arctan2(h, hd)
    t = np.empty((h.size, 4))
    t[:, 0] = _wrap_vec(gamma + al + e1 * beta)
    t[:, 1] = -2 * e1 * beta
    t[:, 2] = -2 * al + (e1 + e2) * beta
    t[:, 3] = -2 * e2 * beta
    lo, hi = np.array(ch.bend_lo), np.array(ch.bend_hi)
    snap = (t >= lo - K.LIMIT_SNAP) & (t <= hi + K.LIMIT_SNAP)
    t = np.where(snap, np.clip(t, lo, hi), t)
    off = np.array(ch.off)
    q = np.empty((h.size, 6))
    q[:, 0] = d
    q[:, 1] = phi - off[0]
    q[:, 2:] = t - off[1:]
    return q
