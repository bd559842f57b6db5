"""Compiled (numba) kernels of the capsule collision model: forward kinematics over a chain of
fixed placements and revolute joints, and the distance tests of robot capsules against world
capsules (spheres, capsules, other arms' links), boxes, cylinders and each other.

Everything a kernel needs sits in two flat arrays built by
:class:`pls_planner.collision_compiled.CompiledChecker`: ``F`` (float64) and ``I`` (int64, the
header of offsets and counts below), so a call from Python unboxes few arguments.

Tests, per robot capsule (segment a-b, radius r) at a state:
- world capsule (segment c-d, radius s, margin m): exact segment-segment distance <= r+s+m;
  a sphere is a capsule of zero length;
- box (pose, half extents h, margin m): exact segment-box distance (the squared distance is a
  convex piecewise quadratic in the segment parameter, minimized piece by piece) <= r+m;
- cylinder (pose, radius s, half length l, margin m): in collision only when both the enclosing
  capsule (radius s, axis segment of length 2l) and the enclosing box (s, s, l) are within r+m.
  Both enclose the cylinder, so this is never laxer than the exact test; it is stricter near
  the rims of the flat ends;
- self pairs: exact segment-segment distance <= r1+r2+self margin.
Every threshold is raised by ``eps`` (header), so rounding never makes a state free that the
exact test calls colliding. Bounding spheres cull pairs before the exact tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# header of I: counts, then offsets into I (ints) and into F (floats)
H_J, H_S, H_W, H_B, H_C, H_P = 0, 1, 2, 3, 4, 5
H_PARENT, H_QIDX, H_SEGJ, H_MOUNTED, H_WSTATIC, H_PAIRS = 6, 7, 8, 9, 10, 11
H_JR, H_JT, H_AXIS, H_SP0, H_SP1, H_SR, H_WC, H_BOX, H_CYL, H_SCAL, H_LO, H_HI = range(12, 24)
H_NDOF = 24
H_G, H_GRP, H_GB, H_AXC = 25, 26, 27, 28  # world capsule groups: count, (start, end) rows, bound spheres; axis codes
HEADER = 29
# scalars at F[I[H_SCAL] + k]
S_SELF_MARGIN, S_EPS = 0, 1
WC_STRIDE = 12  # p0(3) p1(3) r margin centre(3) bound radius
BOX_STRIDE = 17  # R(9) c(3) h(3) margin bound radius
CYL_STRIDE = 16  # R(9) c(3) r half length margin bound radius


@njit(cache=True, nogil=True)
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@njit(cache=True, nogil=True)
def segseg2(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """Squared distance between segments a-b and c-d (Ericson, Real-Time Collision Detection)."""
    d1x, d1y, d1z = bx - ax, by - ay, bz - az
    d2x, d2y, d2z = dx - cx, dy - cy, dz - cz
    rx, ry, rz = ax - cx, ay - cy, az - cz
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    tiny = 1e-18
    if a <= tiny and e <= tiny:
        s = 0.0
        t = 0.0
    elif a <= tiny:
        s = 0.0
        t = _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= tiny:
            t = 0.0
            s = _clamp01(-c / a)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = _clamp01((b * f - c * e) / denom) if denom > 1e-12 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = _clamp01(-c / a)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((b - c) / a)
    px = rx + d1x * s - d2x * t
    py = ry + d1y * s - d2y * t
    pz = rz + d1z * s - d2z * t
    return px * px + py * py + pz * pz


@njit(cache=True, nogil=True)
def _axis_term(x, h):
    if x > h:
        return (x - h) * (x - h)
    if x < -h:
        return (x + h) * (x + h)
    return 0.0


@njit(cache=True, nogil=True)
def segbox2(F, o, ax, ay, az, bx, by, bz, hx, hy, hz, bps):
    """Squared distance between segment a-b (world) and the box with rotation F[o:o+9]
    (row-major), centre F[o+9:o+12] and half extents hx, hy, hz (``bps``: scratch of 8). Exact: in the box frame the
    squared distance is a convex piecewise quadratic in the segment parameter t; every piece
    between the breakpoints (where a coordinate crosses +-h) is minimized in closed form."""
    # into the box frame: p = R^T (x - c)
    ux, uy, uz = ax - F[o + 9], ay - F[o + 10], az - F[o + 11]
    vx, vy, vz = bx - ax, by - ay, bz - az
    p0 = F[o] * ux + F[o + 3] * uy + F[o + 6] * uz
    p1 = F[o + 1] * ux + F[o + 4] * uy + F[o + 7] * uz
    p2 = F[o + 2] * ux + F[o + 5] * uy + F[o + 8] * uz
    d0 = F[o] * vx + F[o + 3] * vy + F[o + 6] * vz
    d1 = F[o + 1] * vx + F[o + 4] * vy + F[o + 7] * vz
    d2 = F[o + 2] * vx + F[o + 5] * vy + F[o + 8] * vz
    n = 0
    bps[n] = 0.0
    n += 1
    for k in range(3):
        p = p0 if k == 0 else (p1 if k == 1 else p2)
        d = d0 if k == 0 else (d1 if k == 1 else d2)
        h = hx if k == 0 else (hy if k == 1 else hz)
        if d != 0.0:
            for sgn in (-1.0, 1.0):
                t = (sgn * h - p) / d
                if 0.0 < t < 1.0:
                    bps[n] = t
                    n += 1
    bps[n] = 1.0
    n += 1
    # insertion sort of the breakpoints
    for i in range(1, n):
        v = bps[i]
        j = i - 1
        while j >= 0 and bps[j] > v:
            bps[j + 1] = bps[j]
            j -= 1
        bps[j + 1] = v
    best = np.inf
    for i in range(n - 1):
        lo = bps[i]
        hi = bps[i + 1]
        tm = 0.5 * (lo + hi)
        qa = 0.0
        qb = 0.0
        qc = 0.0
        for k in range(3):
            p = p0 if k == 0 else (p1 if k == 1 else p2)
            d = d0 if k == 0 else (d1 if k == 1 else d2)
            h = hx if k == 0 else (hy if k == 1 else hz)
            x = p + d * tm
            if x > h:
                off = p - h
            elif x < -h:
                off = p + h
            else:
                continue
            qa += d * d
            qb += 2.0 * d * off
            qc += off * off
        if qa > 0.0:
            t = -qb / (2.0 * qa)
            t = lo if t < lo else (hi if t > hi else t)
        else:
            t = lo
        # evaluate the true function at t (exact on this piece, and robust to rounding)
        val = _axis_term(p0 + d0 * t, hx) + _axis_term(p1 + d1 * t, hy) + _axis_term(p2 + d2 * t, hz)
        if val < best:
            best = val
        if best == 0.0:
            break
    return best


@njit(cache=True, nogil=True)
def slab_overlap(F, o, ax, ay, az, bx, by, bz, hx, hy, hz, th):
    """True when segment a-b (world) meets the box of F[o:o+12] (rotation, centre) with half
    extents h grown by ``th`` on every side: a box that holds the rounded box (the set within
    ``th`` of the box), so False proves the capsule test free."""
    ux, uy, uz = ax - F[o + 9], ay - F[o + 10], az - F[o + 11]
    vx, vy, vz = bx - ax, by - ay, bz - az
    t0 = 0.0
    t1 = 1.0
    for k in range(3):
        p = F[o + k] * ux + F[o + 3 + k] * uy + F[o + 6 + k] * uz
        d = F[o + k] * vx + F[o + 3 + k] * vy + F[o + 6 + k] * vz
        h = (hx if k == 0 else (hy if k == 1 else hz)) + th
        if abs(d) < 1e-15:
            if p > h or p < -h:
                return False
            continue
        inv = 1.0 / d
        ta = (-h - p) * inv
        tb = (h - p) * inv
        if ta > tb:
            ta, tb = tb, ta
        if ta > t0:
            t0 = ta
        if tb < t1:
            t1 = tb
        if t0 > t1:
            return False
    return True


@njit(cache=True, nogil=True)
def _rot_axis(ux, uy, uz, th, out):
    c = math.cos(th)
    s = math.sin(th)
    C = 1.0 - c
    out[0] = c + ux * ux * C
    out[1] = ux * uy * C - uz * s
    out[2] = ux * uz * C + uy * s
    out[3] = uy * ux * C + uz * s
    out[4] = c + uy * uy * C
    out[5] = uy * uz * C - ux * s
    out[6] = uz * ux * C - uy * s
    out[7] = uz * uy * C + ux * s
    out[8] = c + uz * uz * C


@njit(cache=True, nogil=True)
def fk_segments(q, F, I, oR, ot, P, T):
    """World segment ends of the robot at ``q``: P (S, 6) = a(3), b(3). oR (J, 9), ot (J, 3)
    are scratch: joint rotations (row-major) and translations; T: scratch of 26 + 4 S."""
    J = I[H_J]
    S = I[H_S]
    jr = I[H_JR]
    jt = I[H_JT]
    jax = I[H_AXIS]
    par = I[H_PARENT]
    qix = I[H_QIDX]
    for k in range(9):
        oR[0, k] = 1.0 if k % 4 == 0 else 0.0
    ot[0, 0] = 0.0
    ot[0, 1] = 0.0
    ot[0, 2] = 0.0
    Rq = T[0:9]
    A = T[9:18]
    for j in range(1, J):
        p = I[par + j]
        # A = oR[p] @ placement rotation; t = oR[p] @ placement translation + ot[p]
        b = jr + 9 * j
        for r in range(3):
            for c in range(3):
                A[3 * r + c] = (oR[p, 3 * r] * F[b + c] + oR[p, 3 * r + 1] * F[b + 3 + c]
                                + oR[p, 3 * r + 2] * F[b + 6 + c])
        tb = jt + 3 * j
        for r in range(3):
            ot[j, r] = (oR[p, 3 * r] * F[tb] + oR[p, 3 * r + 1] * F[tb + 1] + oR[p, 3 * r + 2] * F[tb + 2]
                        + ot[p, r])
        qi = I[qix + j]
        code = I[I[H_AXC] + j]
        if qi >= 0 and code < 3:  # about the x, y or z axis of the joint frame: two columns change
            c = math.cos(q[qi])
            sn = math.sin(q[qi])
            u = (code + 1) % 3  # the rotation turns columns u, v = axis + 1, axis + 2 (cyclic)
            v = (code + 2) % 3
            for r in range(3):
                au = A[3 * r + u]
                av = A[3 * r + v]
                oR[j, 3 * r + u] = au * c + av * sn
                oR[j, 3 * r + v] = av * c - au * sn
                oR[j, 3 * r + code] = A[3 * r + code]
        elif qi >= 0:
            ab = jax + 3 * j
            _rot_axis(F[ab], F[ab + 1], F[ab + 2], q[qi], Rq)
            for r in range(3):
                for c in range(3):
                    oR[j, 3 * r + c] = A[3 * r] * Rq[c] + A[3 * r + 1] * Rq[3 + c] + A[3 * r + 2] * Rq[6 + c]
        else:
            for k in range(9):
                oR[j, k] = A[k]
    sj = I[H_SEGJ]
    s0 = I[H_SP0]
    s1 = I[H_SP1]
    for s in range(S):
        j = I[sj + s]
        for e in range(2):
            b = (s0 if e == 0 else s1) + 3 * s
            x, y, z = F[b], F[b + 1], F[b + 2]
            for r in range(3):
                P[s, 3 * e + r] = oR[j, 3 * r] * x + oR[j, 3 * r + 1] * y + oR[j, 3 * r + 2] * z + ot[j, r]


@njit(cache=True, nogil=True)
def collides_points(P, F, I, T):
    """True when the robot with world segment ends P (S, 6) collides with the world or itself."""
    S = I[H_S]
    W = I[H_W]
    NB = I[H_B]
    NC = I[H_C]
    NP = I[H_P]
    sr = I[H_SR]
    eps = F[I[H_SCAL] + S_EPS]
    wc = I[H_WC]
    bx = I[H_BOX]
    cy = I[H_CYL]
    mounted = I[H_MOUNTED]
    wstatic = I[H_WSTATIC]
    G = I[H_G]
    grp = I[H_GRP]
    gb = I[H_GB]
    M = T[26:26 + 4 * S].reshape(S, 4)  # per capsule: middle, bounding radius
    for s in range(S):
        ax, ay, az, bx_, by, bz = P[s, 0], P[s, 1], P[s, 2], P[s, 3], P[s, 4], P[s, 5]
        r = F[sr + s]
        mx, my, mz = 0.5 * (ax + bx_), 0.5 * (ay + by), 0.5 * (az + bz)
        hl = 0.5 * math.sqrt((bx_ - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
        rho = hl + r  # bounding sphere of the capsule
        M[s, 0] = mx
        M[s, 1] = my
        M[s, 2] = mz
        M[s, 3] = rho
        skip_static = I[mounted + s] != 0
        for g in range(G):
            w0 = I[grp + 2 * g]
            w1 = I[grp + 2 * g + 1]
            if skip_static and I[wstatic + w0] != 0:
                continue
            o = gb + 4 * g
            dx, dy, dz = mx - F[o], my - F[o + 1], mz - F[o + 2]
            lim = rho + F[o + 3] + F[wc + WC_STRIDE * w0 + 7] + eps
            if dx * dx + dy * dy + dz * dz > lim * lim:
                continue
            for w in range(w0, w1):
                o = wc + WC_STRIDE * w
                th = r + F[o + 6] + F[o + 7] + eps
                dx, dy, dz = mx - F[o + 8], my - F[o + 9], mz - F[o + 10]
                lim = rho + F[o + 11] + F[o + 7] + eps
                if dx * dx + dy * dy + dz * dz > lim * lim:
                    continue
                if segseg2(ax, ay, az, bx_, by, bz, F[o], F[o + 1], F[o + 2], F[o + 3], F[o + 4], F[o + 5]) <= th * th:
                    return True
        if skip_static:
            continue
        for k in range(NB):
            o = bx + BOX_STRIDE * k
            th = r + F[o + 15] + eps
            dx, dy, dz = mx - F[o + 9], my - F[o + 10], mz - F[o + 11]
            lim = rho + F[o + 16] + F[o + 15] + eps
            if dx * dx + dy * dy + dz * dz > lim * lim:
                continue
            if not slab_overlap(F, o, ax, ay, az, bx_, by, bz, F[o + 12], F[o + 13], F[o + 14], th):
                continue
            if segbox2(F, o, ax, ay, az, bx_, by, bz, F[o + 12], F[o + 13], F[o + 14], T[18:26]) <= th * th:
                return True
        for k in range(NC):
            o = cy + CYL_STRIDE * k
            cr = F[o + 12]
            chl = F[o + 13]
            th = r + F[o + 14] + eps
            dx, dy, dz = mx - F[o + 9], my - F[o + 10], mz - F[o + 11]
            lim = rho + F[o + 15] + F[o + 14] + eps
            if dx * dx + dy * dy + dz * dz > lim * lim:
                continue
            if not slab_overlap(F, o, ax, ay, az, bx_, by, bz, cr, cr, chl, th):
                continue
            if segbox2(F, o, ax, ay, az, bx_, by, bz, cr, cr, chl, T[18:26]) > th * th:
                continue
            # the cylinder's axis segment, world: c +- R[:, 2] * chl
            ex, ey, ez = F[o + 2] * chl, F[o + 5] * chl, F[o + 8] * chl
            tc = th + cr
            if segseg2(ax, ay, az, bx_, by, bz, F[o + 9] - ex, F[o + 10] - ey, F[o + 11] - ez,
                       F[o + 9] + ex, F[o + 10] + ey, F[o + 11] + ez) <= tc * tc:
                return True
    sm = F[I[H_SCAL] + S_SELF_MARGIN] + eps
    pr = I[H_PAIRS]
    for k in range(NP):
        i = I[pr + 2 * k]
        j = I[pr + 2 * k + 1]
        th = F[sr + i] + F[sr + j] + sm
        dx, dy, dz = M[i, 0] - M[j, 0], M[i, 1] - M[j, 1], M[i, 2] - M[j, 2]
        lim = M[i, 3] + M[j, 3] + sm
        if dx * dx + dy * dy + dz * dz > lim * lim:
            continue
        if segseg2(P[i, 0], P[i, 1], P[i, 2], P[i, 3], P[i, 4], P[i, 5],
                   P[j, 0], P[j, 1], P[j, 2], P[j, 3], P[j, 4], P[j, 5]) <= th * th:
            return True
    return False


@njit(cache=True, nogil=True)
def _scratch(I):
    J = I[H_J]
    S = I[H_S]
    return np.empty((J, 9)), np.empty((J, 3)), np.empty((S, 6)), np.empty(26 + 4 * S)


@njit(cache=True, nogil=True)
def collides_one(q, F, I):
    """True when state ``q`` collides (no limit check)."""
    oR, ot, P, T = _scratch(I)
    fk_segments(q, F, I, oR, ot, P, T)
    return collides_points(P, F, I, T)


@njit(cache=True, nogil=True)
def collides_many(qs, F, I, stop_at_first, out):
    """out[b] = state qs[b] collides; returns the number of states checked (with
    ``stop_at_first``: up to and including the first colliding one)."""
    oR, ot, P, T = _scratch(I)
    for b in range(qs.shape[0]):
        fk_segments(qs[b], F, I, oR, ot, P, T)
        hit = collides_points(P, F, I, T)
        out[b] = hit
        if hit and stop_at_first:
            for k in range(b + 1, qs.shape[0]):
                out[k] = False
            return b + 1
    return qs.shape[0]


@njit(cache=True, nogil=True)
def vdc_order(n):
    """Indices 1..n: end first, then bisection (van der Corput) order (as collision._vdc_order)."""
    order = np.empty(n, dtype=np.int64)
    seen = np.zeros(n + 1, dtype=np.bool_)
    order[0] = n
    seen[n] = True
    m = 1
    k = 1
    while m < n:
        k *= 2
        for i in range(1, k, 2):
            idx = int(np.rint(i * n / k))
            if 1 <= idx < n and not seen[idx]:
                seen[idx] = True
                order[m] = idx
                m += 1
        if k > 4 * n:
            for i in range(1, n):
                if not seen[i]:
                    seen[i] = True
                    order[m] = i
                    m += 1
            break
    return order


@njit(cache=True, nogil=True)
def _within(q, F, I):
    lo = I[H_LO]
    hi = I[H_HI]
    for k in range(I[H_NDOF]):
        if q[k] < F[lo + k] - 1e-9 or q[k] > F[hi + k] + 1e-9:
            return False
    return True


@njit(cache=True, nogil=True)
def motion_check(q0, q1, resolution, F, I):
    """The straight edge q0 -> q1 (start excluded, end included) at most ``resolution`` apart
    (L2), in van der Corput order, stopping at the first colliding state. Returns (valid,
    states checked); an end outside the limits is invalid with 0 states checked."""
    nd = q0.shape[0]
    d2 = 0.0
    for k in range(nd):
        d2 += (q1[k] - q0[k]) ** 2
    n = max(1, int(math.ceil(math.sqrt(d2) / resolution)))
    if not _within(q1, F, I):
        return False, 0
    order = vdc_order(n)
    oR, ot, P, T = _scratch(I)
    q = np.empty(nd)
    for m in range(n):
        f = order[m] / n
        for k in range(nd):
            q[k] = q0[k] + f * (q1[k] - q0[k])
        if m == 0 and not _within(q, F, I):
            return False, 0
        fk_segments(q, F, I, oR, ot, P, T)
        if collides_points(P, F, I, T):
            return False, m + 1
    return True, n


@njit(cache=True, nogil=True)
def skip_vertices_pass(path, resolution, F, I):
    """Greedy vertex skipping (as planning.skip_vertices) in one pass: returns (indices of the
    kept vertices, states checked, edges checked)."""
    N = path.shape[0]
    keep = np.empty(N, dtype=np.int64)
    nk = 0
    keep[nk] = 0
    nk += 1
    checks = 0
    motions = 0
    i = 0
    while i < N - 1:
        j = N - 1
        while j > i + 1:
            ok, c = motion_check(path[i], path[j], resolution, F, I)
            checks += c
            motions += 1
            if ok:
                break
            j -= 1
        keep[nk] = j
        nk += 1
        i = j
    return keep[:nk], checks, motions
