"""
The compiled kernel answers as the numpy reference does, on 100 000+ targets.

The reference is `IkSolver(model, compiled=False)`: its batch is the numpy path over rows
(batch.py, its own array code for the Newton policy), handing the rows it cannot prove to
the plain-Python run of the scalar kernels; the compiled solver runs those scalar kernels as
numba machine code for every row. Same branch and elbows, the same h, tip positions within
1e-15 m (by the description's FK, not the solver's), the same failure reasons.
"""
import numpy as np
import pytest
from snake_description import default_model, tip_position
from snake_description.paths import paper_cases, paper_circle
from snake_kinematics import IkSolver, UnreachableError
from snake_kinematics.batch import newton_vec
from snake_kinematics.newton import newton, NEWTON_ITERS

MODEL = default_model()
LO, HI = np.asarray(MODEL.lower), np.asarray(MODEL.upper)
FAST = IkSolver(MODEL)
REF = IkSolver(MODEL, compiled=False)
CH = FAST.chain


def fk_targets(rng, n):
    Q = rng.uniform(LO, HI, size=(n, 6))
    return Q, np.ascontiguousarray(tip_position(MODEL, Q))


def cases():
    """(label, targets (N, 3), seeds (N, 6) or None, insertion) covering the brief's kinds."""
    rng = np.random.default_rng(20261216)
    out = []
    Q, P = fk_targets(rng, 40_000)
    out.append(('FK-sampled, no seed', P, None, None))
    Q, P = fk_targets(rng, 20_000)
    S = np.clip(Q + rng.normal(0, 0.05, Q.shape) * [0, 1, 1, 1, 1, 1], LO, HI)
    out.append(('FK-sampled, seed 0.05 rad away', P, S, None))
    out.append(('FK-sampled, held insertion', P[:5000], S[:5000], 0.0))
    circle = np.vstack([paper_circle(n) for n in paper_cases()])
    jitter = np.vstack([circle * (1 + 0.02 * rng.standard_normal((len(circle), 1)))
                        for _ in range(60)])
    seeds = np.roll(np.repeat(Q[:len(circle)], 60, axis=0), 1, axis=0)
    out.append(('paper circle, jittered', jitter, None, None))
    out.append(('paper circle, seeded', jitter, np.clip(seeds, LO, HI), None))
    Qs = rng.uniform(LO, HI, size=(10_000, 6))                    # near-singular: straight bends
    Qs[:, 3:] = rng.choice([0.0, 1e-13, -1e-9, 1e-6], size=(10_000, 3))
    Qs[:20, 2:] = 0.0            # fully stretched (D = 4L to rounding: mostly the DLS fallback)
    out.append(('near-singular (straight halves, stretched)', tip_position(MODEL, Qs), None,
                None))
    Ql = rng.uniform(LO, HI, size=(10_000, 6))                    # near-limit: joints at a limit
    k = rng.integers(0, 6, size=(10_000, 2))
    for j in range(2):
        at = np.where(rng.random(10_000) < 0.5, LO[k[:, j]], HI[k[:, j]])
        Ql[np.arange(10_000), k[:, j]] = at + rng.choice([0.0, 1e-12, -1e-12], 10_000)
    Ql = np.clip(Ql, LO, HI)
    out.append(('near-limit', tip_position(MODEL, Ql), np.clip(Ql[::-1], LO, HI), None))
    far = rng.standard_normal((5000, 3))                          # beyond the workspace
    far = far / np.linalg.norm(far, axis=1)[:, None] * rng.uniform(0.09, 0.3, (5000, 1))
    far[:, 2] += CH.z0
    bad = np.array([[np.nan, 0.0, 0.1], [0.0, np.inf, 0.1]])
    axis = np.array([[0.0, 0.0, CH.z0 + z] for z in (0.03, 0.05, 0.07)])
    out.append(('unreachable, non-finite, on the axis', np.vstack([far, bad, axis]), None, None))
    return out


CASES = cases()


def test_the_cases_cover_100000_targets():
    assert sum(len(P) for _, P, _, _ in CASES) >= 100_000


@pytest.mark.parametrize('label, P, S, held', CASES, ids=[c[0] for c in CASES])
def test_compiled_batch_equals_the_numpy_reference(label, P, S, held):
    a = FAST.solve_batch(P, seeds=S, insertion=held)
    b = REF.solve_batch(P, seeds=S, insertion=held)
    assert np.array_equal(a.ok, b.ok)
    ok = a.ok
    assert np.array_equal(a.branch[ok], b.branch[ok])
    assert np.array_equal(a.elbows[ok], b.elbows[ok])
    assert list(a.method[ok]) == list(b.method[ok])
    geo = ok & (a.method == 'geometric')
    np.testing.assert_allclose(a.h[geo], b.h[geo], rtol=0, atol=1e-13)
    np.testing.assert_array_equal(a.insertion[ok], b.insertion[ok])
    np.testing.assert_allclose(a.q[ok], b.q[ok], rtol=0, atol=1e-12)
    gap = np.linalg.norm(tip_position(MODEL, a.q[ok]) - tip_position(MODEL, b.q[ok]), axis=1)
    assert gap.size == 0 or gap.max() <= 1e-15
    for i in np.nonzero(~ok)[0]:
        ea, eb = a.errors[i], b.errors[i]
        assert ea.reason == eb.reason, (label, i)
        assert ea.distance_to_workspace_m == pytest.approx(eb.distance_to_workspace_m, abs=1e-12,
                                                           nan_ok=True)
    if label.startswith('unreachable'):
        assert {a.errors[i].reason for i in np.nonzero(~ok)[0]} >= {'out_of_reach', 'non_finite'}


@pytest.mark.parametrize('label, P, S, held', CASES, ids=[c[0] for c in CASES])
def test_compiled_single_equals_the_plain_python_kernel(label, P, S, held):
    for i in range(0, len(P), max(1, len(P) // 300)):
        seed = None if S is None else S[i]
        try:
            b = REF.solve(P[i], seed=seed, insertion=held)
        except UnreachableError as e:
            with pytest.raises(UnreachableError) as got:
                FAST.solve(P[i], seed=seed, insertion=held)
            assert got.value.reason == e.reason
            continue
        a = FAST.solve(P[i], seed=seed, insertion=held)
        assert (a.branch, a.elbows, a.method) == (b.branch, b.elbows, b.method)
        assert a.h == pytest.approx(b.h, abs=1e-13, nan_ok=True) and a.insertion == b.insertion
        np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-12)
        assert a.cost == pytest.approx(b.cost, rel=1e-12, abs=1e-15)


def test_family_compiled_equals_plain_python():
    rng = np.random.default_rng(9)
    _, P = fk_targets(rng, 150)
    for p in P:
        for ins in (None, 0.0):
            fa, fb = FAST.family(p, insertion=ins), REF.family(p, insertion=ins)
            assert [(m.branch, m.elbows, m.insertion) for m in fa.members] == [
                (m.branch, m.elbows, m.insertion) for m in fb.members]
            for ma, mb in zip(fa.members, fb.members):
                np.testing.assert_allclose(np.array(ma.intervals), np.array(mb.intervals),
                                           rtol=0, atol=1e-15)


def test_scalar_and_vector_newton_agree_on_10000_members():
    """newton.newton (the scalar kernel) and batch.newton_vec (its numpy form) side by side."""
    rng = np.random.default_rng(11)
    n = 10_000
    L2 = 2.0 * CH.L
    D = rng.uniform(0.0, 4.0 * CH.L, n)
    D[:50] = 4.0 * CH.L                                           # h_max = 0
    gam = rng.uniform(-np.pi, np.pi, n)
    e1, e2 = rng.choice([-1, 1], n), rng.choice([-1, 1], n)
    hmax = np.sqrt(np.maximum(4 * CH.L ** 2 - D ** 2 / 4, 0.0))
    h0 = hmax * rng.uniform(-1.2, 1.2, n)
    st = rng.uniform(-1.5, 1.5, (n, 4))
    base = rng.uniform(0, 1, n)
    w = FAST.default_weights
    c, h, t = newton_vec(L2, D, gam, e1.astype(float), e2.astype(float), h0, hmax, w,
                         tuple(st.T), base)
    r = np.array([newton(L2, D[i], gam[i], int(e1[i]), int(e2[i]), h0[i], -hmax[i], hmax[i], w,
                         tuple(st[i]), base[i], hmax[i]) for i in range(n)])
    np.testing.assert_allclose(r[:, 0], c, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r[:, 1], h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r[:, 2:], np.stack(t, axis=1), rtol=0, atol=1e-12)
    assert NEWTON_ITERS == 6
