"""
The clamped DLS kernel (dls_kernel.py).

Its FK and Jacobian against the description's FK and finite differences, compiled against
plain Python bit for bit, and the joint-limit classification through both solvers.
"""
import numpy as np
import pytest
from snake_description import default_model
from snake_description.kinematics import frame_poses, tip_position
from snake_description.model import default_model_path, load_model
from snake_kinematics import compiled as C
from snake_kinematics.dls_kernel import clamped_dls, dh_table, tip_and_jacobian
from snake_kinematics.errors import UnreachableError
from snake_kinematics.solver import IkSolver
import yaml

MODEL = default_model()
# writable C copies, as jacobian._best_search passes them (the signature the warm-up compiles)
LO, HI = np.array(MODEL.lower, float), np.array(MODEL.upper, float)
DH = dh_table(MODEL)


def configurations(n=500, seed=7):
    """Return q = 0, every corner-ish limit pose of single joints, and n random ones."""
    rng = np.random.default_rng(seed)
    Q = [np.zeros(6), LO.copy(), HI.copy()]
    for j in range(6):
        for v in (LO[j], HI[j]):
            q = np.clip(np.zeros(6), LO, HI)
            q[j] = v
            Q.append(q)
    return np.vstack([np.array(Q), rng.uniform(LO, HI, size=(n, 6))])


def test_tip_and_jacobian_match_the_description_fk_and_finite_differences():
    tip, J = np.empty(3), np.empty((3, 6))
    for q in configurations():
        tip_and_jacobian(DH, q, tip, J)
        np.testing.assert_allclose(tip, frame_poses(MODEL, q)[-1, :3, 3], rtol=0, atol=1e-15)
        h = 1e-6
        fd = np.empty((3, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            fd[:, j] = (tip_position(MODEL, q + dq) - tip_position(MODEL, q - dq)) / (2 * h)
        np.testing.assert_allclose(J, fd, rtol=0, atol=1e-8)


def test_compiled_dls_gives_the_plain_python_bits():
    rng = np.random.default_rng(3)
    for k in range(40):
        q0 = rng.uniform(LO, HI)
        target = rng.uniform([-0.12, -0.12, 0.0], [0.12, 0.12, 0.3])
        lo, hi = LO.copy(), HI.copy()
        if k % 4 == 0:
            lo[0] = hi[0] = q0[0]          # the insertion held
        tol = 1e-12 if k % 2 else 0.0
        a, b = np.empty(6), np.empty(6)
        ea = clamped_dls(DH, target, q0, lo, hi, 60, tol, 1e-3, 0.2, a)
        eb = C.dls(DH, target, q0, lo, hi, 60, tol, 1e-3, 0.2, b)
        assert ea == eb and np.array_equal(a, b), k
        assert np.all((a >= lo) & (a <= hi))
        # the error is the tip's distance at the q returned
        assert ea == pytest.approx(np.linalg.norm(target - tip_position(MODEL, a)), abs=1e-15)


def numpy_dls(target, q, lo, hi, iters, tol, damping, max_step):
    """Return the best (q, error) of clamped DLS written in numpy: an oracle built apart."""
    best_q, best_e = q.copy(), np.inf
    for _ in range(iters):
        T = frame_poses(MODEL, q)
        e = target - T[-1, :3, 3]
        err = float(np.linalg.norm(e))
        if err < best_e:
            best_q, best_e = q.copy(), err
        if err <= tol:
            break
        z, o, tip = T[:-1, :3, 2], T[:-1, :3, 3], T[-1, :3, 3]
        J = np.where(np.asarray(MODEL.is_prismatic)[:, None], z, np.cross(z, tip - o)).T
        lam = damping * min(1.0, err / 1e-3)
        free = np.ones(6, bool)
        for _ in range(6):
            Jf = J * free
            dq = Jf.T @ np.linalg.solve(Jf @ Jf.T + lam ** 2 * np.eye(3), e)
            push = (((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))) & free
            if not push.any():
                break
            free &= ~push
        n = float(np.max(np.abs(dq)))
        if n > max_step:
            dq *= max_step / n
        q_new = np.clip(q + dq, lo, hi)
        if np.array_equal(q_new, q):
            break
        q = q_new
    return best_q, best_e


def test_the_kernel_reaches_what_a_numpy_dls_reaches():
    """
    The kernel against clamped DLS written again in numpy (LAPACK's solve, 4x4 products).

    Rounding differs, so a search can drift along the redundant directions or, rarely, into
    another local minimum: the errors found must agree to 1e-9 m in nearly every search.
    """
    rng = np.random.default_rng(11)
    agree, n = 0, 200
    for _ in range(n):
        q0 = rng.uniform(LO, HI)
        target = rng.uniform([-0.12, -0.12, 0.0], [0.12, 0.12, 0.3])
        _, e_ref = numpy_dls(target, q0, LO, HI, 100, 0.0, 1e-3, 0.2)
        best = np.empty(6)
        e = C.dls(DH, target, q0, LO, HI, 100, 0.0, 1e-3, 0.2, best)
        agree += abs(e - e_ref) <= 1e-9
    assert agree >= 0.97 * n, f'{agree} of {n} agree'


def test_dls_converges_on_reachable_targets_from_nearby_starts():
    rng = np.random.default_rng(5)
    for _ in range(30):
        q = rng.uniform(LO, HI)
        target = np.array(tip_position(MODEL, q))
        best = np.empty(6)
        err = C.dls(DH, target, np.clip(q + 0.02, LO, HI), LO, HI, 200, 1e-12, 1e-3, 0.2, best)
        assert err <= 1e-12


@pytest.fixture(scope='module')
def narrowed(tmp_path_factory):
    """Return the default model with bend_2 and bend_4 narrowed: no family member in limits."""
    doc = yaml.safe_load(default_model_path().read_text())
    for j in doc['joints']:
        if j['name'] in ('bend_2', 'bend_4'):
            j['limits']['lower'], j['limits']['upper'] = {
                'bend_2': (0.5, 1.0), 'bend_4': (-0.2, 0.2)}[j['name']]
    path = tmp_path_factory.mktemp('model') / 'narrowed.yaml'
    path.write_text(yaml.safe_dump(doc))
    return load_model(path)


def test_joint_limit_errors_are_the_same_from_both_solvers(narrowed):
    fast, ref = IkSolver(narrowed), IkSolver(narrowed, compiled=False)
    lo, hi = np.asarray(narrowed.lower, float), np.asarray(narrowed.upper, float)
    rng = np.random.default_rng(13)
    seen = 0
    for _ in range(3):   # the reference takes 2-3 s a target
        q = rng.uniform(lo, hi)
        p = tip_position(narrowed, q)
        seed = np.clip(q + 0.05, lo, hi)
        got = []
        for solver in (fast, ref):
            with pytest.raises(UnreachableError) as e:
                solver.solve(p, seed=seed, refine=False)
            got.append(e.value)
        a, b = got
        assert a.reason == b.reason == 'joint_limits'
        assert a.distance_to_workspace_m == b.distance_to_workspace_m
        assert str(a) == str(b)
        seen += 1
    assert seen == 3
