"""
The paper's construction for one family member, as scalar kernels (Section 3.2.1).

For a branch (+1/-1), elbows (e1, e2), insertion d (m) and mid-point height h (m):
phi = atan2(y, x) (branch +1) or atan2(-y, -x) (branch -1); in the operational plane the
target is (r, z) = (branch * rho, z) and the chord runs from P_R2 = (a_2, d_1 + d) to it,
length D and direction gamma; with alpha = atan2(h, D/2), s = sqrt(D^2/4 + h^2) and
beta = acos(s / (2 L)):

    theta_1 = gamma + alpha + e1*beta      theta_2 = -2*e1*beta
    theta_3 = -2*alpha + (e1 + e2)*beta    theta_4 = -2*e2*beta

(theta_k are DH angles; joint value = DH angle - the joint's DH offset). Every function here
takes the chain as `cv`, the flat vector `GeometricChain.vector` (indices below), and only
floats, ints and tuples otherwise, so that the same source runs as plain Python (the
reference) and compiled by numba (`compiled.py`, through `register_jitable`). No rclpy.
"""
from __future__ import annotations

import math

from numba.extending import overload, register_jitable
import numpy as np

# Indices into the chain vector cv (GeometricChain.vector).
Z0, A2, L, D_LO, D_HI, PHI_LO, PHI_HI = 0, 1, 2, 3, 4, 5, 6
OFF = 7        # OFF + k, k = 0..4: DH theta offsets of joints 2..6 (rad)
BEND_LO = 12   # BEND_LO + k, k = 0..3: bend limits as DH angles (rad)
BEND_HI = 16
CORE = 20      # least |tip - P_R2| the folded chain reaches within limits (m)
REACH = 21     # 4 L (m)
VECTOR_SIZE = 22

TWO_PI = 2.0 * math.pi
#: A half whose base is within 1e-14 of its two links' length is straight (beta = 0): acos
#: near 1 would turn rounding into ~1e-8 rad of spurious bend; the tip moves < 2e-15 m.
C_STRAIGHT = 1.0 - 1e-14
#: rad: rounding at an interval end is snapped onto the limit.
LIMIT_SNAP = 1e-9
#: rad: a bend this small is straight (its elbow sign is undefined).
STRAIGHT = 1e-12
#: The four elbow pairs (e1, e2) in the order every search visits them.
ELBOWS = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def fmod(a, b):
    """Return C's fmod of a and b (math.fmod in Python, numpy's, the same C fmod, compiled)."""
    return math.fmod(a, b)


@overload(fmod)
def _fmod_compiled(a, b):
    def impl(a, b):
        return np.fmod(a, b)
    return impl


@register_jitable
def wrap(a):
    """Angle wrapped to (-pi, pi] (rad)."""
    a = fmod(a + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


@register_jitable
def phi_of(cv, x, y, branch, phi_hint):
    """
    Return (ok, phi): the plane angle of a branch (DH angle, rad).

    (ok, phi): the plane angle of a branch (DH angle, rad); ok False if outside the plane
    joint's limits. On the insertion axis (x = y = 0) the plane angle is free: phi_hint.
    """
    if x == 0.0 and y == 0.0:
        phi = phi_hint if branch > 0 else wrap(phi_hint + math.pi)
    else:
        phi = math.atan2(y, x) if branch > 0 else math.atan2(-y, -x)
    lo, hi = cv[PHI_LO], cv[PHI_HI]
    if phi < lo or phi > hi:
        # an angle at exactly +-pi may be representable at the other end
        alt = phi - TWO_PI if phi > 0 else phi + TWO_PI
        if lo <= alt <= hi:
            return True, alt
        return False, phi
    if abs(abs(phi) - math.pi) < 1e-15:   # +pi and -pi are the same plane: stay near the hint
        alt = -phi
        if lo <= alt <= hi and abs(alt - phi_hint) < abs(phi - phi_hint):
            return True, alt
    return True, phi


@register_jitable
def chord(cv, x, y, z, branch, d):
    """(D, gamma, cr, cz): chord from P_R2 to the in-plane target (m, rad, m, m)."""
    r = math.hypot(x, y) * branch
    cr = r - cv[A2]
    cz = z - cv[Z0] - d
    D = math.hypot(cr, cz)
    gamma = math.atan2(cz, cr) if D > 0.0 else 0.0
    return D, gamma, cr, cz


@register_jitable
def h_max(cv, D):
    """|h| bound (m) from geometry alone: a half no longer than its two links."""
    v = 4.0 * cv[L] * cv[L] - 0.25 * D * D
    return math.sqrt(v) if v > 0.0 else 0.0


@register_jitable
def angles(cv, D, gamma, e1, e2, h):
    """
    Return (ok, theta_1..theta_4), the bend DH angles in rad at height h (m).

    (ok, theta_1..theta_4): bend DH angles (rad) of a member at height h (m); ok False if
    |h| is beyond the geometric range (a half longer than its two links).
    """
    hd = 0.5 * D
    s = math.hypot(hd, h)
    c = s / (2.0 * cv[L])
    if c > C_STRAIGHT:
        if c > 1.0 + 1e-12:
            return False, 0.0, 0.0, 0.0, 0.0
        c = 1.0
    beta = math.acos(c)
    al = math.atan2(h, hd)
    t1 = wrap(gamma + al + e1 * beta)
    return True, t1, -2.0 * e1 * beta, -2.0 * al + (e1 + e2) * beta, -2.0 * e2 * beta


@register_jitable
def in_bend_limits(cv, t1, t2, t3, t4):
    """Tell whether the four bend DH angles (rad) are inside their limits."""
    return (cv[BEND_LO] <= t1 <= cv[BEND_HI] and cv[BEND_LO + 1] <= t2 <= cv[BEND_HI + 1]
            and cv[BEND_LO + 2] <= t3 <= cv[BEND_HI + 2]
            and cv[BEND_LO + 3] <= t4 <= cv[BEND_HI + 3])


@register_jitable
def snap_one(cv, k, v):
    """
    Return (ok, v): bend k's angle snapped onto its limit.

    (ok, v): bend k's angle snapped onto its limit when rounding put it outside by less
    than LIMIT_SNAP; ok False if outside by more.
    """
    lo, hi = cv[BEND_LO + k], cv[BEND_HI + k]
    if v < lo:
        if v < lo - LIMIT_SNAP:
            return False, v
        return True, lo
    if v > hi:
        if v > hi + LIMIT_SNAP:
            return False, v
        return True, hi
    return True, v


@register_jitable
def snap(cv, t1, t2, t3, t4):
    """
    Return (ok, theta_1..theta_4) snapped onto the limits.

    (ok, theta_1..theta_4) snapped onto the limits (see snap_one); ok False if any bend is
    outside by more than LIMIT_SNAP (the angles returned are then meaningless).
    """
    ok1, t1 = snap_one(cv, 0, t1)
    if not ok1:
        return False, t1, t2, t3, t4
    ok2, t2 = snap_one(cv, 1, t2)
    if not ok2:
        return False, t1, t2, t3, t4
    ok3, t3 = snap_one(cv, 2, t3)
    if not ok3:
        return False, t1, t2, t3, t4
    ok4, t4 = snap_one(cv, 3, t4)
    return ok4, t1, t2, t3, t4


@register_jitable
def joint_values(cv, d, phi, t1, t2, t3, t4):
    """
    Return q as a 6-tuple (m, rad) ordered as the model joints.

    q as a 6-tuple (m, rad) ordered as the model's joints, from the insertion (m), the
    plane DH angle and the bend DH angles (rad).
    """
    return (d, phi - cv[OFF], t1 - cv[OFF + 1], t2 - cv[OFF + 2], t3 - cv[OFF + 3],
            t4 - cv[OFF + 4])


@register_jitable
def tip(cv, q0, q1, q2, q3, q4, q5):
    """Return the tip position (x, y, z) in base_link (m) of q by the chain's own planar FK."""
    phi = q1 + cv[OFF]
    r = cv[A2]
    zz = cv[Z0] + q0
    ll = cv[L]
    psi = q2 + cv[OFF + 1]
    r += ll * math.cos(psi)
    zz += ll * math.sin(psi)
    psi += q3 + cv[OFF + 2]
    r += ll * math.cos(psi)
    zz += ll * math.sin(psi)
    psi += q4 + cv[OFF + 3]
    r += ll * math.cos(psi)
    zz += ll * math.sin(psi)
    psi += q5 + cv[OFF + 4]
    r += ll * math.cos(psi)
    zz += ll * math.sin(psi)
    return r * math.cos(phi), r * math.sin(phi), zz


@register_jitable
def tip_error(cv, q0, q1, q2, q3, q4, q5, x, y, z):
    """|FK(q) - (x, y, z)| (m) by `tip`."""
    px, py, pz = tip(cv, q0, q1, q2, q3, q4, q5)
    dx, dy, dz = px - x, py - y, pz - z
    return math.sqrt(dx * dx + dy * dy + dz * dz)
