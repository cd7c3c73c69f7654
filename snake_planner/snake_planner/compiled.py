"""
The compiled clearance fast path: link capsules against spheres, boxes, cylinders and meshes.

`edge_costs` is the planner's segment cost table (planning.edge_costs) in one call.

One numba call per batch of configurations Q (K, n): the links' segments by the DH chain
(the same scalar arithmetic as CollisionWorld's single-configuration path), the capsule-core
bound of every (configuration, link, obstacle) pair (collision.py's module docstring), and
the exact distance of the pairs that bound leaves open:

- sphere: exact from the bound itself (the core is the centre, R the radius);
- cylinder: exact from the bound when the closest point on the axis is inside the axis
  segment and the link segment stays outside the cylinder's radius (the closest points are
  then perpendicular to the axis, so the bound is reached);
- box: exact when the link segment does not enter the box (slab test in the box frame):
  the least of the two end points' distances to the box and the segment's distances to the
  12 box edges (a closest pair with both points inside a segment and a face needs the segment
  parallel to that face, and an edge or end point then gives the same distance);
- mesh (convex): exact when the segment does not enter the solid (clipped against the faces'
  planes): the least of the end points' distances to the triangles and the segment's
  distances to the edges.

For a segment outside a convex solid at distance d, the capsule's signed distance is d - r
(the dilation of a convex set by a ball), which coal reports too. The pairs the kernel does
not decide (a segment entering a box or mesh, a cylinder's end region, a segment inside a
cylinder's radius) are flagged for coal (collision.py), the general engine. Metres, base_link.

The on-disk cache is snake_kinematics.compiled's (numba.config.CACHE_DIR, set when that
module is imported); `warm_up()` compiles or loads the entry, `start_warm_up()` does so on a
thread (at import of collision.py) and `wait_warm()` waits for it (CollisionWorld()).
No rclpy.
"""
from __future__ import annotations

import math

from numba import njit
import numpy as np
from snake_kinematics import compiled as ik_kernels   # noqa: F401 (sets the cache directory)
from snake_kinematics.kernel_warm_up import KernelWarmUp

SPHERE_K, BOX_K, CYLINDER_K, MESH_K = 0, 1, 2, 3
#: cores (M, CORE_SIZE): C (3), d2 = D - C (3), e = |d2|^2, 1/e (0 for a point), point flag, R
CORE_SIZE = 10
#: frames (M, 12): the obstacle's rotation (row-major 3x3) and translation, base_link
FRAME_SIZE = 12


@njit(cache=True, nogil=True)
def _clamp01(v):
    return min(max(v, 0.0), 1.0)


@njit(cache=True, nogil=True)
def _core_distance(ax, ay, az, bx, by, bz, core):
    """Return (distance, t) from the segment a->b to a core segment (CoreSegments' arithmetic)."""
    d1x, d1y, d1z = bx - ax, by - ay, bz - az
    rx, ry, rz = ax - core[0], ay - core[1], az - core[2]
    d2x, d2y, d2z = core[3], core[4], core[5]
    e, inv_e, point = core[6], core[7], core[8]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    b = d1x * d2x + d1y * d2y + d1z * d2z
    c = d1x * rx + d1y * ry + d1z * rz
    f = rx * d2x + ry * d2y + rz * d2z
    denom = a * e - b * b
    s = _clamp01((b * f - c * e) / denom) if denom > 1e-30 * a else _clamp01(0.0)
    t = (b * s + f) * inv_e - point
    if t < 0.0:
        s = _clamp01(-c / a)
    elif t > 1.0:
        s = _clamp01((b - c) / a)
    t = _clamp01(t)
    gx = rx + s * d1x - t * d2x
    gy = ry + s * d1y - t * d2y
    gz = rz + s * d1z - t * d2z
    return math.sqrt(gx * gx + gy * gy + gz * gz), t


@njit(cache=True, nogil=True)
def _segment_segment(px, py, pz, qx, qy, qz, ux, uy, uz, vx, vy, vz):
    """Return the distance between the segments p->q and u->v (Ericson's closest points)."""
    d1x, d1y, d1z = qx - px, qy - py, qz - pz
    d2x, d2y, d2z = vx - ux, vy - uy, vz - uz
    rx, ry, rz = px - ux, py - uy, pz - uz
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if a <= 1e-300 and e <= 1e-300:
        s = t = 0.0
    elif a <= 1e-300:
        s, t = 0.0, _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= 1e-300:
            s, t = _clamp01(-c / a), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = _clamp01((b * f - c * e) / denom) if denom > 1e-30 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, _clamp01(-c / a)
            elif t > 1.0:
                t, s = 1.0, _clamp01((b - c) / a)
    gx = rx + s * d1x - t * d2x
    gy = ry + s * d1y - t * d2y
    gz = rz + s * d1z - t * d2z
    return math.sqrt(gx * gx + gy * gy + gz * gz)


@njit(cache=True, nogil=True)
def _point_triangle(px, py, pz, tri):
    """Return the distance from a point to a triangle tri (9,) (Ericson's closest point)."""
    ax, ay, az, bx, by, bz, cx, cy, cz = (tri[0], tri[1], tri[2], tri[3], tri[4], tri[5],
                                          tri[6], tri[7], tri[8])
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - cx, py - cy, pz - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = bx, by, bz
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = cx, cy, cz
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            qx, qy, qz = ax + v * abx, ay + v * aby, az + v * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            qx, qy, qz = ax + w * acx, ay + w * acy, az + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
        else:
            den = 1.0 / (va + vb + vc)
            v, w = vb * den, vc * den
            qx = ax + abx * v + acx * w
            qy = ay + aby * v + acy * w
            qz = az + abz * v + acz * w
    gx, gy, gz = px - qx, py - qy, pz - qz
    return math.sqrt(gx * gx + gy * gy + gz * gz)


@njit(cache=True, nogil=True)
def _point_box(x, y, z, hx, hy, hz):
    dx = max(abs(x) - hx, 0.0)
    dy = max(abs(y) - hy, 0.0)
    dz = max(abs(z) - hz, 0.0)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, nogil=True)
def _slab(p, d, h, lo, hi):
    """Clip the parameter range [lo, hi] of p + s d to |x| <= h; (lo, hi) (lo > hi: empty)."""
    if d == 0.0:
        if abs(p) > h:
            return 1.0, 0.0
        return lo, hi
    s0, s1 = (-h - p) / d, (h - p) / d
    if s0 > s1:
        s0, s1 = s1, s0
    return max(lo, s0), min(hi, s1)


@njit(cache=True, nogil=True)
def _box_distance(ax, ay, az, bx, by, bz, frame, half):
    """Return the distance from the segment a->b to a box (nan if the segment enters it)."""
    tx, ty, tz = ax - frame[9], ay - frame[10], az - frame[11]
    px = frame[0] * tx + frame[3] * ty + frame[6] * tz   # R^T (a - t)
    py = frame[1] * tx + frame[4] * ty + frame[7] * tz
    pz = frame[2] * tx + frame[5] * ty + frame[8] * tz
    tx, ty, tz = bx - frame[9], by - frame[10], bz - frame[11]
    qx = frame[0] * tx + frame[3] * ty + frame[6] * tz
    qy = frame[1] * tx + frame[4] * ty + frame[7] * tz
    qz = frame[2] * tx + frame[5] * ty + frame[8] * tz
    hx, hy, hz = half[0], half[1], half[2]
    lo, hi = _slab(px, qx - px, hx, 0.0, 1.0)
    if lo <= hi:
        lo, hi = _slab(py, qy - py, hy, lo, hi)
        if lo <= hi:
            lo, hi = _slab(pz, qz - pz, hz, lo, hi)
            if lo <= hi:
                return math.nan
    best = min(_point_box(px, py, pz, hx, hy, hz), _point_box(qx, qy, qz, hx, hy, hz))
    for axis in range(3):
        for s1 in (-1.0, 1.0):
            for s2 in (-1.0, 1.0):
                if axis == 0:
                    ux, uy, uz, vx, vy, vz = -hx, s1 * hy, s2 * hz, hx, s1 * hy, s2 * hz
                elif axis == 1:
                    ux, uy, uz, vx, vy, vz = s1 * hx, -hy, s2 * hz, s1 * hx, hy, s2 * hz
                else:
                    ux, uy, uz, vx, vy, vz = s1 * hx, s2 * hy, -hz, s1 * hx, s2 * hy, hz
                best = min(best, _segment_segment(px, py, pz, qx, qy, qz,
                                                  ux, uy, uz, vx, vy, vz))
    return best


@njit(cache=True, nogil=True)
def _mesh_distance(ax, ay, az, bx, by, bz, tris, planes, edges, t0, t1, p0, p1, e0, e1):
    """Return the distance from the segment a->b to a convex mesh (nan if it enters it)."""
    lo, hi = 0.0, 1.0
    dx, dy, dz = bx - ax, by - ay, bz - az
    for k in range(p0, p1):   # outward planes n.x <= c
        nx, ny, nz, c = planes[k, 0], planes[k, 1], planes[k, 2], planes[k, 3]
        num = c - (nx * ax + ny * ay + nz * az)
        den = nx * dx + ny * dy + nz * dz
        if den == 0.0:
            if num < 0.0:
                lo, hi = 1.0, 0.0
                break
        elif den > 0.0:
            hi = min(hi, num / den)
        else:
            lo = max(lo, num / den)
        if lo > hi:
            break
    if lo <= hi:
        return math.nan
    best = math.inf
    for k in range(t0, t1):
        best = min(best, _point_triangle(ax, ay, az, tris[k]),
                   _point_triangle(bx, by, bz, tris[k]))
    for k in range(e0, e1):
        best = min(best, _segment_segment(ax, ay, az, bx, by, bz, edges[k, 0], edges[k, 1],
                                          edges[k, 2], edges[k, 3], edges[k, 4], edges[k, 5]))
    return best


@njit(cache=True, nogil=True)
def _chain_points(Q, k, joints, pts):
    """Write the joint origins (n + 1, 3) of configuration k into pts[k] (DH, base_link)."""
    x0, x1, x2 = 1.0, 0.0, 0.0
    y0, y1, y2 = 0.0, 1.0, 0.0
    z0, z1, z2 = 0.0, 0.0, 1.0
    p0 = p1 = p2 = 0.0
    pts[k, 0, 0] = pts[k, 0, 1] = pts[k, 0, 2] = 0.0
    for i in range(Q.shape[1]):
        th, d, a, ca, sa = joints[i, 1], joints[i, 2], joints[i, 3], joints[i, 4], joints[i, 5]
        if joints[i, 0] != 0.0:
            d += Q[k, i]
        else:
            th += Q[k, i]
        ct, st = math.cos(th), math.sin(th)
        u0, u1, u2 = ct * x0 + st * y0, ct * x1 + st * y1, ct * x2 + st * y2
        w0, w1, w2 = ct * y0 - st * x0, ct * y1 - st * x1, ct * y2 - st * x2
        p0, p1, p2 = p0 + d * z0 + a * u0, p1 + d * z1 + a * u1, p2 + d * z2 + a * u2
        x0, x1, x2 = u0, u1, u2
        y0, y1, y2, z0, z1, z2 = (ca * w0 + sa * z0, ca * w1 + sa * z1, ca * w2 + sa * z2,
                                  ca * z0 - sa * w0, ca * z1 - sa * w1, ca * z2 - sa * w2)
        pts[k, i + 1, 0], pts[k, i + 1, 1], pts[k, i + 1, 2] = p0, p1, p2


@njit(cache=True, nogil=True)
def _pair_exact(pts, k, i, m, radius, kinds, cores, frames, dims, tris, planes, edges, offs):
    """Return the exact signed distance (m) of link i and obstacle m, or nan (coal decides)."""
    ax, ay, az = pts[k, i, 0], pts[k, i, 1], pts[k, i, 2]
    bx, by, bz = pts[k, i + 1, 0], pts[k, i + 1, 1], pts[k, i + 1, 2]
    kind = kinds[m]
    if kind == SPHERE_K or kind == CYLINDER_K:
        dc, t = _core_distance(ax, ay, az, bx, by, bz, cores[m])
        if kind == SPHERE_K or (0.0 < t < 1.0 and dc > cores[m, 9]):
            return dc - radius - cores[m, 9]
        return math.nan
    if kind == BOX_K:
        v = _box_distance(ax, ay, az, bx, by, bz, frames[m], dims[m])
    else:
        o = offs[m]
        v = _mesh_distance(ax, ay, az, bx, by, bz, tris, planes, edges,
                           o[0], o[1], o[2], o[3], o[4], o[5])
    return v - radius


@njit(cache=True, nogil=True)
def clearance_rows(Q, joints, radius, kinds, cores, frames, dims, tris, planes, edges, offs,
                   cap, floor, pts, exact, need, dist, arg):
    """
    Fill the clearance of every configuration of Q (K, n); return how many pairs need coal.

    joints (n, 6): prismatic flag, DH theta, d, a, cos alpha, sin alpha; radius: the link
    capsules' radius (m); kinds (M,), cores (M, CORE_SIZE), frames (M, FRAME_SIZE), dims
    (M, 3) (box half-extents), tris (T, 9), planes (F, 4) (outward n.x <= c), edges (E, 6)
    (meshes in base_link), offs (M, 6) each mesh's [start, end) in tris, planes and edges;
    cap (m); floor (m): a link segment entering a box or mesh (distance <= -radius) is given
    -radius, an upper bound, instead of coal's depth when -radius < floor (-inf: never).
    Out: pts (K, n + 1, 3) the chain's joint origins; exact (K, n * M) per pair,
    link-major: the exact distance where the pair's lower bound is at most min(cap, the best
    upper bound), else that lower bound (collision.py's rule); need (K, n * M) 1 where coal
    must give the exact value; dist (K,), arg (K,) the minimum over exact and its pair (the
    first nan if any, as numpy's argmin; valid for the configurations without a needed pair).
    """
    K, n = Q.shape
    M = kinds.shape[0]
    pending = 0
    for k in range(K):
        _chain_points(Q, k, joints, pts)
        best_upper = math.inf
        for i in range(n):
            ax, ay, az = pts[k, i, 0], pts[k, i, 1], pts[k, i, 2]
            bx, by, bz = pts[k, i + 1, 0], pts[k, i + 1, 1], pts[k, i + 1, 2]
            for m in range(M):
                dc, t = _core_distance(ax, ay, az, bx, by, bz, cores[m])
                upper = dc - radius
                lower = upper - cores[m, 9]
                exact[k, i * M + m] = lower
                need[k, i * M + m] = 0
                best_upper = min(best_upper, lower if kinds[m] == SPHERE_K else upper)
        threshold = min(best_upper, cap)
        best, best_j, nan_j = math.inf, -1, -1
        for i in range(n):
            for m in range(M):
                j = i * M + m
                if kinds[m] != SPHERE_K and exact[k, j] <= threshold:
                    v = _pair_exact(pts, k, i, m, radius, kinds, cores, frames, dims, tris,
                                    planes, edges, offs)
                    if math.isnan(v):
                        if kinds[m] != CYLINDER_K and -radius < floor:
                            exact[k, j] = -radius  # inside a box or mesh: below the floor
                        else:
                            need[k, j] = 1         # coal: penetration or a cylinder's end
                            pending += 1
                    else:
                        exact[k, j] = v
                if exact[k, j] < best:
                    best, best_j = exact[k, j], j
                elif nan_j < 0 and math.isnan(exact[k, j]):
                    nan_j = j
        if nan_j >= 0 or best_j < 0:   # as numpy's argmin: the first nan wins
            best_j = max(nan_j, 0)
            best = exact[k, best_j]
        dist[k] = best
        arg[k] = best_j
    return pending


@njit(cache=True, nogil=True)
def pair_table(Q, joints, radius, kinds, cores, frames, dims, tris, planes, edges, offs, pts,
               table):
    """
    Fill table (K, n * M) with every pair's exact signed distance (m), nan where coal decides.

    The same pair kernel clearance_rows runs on the pairs its bounds leave open, here on
    all of them (for tests and benchmarks); pts (K, n + 1, 3) receives the joint origins.
    """
    K, n = Q.shape
    M = kinds.shape[0]
    for k in range(K):
        _chain_points(Q, k, joints, pts)
        for i in range(n):
            for m in range(M):
                table[k, i * M + m] = _pair_exact(pts, k, i, m, radius, kinds, cores, frames,
                                                  dims, tris, planes, edges, offs)


@njit(cache=True, nogil=True)
def edge_costs(Qa, Qb, v, a, motion_weight, two_pi, out):
    """
    Fill out (Ma, Mb) with the planner's segment costs from Qa (Ma, n) to Qb (Mb, n) (s).

    The shortest cycloid duration max(max_k 2 |dq_k| / v_k, sqrt(max_k 2 pi |dq_k| / a_k))
    plus motion_weight * |dq / v|, the arithmetic of planning's numpy formula in the same
    order (so the same bits): v, a (n,) the velocity and acceleration limits in use. The
    loop over Qb's rows is the inner one (joint k outer, per row of Qa), so it runs in SIMD
    lanes; every entry sees the same operations in the same order as one at a time.
    """
    n, mb = Qa.shape[1], Qb.shape[0]
    QbT = np.empty((n, mb))
    for j in range(mb):
        for k in range(n):
            QbT[k, j] = Qb[j, k]
    tv, ta, norm = np.empty(mb), np.empty(mb), np.empty(mb)
    for i in range(Qa.shape[0]):
        for j in range(mb):
            tv[j], ta[j], norm[j] = -math.inf, -math.inf, 0.0
        for k in range(n):
            qa, vk, ak, row = Qa[i, k], v[k], a[k], QbT[k]
            for j in range(mb):
                dq = abs(row[j] - qa)
                tv[j] = max(tv[j], 2.0 * dq / vk)
                ta[j] = max(ta[j], two_pi * dq / ak)
                r = dq / vk
                norm[j] += r * r
        for j in range(mb):
            out[i, j] = max(tv[j], math.sqrt(ta[j])) + motion_weight * math.sqrt(norm[j])


def _compile_all() -> None:
    """Call every entry once with the argument types CollisionWorld and planning pass."""
    Q = np.zeros((1, 2))
    joints = np.array([[1.0, 0.0, 0.1, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.05, 1.0, 0.0]])
    kinds = np.array([SPHERE_K, BOX_K, CYLINDER_K, MESH_K], dtype=np.int64)
    cores = np.zeros((4, CORE_SIZE))
    cores[:, 0] = 0.05
    cores[:, 7] = 0.0
    cores[:, 8] = 1.0
    cores[:, 9] = 0.01
    frames = np.zeros((4, FRAME_SIZE))
    frames[:, [0, 4, 8]] = 1.0
    frames[:, 9] = 0.05
    dims = np.full((4, 3), 0.01)
    tris = np.array([[0.05, 0.0, 0.0, 0.06, 0.0, 0.0, 0.05, 0.01, 0.0]])
    planes = np.array([[0.0, 0.0, 1.0, 0.0]])
    edges = np.array([[0.05, 0.0, 0.0, 0.06, 0.0, 0.0]])
    offs = np.zeros((4, 6), dtype=np.int64)
    offs[3] = (0, 1, 0, 1, 0, 1)
    K, n, M = Q.shape[0], Q.shape[1], kinds.shape[0]
    args = (joints, 0.002, kinds, cores, frames, dims, tris, planes, edges, offs)
    clearance_rows(Q, *args, math.inf, -math.inf, np.empty((K, n + 1, 3)),
                   np.empty((K, n * M)),
                   np.empty((K, n * M), dtype=np.uint8), np.empty(K),
                   np.empty(K, dtype=np.int64))
    pair_table(Q, *args, np.empty((K, n + 1, 3)), np.empty((K, n * M)))
    edge_costs(Q, Q, np.ones(n), np.ones(n), 0.1, 2.0 * math.pi, np.empty((K, K)))


#: this module's warm-up (snake_kinematics.kernel_warm_up): started at import of
#: collision.py, waited for by CollisionWorld
WARM_UP = KernelWarmUp(_compile_all, 'snake-clearance-warm-up')

#: compile or load every entry (once per process; the seconds), the same on a thread, wait
warm_up, start_warm_up, wait_warm = WARM_UP.run, WARM_UP.start, WARM_UP.wait
