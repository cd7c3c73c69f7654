"""
Geometric IK core tests.

Geometric IK core: round trips, the family and its analytic h-intervals, the seed policy,
the paper circle, unreachable and bad input, batch = single. Limits and FK are checked with
the description's own FK and plain comparisons against the YAML limits, never the solver.
"""
import copy
import functools
import math
import os

import numpy as np
import pinocchio as pin
import pytest
from snake_description import default_model, tip_position
from snake_description.model import model_from_dict
from snake_description.paths import paper_cases, paper_circle
from snake_description.urdf import build_pinocchio_model, link_name
from snake_kinematics import (configuration, default_weights, ik_family, REASONS, solve,
                              solve_batch, UnreachableError)

MODEL = default_model()
FULL_COUNTS = os.environ.get('SNAKE_FULL_COUNTS') == '1'   # ./snake bench full_counts
LO, HI = np.asarray(MODEL.lower), np.asarray(MODEL.upper)


def in_limits(q, tol=0.0):
    q = np.asarray(q)
    return bool(np.all(q >= LO - tol) and np.all(q <= HI + tol))


def sample_configs(n, seed=0):
    return np.random.default_rng(seed).uniform(LO, HI, size=(n, 6))


def pinocchio_tips(Q):
    pm = build_pinocchio_model(MODEL)
    data = pm.createData()
    base, tip = pm.getFrameId('base_link'), pm.getFrameId(link_name(6))
    idx = [pm.joints[pm.getJointId(n)].idx_q for n in MODEL.joint_names]
    out = []
    for q in Q:
        qp = np.zeros(pm.nq)
        qp[idx] = q
        pin.framesForwardKinematics(pm, data, qp)
        out.append((data.oMf[base].inverse() * data.oMf[tip]).translation.copy())
    return np.array(out)


def narrowed(**limits):
    """Return a copy of the robot YAML with some joint limits replaced: name=(lower, upper)."""
    import yaml
    from snake_description.model import default_model_path
    doc = yaml.safe_load(open(default_model_path(), encoding='utf-8'))
    doc = copy.deepcopy(doc)
    for j in doc['joints']:
        if j['name'] in limits:
            j['limits']['lower'], j['limits']['upper'] = limits[j['name']]
    return model_from_dict(doc)


# ------------------------------------------------------------------ round trips

def test_round_trip_on_10000_fk_sampled_configurations():
    Q = sample_configs(10_000, seed=1)
    P = tip_position(MODEL, Q)
    methods = {}
    worst = 0.0
    for p in P:
        s = solve(MODEL, p)
        methods[s.method] = methods.get(s.method, 0) + 1
        assert in_limits(s.q), s
        err = float(np.linalg.norm(tip_position(MODEL, s.q) - p))
        worst = max(worst, err)
        assert abs(s.error_m - err) <= 1e-15
    assert worst <= 1e-12, worst
    assert sum(methods.values()) == 10_000
    # the geometric family alone answers every FK-sampled target of this robot
    assert methods == {'geometric': 10_000}, methods


def test_solutions_check_out_against_pinocchio():
    Q = sample_configs(300, seed=2)
    P = tip_position(MODEL, Q)
    S = np.array([solve(MODEL, p).q for p in P])
    np.testing.assert_allclose(pinocchio_tips(S), P, atol=1e-12, rtol=0)


def test_configuration_is_exact_for_every_member_and_height():
    rng = np.random.default_rng(3)
    P = tip_position(MODEL, sample_configs(200, seed=3))
    for p in P:
        for branch in (1, -1):
            for elbows in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                for d in (0.0, 0.001, 0.002):
                    try:
                        q0 = configuration(MODEL, p, branch, elbows, 0.0, d)
                    except UnreachableError:
                        continue
                    fam = ik_family(MODEL, p, insertion=d)
                    hmax = next((m.h_max for m in fam.members if m.branch == branch), None)
                    h = rng.uniform(-1, 1) * (hmax if hmax is not None else 0.0)
                    q = configuration(MODEL, p, branch, elbows, h, d)
                    assert q[0] == d
                    assert np.linalg.norm(tip_position(MODEL, q) - p) <= 1e-12
                    assert np.linalg.norm(tip_position(MODEL, q0) - p) <= 1e-12


# ------------------------------------------------------------------ the family

def test_family_samples_are_exact_and_in_limits_with_metadata():
    P = tip_position(MODEL, sample_configs(100, seed=4))
    for p in P:
        fam = ik_family(MODEL, p)
        assert fam, p
        S = fam.configurations(12)
        assert S.q.shape == (S.h.size, 6) and S.branch.shape == S.h.shape == S.insertion.shape
        assert S.elbows.shape == (S.h.size, 2)
        assert np.all(np.isin(S.branch, (1, -1))) and np.all(np.isin(S.elbows, (1, -1)))
        assert np.all(np.abs(tip_position(MODEL, S.q) - p) <= 1e-12)
        assert all(in_limits(q) for q in S.q)
        for i in range(0, S.h.size, 7):   # each row is its member's configuration at its h
            q = configuration(MODEL, p, int(S.branch[i]), tuple(S.elbows[i]), float(S.h[i]),
                              float(S.insertion[i]))
            np.testing.assert_allclose(S.q[i], np.clip(q, LO, HI), atol=1e-9)
        np.testing.assert_array_equal(S.insertion, S.q[:, 0])


A2, Z0, L = float(MODEL.dh_a[1]), float(MODEL.dh_d[0]), float(MODEL.dh_a[2])


def h_max_of(p, branch, d):
    """|h| bound of the construction, from the target's plane coordinates (ROBOT.md)."""
    r = branch * math.hypot(p[0], p[1])
    D = math.hypot(r - A2, p[2] - Z0 - d)
    return math.sqrt(max(0.0, 4 * L * L - D * D / 4)) if D <= 4 * L else None


def test_family_intervals_match_a_dense_scan_of_h():
    """Check the analytic intervals are exactly the in-limit part of [-h_max, h_max]."""
    from snake_kinematics.family import configurations_of
    from snake_kinematics.geometric import chain_of
    chain = chain_of(MODEL)
    P = tip_position(MODEL, sample_configs(60 if FULL_COUNTS else 20, seed=5))
    for p in P:
        for d in (0.0, 0.002):
            fam = ik_family(MODEL, p, insertion=d)
            listed = {(m.branch, m.elbows): m for m in fam.members}
            for branch in (1, -1):
                hmax = h_max_of(p, branch, d)
                if hmax is None:
                    assert all(m.branch != branch for m in fam.members)
                    continue
                for elbows in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                    m = listed.get((branch, elbows))
                    if m is not None:
                        assert m.h_max == pytest.approx(hmax, abs=1e-12)
                    hs = np.linspace(-hmax, hmax, 2001)[1:-1]
                    # the scan through the vectorised construction, each 97th row also
                    # through the public scalar one (the same q to 1e-12)
                    Q = configurations_of(chain, np.broadcast_to(p, (hs.size, 3)), branch,
                                          elbows[0], elbows[1], hs, d)
                    for i in range(0, hs.size, 97):
                        np.testing.assert_allclose(
                            configuration(MODEL, p, branch, elbows, hs[i], d), Q[i],
                            rtol=0.0, atol=1e-12)
                    inside = np.all((Q >= LO) & (Q <= HI), axis=1)
                    intervals = m.intervals if m is not None else ()
                    claimed = np.zeros(hs.size, bool)
                    for lo, hi in intervals:
                        claimed |= (hs >= lo) & (hs <= hi)
                    # disagreement only within a hair of an interval end (the limit crossing)
                    bad = hs[inside != claimed]
                    ends = np.array([e for iv in intervals for e in iv] or [np.inf])
                    assert all(np.min(np.abs(ends - h)) < 1e-9 for h in bad), (
                        p, branch, elbows, bad[:3])


def test_interval_ends_sit_on_a_joint_limit_or_the_geometric_range():
    P = tip_position(MODEL, sample_configs(100, seed=6))
    for p in P:
        fam = ik_family(MODEL, p, insertion=0.0)
        for m in fam.members:
            for end in (e for iv in m.intervals for e in iv):
                q = configuration(MODEL, p, m.branch, m.elbows, end, m.insertion)
                at_limit = np.min(np.minimum(np.abs(q[2:] - LO[2:]), np.abs(q[2:] - HI[2:])))
                assert at_limit < 1e-9 or abs(abs(end) - m.h_max) < 1e-12, (p, m, end, q)


def test_free_insertion_family_spans_the_insertion_range():
    p = tip_position(MODEL, sample_configs(1, seed=7))[0]
    fam = ik_family(MODEL, p)
    assert fam.insertions[0] == LO[0] and fam.insertions[-1] == HI[0] and len(fam.insertions) == 5
    assert {m.insertion for m in fam.members} <= set(fam.insertions)
    held = ik_family(MODEL, p, insertion=0.0015)
    assert held.insertions == (0.0015,) and all(m.insertion == 0.0015 for m in held.members)


# ------------------------------------------------------------------ the policy

def test_a_family_member_as_seed_is_returned_unchanged():
    P = tip_position(MODEL, sample_configs(200, seed=8))
    for p in P:
        S = ik_family(MODEL, p, insertion=0.0).configurations(6)
        # a member with straight halves (beta = 0) is the same pose for either elbow sign
        bent = np.flatnonzero((np.abs(S.q[:, 3]) > 1e-6) & (np.abs(S.q[:, 5]) > 1e-6))
        if bent.size == 0:
            continue
        k = int(bent[bent.size // 2])
        seed = S.q[k]
        s = solve(MODEL, p, seed=seed, insertion=0.0)
        assert s.branch == S.branch[k] and s.elbows == tuple(S.elbows[k])
        np.testing.assert_allclose(s.q, seed, atol=1e-7)
        assert s.cost <= 1e-12


def test_solution_is_the_closest_sampled_family_member():
    """Check the answer is as close to the seed as any member of a dense family sample."""
    rng = np.random.default_rng(9)
    Q = sample_configs(150, seed=9)
    P = tip_position(MODEL, Q)
    w = default_weights(MODEL)
    worse = 0
    for p, q in zip(P, Q):
        seed = np.clip(q + rng.normal(0, 0.3, 6) * [0, 1, 1, 1, 1, 1], LO, HI)
        s = solve(MODEL, p, seed=seed, insertion=q[0])
        S = ik_family(MODEL, p, insertion=q[0]).configurations(400)
        dense = float(np.min((w * (S.q - seed) ** 2).sum(axis=1)))
        ours = float((w * (s.q - seed) ** 2).sum())
        if ours > dense + 1e-9:
            worse += 1
    # Newton from the seed's own height finds the global minimum of the member in almost all
    # cases; a different local minimum of the same member is allowed in a few
    assert worse <= 5, worse


def test_weights_steer_the_answer():
    p = np.array([0.19, 0.02, 0.13])
    seed = np.array([0.0, 0.1, 0.5, -0.5, 0.5, -0.5])
    heavy_b1 = np.array([1e4, 1, 1000, 1, 1, 1])
    a = solve(MODEL, p, seed=seed, insertion=0.0)
    b = solve(MODEL, p, seed=seed, insertion=0.0, weights=heavy_b1)
    assert abs(b.q[2] - seed[2]) <= abs(a.q[2] - seed[2]) + 1e-12


def test_score_hook_is_combined_with_the_distance():
    p = np.array([0.19, 0.02, 0.13])
    plain = solve(MODEL, p)
    calls = []

    def prefer_negative_bend_3(Q):
        calls.append(Q.shape)
        return 100.0 * Q[:, 4]

    s = solve(MODEL, p, score=prefer_negative_bend_3)
    assert calls and calls[0][1] == 6
    assert s.q[4] < plain.q[4]
    assert np.linalg.norm(tip_position(MODEL, s.q) - p) <= 1e-12 and in_limits(s.q)
    fam = ik_family(MODEL, p).configurations(32)
    w = default_weights(MODEL)
    seed = np.zeros(6)
    totals = (w * (fam.q - seed) ** 2).sum(axis=1) + 100.0 * fam.q[:, 4]
    assert s.cost <= totals.min() + 1e-12
    with pytest.raises(UnreachableError):
        solve(MODEL, p, score=lambda Q: np.full(Q.shape[0], np.inf))


def test_held_and_free_insertion():
    p = np.array([0.19, 0.02, 0.13])
    for d in (0.0, 0.0007, 0.002):
        s = solve(MODEL, p, insertion=d)
        assert s.q[0] == d and s.insertion == d
    with pytest.raises(ValueError, match='insertion'):
        solve(MODEL, p, insertion=0.003)
    # straight up from P_R2 at exactly 4L + 1.5 mm: only reachable with the insertion out
    top = np.array([A2, 0.0, Z0 + 0.0015 + 4 * L])
    s = solve(MODEL, top)
    assert s.insertion >= 0.0015 - 1e-12 and s.error_m <= 1e-12 and in_limits(s.q)
    with pytest.raises(UnreachableError) as e:
        solve(MODEL, top, insertion=0.0)
    assert e.value.reason == 'out_of_reach'
    assert e.value.distance_to_workspace_m == pytest.approx(0.0015, abs=1e-12)
    # a free-insertion seed keeps its own insertion when that works
    s = solve(MODEL, p, seed=[0.0012, 0, 0, 0, 0, 0])
    assert s.insertion == 0.0012


def test_seed_continuity_on_the_paper_circle():
    """
    Solve the paper circle seeded: no flips, small steps.

    All points solved; seeded by the previous answer there is no branch or elbow flip,
    and the largest joint step between neighbours stays below 0.1 rad per mm of path (and
    below 0.25 rad for n = 100).
    """
    for n in paper_cases():
        P = paper_circle(n)
        seed = None
        sols = []
        for p in np.vstack([P, P[:1]]):    # once round and back to the start
            s = solve(MODEL, p, seed=seed)
            assert s.error_m <= 1e-12 and in_limits(s.q)
            sols.append(s)
            seed = s.q
        members = {(s.branch, s.elbows) for s in sols}
        assert len(members) == 1, (n, members)
        Q = np.array([s.q for s in sols])
        step = np.abs(np.diff(Q, axis=0))[:, 1:].max()
        chord_mm = np.linalg.norm(P[1] - P[0]) * 1e3
        assert step <= 0.1 * chord_mm, (n, step, chord_mm)
        if n == 100:
            assert step <= 0.25, step


# ------------------------------------------------------------------ unreachable and bad input

def test_out_of_reach_reports_exact_distance_and_a_reachable_nearest_point():
    rng = np.random.default_rng(10)
    for _ in range(50):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        p = np.array([0.0, 0.0, 0.1]) + rng.uniform(0.35, 1.0) * u
        with pytest.raises(UnreachableError) as e:
            solve(MODEL, p)
        err = e.value
        assert err.reason == 'out_of_reach' and isinstance(err, ValueError)
        assert in_limits(err.nearest_q)
        np.testing.assert_allclose(tip_position(MODEL, err.nearest_q), err.nearest_point,
                                   atol=1e-12)
        assert err.distance_to_workspace_m == pytest.approx(
            np.linalg.norm(p - err.nearest_point), abs=1e-12)
        # independent check: nothing in a large FK sample is closer
        assert err.distance_to_workspace_m <= DIST_SAMPLE(p) + 1e-12


@functools.cache
def fk_cloud_200k():
    """
    Return tips (200 000, 3) of random configurations (m, base_link).

    Made on first use, not at import: collection imports this module in every pytest-xdist
    worker, and the FK costs 1.3 CPU s.
    """
    return tip_position(MODEL, sample_configs(200_000, seed=11))


def DIST_SAMPLE(p):
    return float(np.min(np.linalg.norm(fk_cloud_200k() - p, axis=1)))


def test_out_of_reach_along_a_ray_reports_the_overshoot():
    # in the plane phi = 0 at the insertion's height: P_R2 = (a2, 0, d1)
    for extra in (1e-6, 1e-3, 0.05):
        p = np.array([A2 + 4 * L + extra, 0.0, Z0])
        with pytest.raises(UnreachableError) as e:
            solve(MODEL, p)
        assert e.value.distance_to_workspace_m == pytest.approx(extra, abs=1e-12)
        np.testing.assert_allclose(e.value.nearest_point, [A2 + 4 * L, 0.0, Z0], atol=1e-12)


def test_inside_core_with_bend_limits_that_stop_the_chain_folding():
    m = narrowed(bend_2=(-0.6, 0.6), bend_3=(-0.6, 0.6), bend_4=(-0.6, 0.6))
    from snake_kinematics.geometric import chain_of
    core = chain_of(m).core_radius
    assert core > 0.1
    p = np.array([A2, 0.0, Z0 + 0.001])       # right at P_R2
    with pytest.raises(UnreachableError) as e:
        solve(m, p)
    err = e.value
    assert err.reason == 'inside_core'
    cloud = tip_position(m, np.random.default_rng(12).uniform(m.lower, m.upper, size=(200_000, 6)))
    sampled = float(np.min(np.linalg.norm(cloud - p, axis=1)))
    assert 0.05 < err.distance_to_workspace_m <= sampled + 1e-9
    assert np.all(err.nearest_q >= m.lower) and np.all(err.nearest_q <= m.upper)
    np.testing.assert_allclose(tip_position(m, err.nearest_q), err.nearest_point, atol=1e-12)


def test_blocked_by_joint_limits():
    m = narrowed(plane=(-0.1, 0.1))           # the plane joint can't turn towards +y or -y
    p = np.array([0.0, 0.2, 0.15])            # needs phi = +-pi/2
    with pytest.raises(UnreachableError) as e:
        solve(m, p)
    err = e.value
    assert err.reason == 'joint_limits'
    cloud = tip_position(m, np.random.default_rng(15).uniform(m.lower, m.upper, size=(200_000, 6)))
    nearest_sample = float(np.min(np.linalg.norm(cloud - p, axis=1)))
    assert 0.1 < err.distance_to_workspace_m <= nearest_sample + 1e-9
    assert np.all(err.nearest_q >= m.lower - 1e-15) and np.all(err.nearest_q <= m.upper + 1e-15)
    np.testing.assert_allclose(tip_position(m, err.nearest_q), err.nearest_point, atol=1e-12)


def test_dls_refinement_where_the_family_has_no_in_limit_member():
    # bend_2 forced positive and bend_4 almost straight: |theta_2| = |theta_4| = 2 beta of the
    # symmetric construction can't hold, yet the full chain reaches these targets
    m = narrowed(bend_2=(0.5, 1.0), bend_4=(-0.2, 0.2))
    rng = np.random.default_rng(13)
    # 3 in the suite: each target's refine=False classification costs ~3 CPU s (the joint-limit
    # nearest point, snake_kinematics.jacobian.nearest_reachable)
    Q = rng.uniform(m.lower, m.upper, size=(20 if FULL_COUNTS else 3, 6))
    for q in Q:
        p = tip_position(m, q)
        assert not ik_family(m, p)
        s = solve(m, p, seed=np.clip(q + 0.05, m.lower, m.upper))
        assert s.method == 'dls' and s.error_m <= 1e-12
        assert np.all(s.q >= m.lower) and np.all(s.q <= m.upper)
        assert np.linalg.norm(tip_position(m, s.q) - p) <= 1e-12
        with pytest.raises(UnreachableError) as e:
            solve(m, p, refine=False)
        assert e.value.reason == 'joint_limits'


@pytest.mark.parametrize('target, reason', [
    ([np.nan, 0.0, 0.1], 'non_finite'),
    ([0.1, np.inf, 0.1], 'non_finite'),
    ([0.1, 0.0, -np.inf], 'non_finite'),
    ([0.1, 0.1], 'bad_shape'),
    ([[0.1, 0.1, 0.1]], 'bad_shape'),
    ('abc', 'bad_shape'),
    ([0.1, 'x', 0.1], 'bad_shape'),
    (None, 'bad_shape'),
])
def test_bad_targets_raise_a_clear_error(target, reason):
    for call in (lambda: solve(MODEL, target), lambda: ik_family(MODEL, target),
                 lambda: configuration(MODEL, target, 1, (1, 1), 0.0, 0.0)):
        with pytest.raises(UnreachableError) as e:
            call()
        assert e.value.reason == reason and e.value.reason in REASONS
        assert e.value.nearest_point is None and math.isnan(e.value.distance_to_workspace_m)


def test_bad_seed_weights_and_member_arguments():
    p = [0.19, 0.02, 0.13]
    with pytest.raises(ValueError, match='seed'):
        solve(MODEL, p, seed=[0.0] * 5)
    with pytest.raises(ValueError, match='seed'):
        solve(MODEL, p, seed=[0.0, np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match='weights'):
        solve(MODEL, p, weights=[1, 1, 1, 1, 1, -1])
    with pytest.raises(ValueError, match='branch'):
        configuration(MODEL, p, 0, (1, 1), 0.0, 0.0)
    with pytest.raises(UnreachableError, match='exceeds'):
        configuration(MODEL, p, 1, (1, 1), 1.0, 0.0)


def test_target_on_the_insertion_axis_uses_the_seed_plane():
    p = np.array([0.0, 0.0, 0.25])
    s = solve(MODEL, p, seed=[0, 0.7, 0, 0, 0, 0])
    assert s.error_m <= 1e-12 and in_limits(s.q)
    assert s.q[1] == pytest.approx(0.7)


# ------------------------------------------------------------------ batch = single

def test_batch_equals_single():
    rng = np.random.default_rng(14)
    Q = sample_configs(2000, seed=14)
    P = tip_position(MODEL, Q)
    P[::97] += 1.0                                   # some unreachable rows
    seeds = np.clip(Q + rng.normal(0, 0.2, Q.shape) * [0, 1, 1, 1, 1, 1], LO, HI)
    for kwargs in ({}, {'seeds': seeds}, {'seeds': seeds, 'insertion': 0.001}):
        b = solve_batch(MODEL, P, **kwargs)
        for i in range(len(P)):
            seed = None if 'seeds' not in kwargs else seeds[i]
            try:
                s = solve(MODEL, P[i], seed=seed, insertion=kwargs.get('insertion'))
            except UnreachableError as e:
                assert not b.ok[i] and b.errors[i].reason == e.reason
                assert b.errors[i].distance_to_workspace_m == pytest.approx(
                    e.distance_to_workspace_m, abs=1e-12)
                continue
            assert b.ok[i] and b.errors[i] is None
            assert (b.branch[i], tuple(b.elbows[i])) == (s.branch, s.elbows), i
            np.testing.assert_allclose(b.q[i], s.q, atol=1e-9)
            assert b.h[i] == pytest.approx(s.h, abs=1e-9) and b.insertion[i] == s.insertion
            assert b.error_m[i] <= 1e-12


def test_batch_input_checks():
    with pytest.raises(UnreachableError) as e:
        solve_batch(MODEL, np.zeros((4, 2)))
    assert e.value.reason == 'bad_shape'
    b = solve_batch(MODEL, np.array([[np.nan, 0, 0], [0.19, 0.02, 0.13]]))
    assert not b.ok[0] and b.errors[0].reason == 'non_finite' and b.ok[1]
    assert solve_batch(MODEL, np.zeros((0, 3))).q.shape == (0, 6)
