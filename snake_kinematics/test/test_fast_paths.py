"""
The fast paths answer as the general ones do.

- `IkSolver.solve`'s one compiled call (compiled.solve_fast) against the general path for
  targets and seeds it does not take (lists, int arrays, read-only and strided arrays).
- The policy's member-skipping bound (policy.bend_bound) is below the cost of every height
  of the member, sampled densely and computed here from the description's FK and the
  construction's angles, not from the policy's own code.
- `IkFamily.configurations` against numpy's own linspace interval by interval.
"""
import math

import numpy as np
import pytest
from snake_description import default_model, tip_position
from snake_kinematics import IkSolver, UnreachableError
from snake_kinematics.construction import angles, chord, phi_of, wrap
from snake_kinematics.family import configurations_of
from snake_kinematics.policy import bend_bound, beta_max, seed_info

MODEL = default_model()
LO, HI = np.asarray(MODEL.lower), np.asarray(MODEL.upper)
IK = IkSolver(MODEL)
REF = IkSolver(MODEL, compiled=False)
CV = IK.chain.vector


def samples(n, seed):
    rng = np.random.default_rng(seed)
    Q = rng.uniform(LO, HI, size=(n, 6))
    S = np.clip(Q + rng.normal(0, 0.05, Q.shape) * [0, 1, 1, 1, 1, 1], LO, HI)
    return np.ascontiguousarray(tip_position(MODEL, Q)), S


def same(a, b):
    assert (a.branch, a.elbows, a.method) == (b.branch, b.elbows, b.method)
    assert np.array_equal(a.q, b.q)
    for f in ('h', 'insertion', 'error_m', 'cost'):
        x, y = getattr(a, f), getattr(b, f)
        assert x == y or (math.isnan(x) and math.isnan(y)), f


def test_the_one_call_path_equals_the_general_path_for_every_argument_kind():
    P, S = samples(300, 1)
    strided_p = np.zeros((300, 3, 2))[:, :, 0]
    strided_p[:] = P
    for i in range(300):
        fast = IK.solve(P[i], seed=S[i])
        assert type(fast.insertion) is float and type(fast.branch) is int
        frozen = P[i].copy()
        frozen.flags.writeable = False
        for target in (P[i].tolist(), tuple(P[i]), frozen, strided_p[i]):
            same(IK.solve(target, seed=S[i]), fast)
        same(IK.solve(P[i], seed=S[i].tolist()), fast)
        same(IK.solve(P[i], seed=S[i], insertion=float(S[i, 0])),
             IK.solve(P[i].tolist(), seed=S[i], insertion=float(S[i, 0])))
        w = (1.0, 2.0, 0.5, 1.0, 3.0, 1.0)
        same(IK.solve(P[i], seed=S[i], weights=w), IK.solve(P[i].tolist(), seed=S[i], weights=w))


def outcome(target, **kw):
    try:
        return IK.solve(target, **kw)
    except ValueError as e:
        return getattr(e, 'reason', type(e).__name__)


def test_integer_and_bad_targets_take_the_general_path():
    home = tip_position(MODEL, np.zeros(6))
    for target in (np.zeros(3, dtype=int), np.array([0, 0, 1]), home):
        a, b = outcome(np.asarray(target)), outcome(np.asarray(target, dtype=float).tolist())
        if isinstance(a, str):
            assert a == b
        else:
            same(a, b)
    assert outcome(home, seed=np.full(6, np.nan)) == 'ValueError'
    assert outcome(np.array([np.nan, 0.01, 0.08])) == 'non_finite'
    assert outcome(np.zeros(4)) == 'bad_shape'
    assert outcome(np.zeros((1, 3))) == 'bad_shape'


def member_cost(x, y, z, sq, w, branch, e1, e2, d, h):
    """Return the policy's objective at one height, from the construction's angles (rad)."""
    phi_s, s1, s2, s3, s4 = seed_info(CV, sq)[:5]
    ok, phi = phi_of(CV, x, y, branch, phi_s)
    D, gamma, _, _ = chord(CV, x, y, z, branch, d)
    ok, t1, t2, t3, t4 = angles(CV, D, gamma, e1, e2, h)
    assert ok
    st = (s1, s2, s3, s4)
    return sum(w[k + 2] * (t - s) ** 2 for k, (t, s) in enumerate(zip((t1, t2, t3, t4), st)))


def test_the_member_bound_is_below_every_height_of_the_member():
    P, S = samples(400, 2)
    rng = np.random.default_rng(3)
    worst = math.inf
    for i in range(400):
        x, y, z = P[i]
        sq = S[i] if i % 2 else np.asarray(IK.chain.home)
        w = np.array(IK.default_weights) * (rng.uniform(0.2, 5.0, 6) if i % 3 == 0 else 1.0)
        st = seed_info(CV, sq)[1:5]
        d = float(sq[0])
        for branch in (1, -1):
            D, gamma, _, _ = chord(CV, x, y, z, branch, d)
            if D > CV[21]:
                continue
            hmax = math.sqrt(max(4 * CV[2] ** 2 - D * D / 4, 0.0))
            for e1 in (1, -1):
                for e2 in (1, -1):
                    bound = bend_bound(w, st, gamma, e1, e2, beta_max(CV, D))
                    costs = [member_cost(x, y, z, sq, w, branch, e1, e2, d, h)
                             for h in np.linspace(-hmax, hmax, 201)]
                    assert bound >= 0.0
                    assert bound <= min(costs) + 1e-12, (i, branch, e1, e2)
                    worst = min(worst, min(costs) - bound)
    assert worst >= -1e-12
    assert wrap(math.pi) == math.pi


def test_family_configurations_equal_numpys_linspace_interval_by_interval():
    P, _ = samples(200, 4)
    for p in P:
        for insertion in (0.0, None):
            fam = IK.family(p, insertion=insertion)
            for n_h in (5, 12, 32):
                got = fam.configurations(n_h)
                hs, rows = [], []
                for k, m in enumerate(fam.members):
                    total = m.h_length
                    for lo, hi in m.intervals:
                        if hi - lo <= 0.0:
                            h = np.array([lo])
                        else:
                            n = max(2, int(round(n_h * (hi - lo) / total))) if total > 0 else 2
                            h = np.linspace(lo, hi, n)
                        hs.append(h)
                        rows += [(m.branch, *m.elbows, m.insertion, k)] * h.size
                if not hs:
                    assert got.q.shape == (0, 6)
                    continue
                h = np.concatenate(hs)
                r = np.array(rows, dtype=float)
                assert got.h.tobytes() == h.tobytes()
                assert np.array_equal(got.branch, r[:, 0]) and np.array_equal(got.member, r[:, 4])
                assert np.array_equal(got.elbows, r[:, 1:3])
                assert np.array_equal(got.insertion, r[:, 3])
                q = configurations_of(IK.chain, np.broadcast_to(fam.target, (h.size, 3)),
                                      r[:, 0], r[:, 1], r[:, 2], h, r[:, 3])
                assert got.q.tobytes() == q.tobytes()
                assert np.all((got.q >= LO - 1e-12) & (got.q <= HI + 1e-12))


def test_compiled_family_samples_equal_the_numpy_sampling_bitwise():
    """
    family_samples (one compiled call) against IkFamily.configurations (numpy sampling).

    Bitwise against the numpy sampling of the same (compiled) intervals; against the
    plain-Python reference to a few ulps (its intervals: CPython's hypot versus libm's).
    """
    P, Q = samples(300, 5)
    targets = list(P) + [np.array([0.0, 0.0, IK.chain.z0 + 0.05]),    # on the insertion axis
                         np.array([0.3, 0.2, 0.9])]                   # out of reach: no member
    for i, p in enumerate(targets):
        for insertion in (None, 0.0, float(Q[i % len(Q), 0])):
            for n_h in (1, 5, 12, 32):
                got = IK.family_samples(p, insertion=insertion, n_h=n_h)
                numpy_sampled = IK.family(p, insertion=insertion).configurations(n_h)
                for a, b in zip(got, numpy_sampled):
                    assert a.shape == b.shape and a.tobytes() == b.tobytes(), (i, insertion, n_h)
                ref = REF.family_samples(p, insertion=insertion, n_h=n_h)
                assert got.q.shape == ref.q.shape
                np.testing.assert_allclose(got.q, ref.q, rtol=0, atol=1e-13)
                np.testing.assert_allclose(got.h, ref.h, rtol=0, atol=1e-15)
    with pytest.raises(UnreachableError):
        IK.family_samples([np.nan, 0.0, 0.1])


def test_family_samples_of_many_targets_equal_one_call_per_target():
    """
    family_samples_many (one compiled call for N targets) against family_samples per target.

    Bitwise against the compiled per-target calls (which the test above checks against the
    numpy sampling), in order and with each target's count; the reference's (plain Python)
    concatenation to a few ulps; empty families (out of reach) and bad rows included.
    """
    P, Q = samples(200, 9)
    targets = np.vstack([P, [[0.0, 0.0, IK.chain.z0 + 0.05], [0.3, 0.2, 0.9]]])
    for insertion in (None, 0.0, float(Q[0, 0])):
        for n_h in (1, 12):
            got, counts = IK.family_samples_many(targets, insertion=insertion, n_h=n_h)
            one = [IK.family_samples(p, insertion=insertion, n_h=n_h) for p in targets]
            assert counts.tolist() == [s.q.shape[0] for s in one]
            assert counts[-1] == 0 and counts.sum() == got.q.shape[0]
            for a, b in zip(got, (np.concatenate(f) for f in zip(*one))):
                assert a.shape == b.shape and a.tobytes() == b.tobytes(), (insertion, n_h)
            ref, ref_counts = REF.family_samples_many(targets, insertion=insertion, n_h=n_h)
            assert ref_counts.tolist() == counts.tolist()
            np.testing.assert_allclose(got.q, ref.q, rtol=0, atol=1e-13)
            assert np.array_equal(got.elbows, ref.elbows) and np.array_equal(got.member,
                                                                             ref.member)
    empty, counts = IK.family_samples_many(np.empty((0, 3)))
    assert empty.q.shape == (0, 6) and counts.shape == (0,)
    for solver in (IK, REF):
        with pytest.raises(UnreachableError) as bad:
            solver.family_samples_many([[0.05, 0.0, 0.1], [np.nan, 0.0, 0.1]])
        assert bad.value.reason == 'non_finite'
        with pytest.raises(UnreachableError) as bad:
            solver.family_samples_many([0.05, 0.0, 0.1])
        assert bad.value.reason == 'bad_shape'
