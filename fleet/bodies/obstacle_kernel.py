r"""Compiled distances and barrier forces between capsule (or sphere) bodies and static obstacles.

:func:`obstacle_forces` evaluates, after the joint kinematics of
:meth:`~fleet.bodies.avoidance.BodyAvoidance.joint_state`, every (moving body b,
obstacle o) pair at once. The body is the capsule of axis segment
:math:`[e_0, e_1]` (world, after its joint's placement) and radius :math:`\rho_b`;
the obstacle is one of

- ``HALFSPACE`` (outward unit normal n through p): the closest axis point is the
  end with the smaller :math:`s = n^T(e - p)`, :math:`d = s - \rho_b`, normal n;
- ``SPHERE`` (centre c, radius a) and ``CAPSULE`` (axis segment, radius a): the
  closest points of the two segments (:func:`fleet.bodies.capsule_kernel.segment_closest`),
  :math:`d = \|s_b - s_o\| - \rho_b - a`;
- ``BOX`` (half extents h) and ``CYLINDER`` (radius a, half-length h along its z):
  solid convex sets whose Euclidean projection P is separable in their own frame
  (box: clamp every axis; cylinder: the disc times the interval). The squared distance
  of the axis point :math:`e(t)` to the set, :math:`f(t)^2 = \|e(t) - P(e(t))\|^2`, is
  convex in t ∈ [0, 1]. For a box it is a quadratic of t between the (at most six)
  parameters where e(t) crosses a face plane, so its minimum is exact: the vertex of
  each piece clamped to the piece (:func:`box_closest`). For a cylinder a golden-section
  search finds it (:func:`convex_closest`); :math:`d = f(t^*) - \rho_b`.

The normal n points from the obstacle's witness to the body's; the body's witness
is :math:`p_b = s - \rho_b n` (s the closest axis point). For :math:`r < d < R`
the body gets the world force :math:`f = \kappa\,c(d^2)\,d\,n` at :math:`p_b`
(:math:`c` of (2), as in :mod:`fleet.bodies.capsule_kernel`), i.e.
:math:`\tau \mathrel{+}= (f, p_b \times f)^T J` on the columns that move the body,
which is :math:`\kappa\,\partial V/\partial q = \kappa\,(dV/dd)\,n^T J_{p_b}`: the
obstacle does not move. ``MESH`` obstacles are skipped here (distance +inf) and
go through coal (:mod:`fleet.bodies.obstacles`). V and c are
:mod:`fleet.mathematics.avoidance_kernel`'s: a pair at :math:`d \le r` gets V = +inf and
the clamped, finite force pushing the body away.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..mathematics.avoidance_kernel import coefficient, force_distance, potential
from .capsule_kernel import segment_closest

_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)

#: Obstacle kinds of :func:`obstacle_forces`.
HALFSPACE, SPHERE, CAPSULE, BOX, CYLINDER, MESH = 0, 1, 2, 3, 4, 5
#: ``stats``: min distance, its pair index (b * O + o), Σ κV, candidates, active pairs.
MIN_D, ARGMIN, POTENTIAL, CANDIDATES, ACTIVE = 0, 1, 2, 3, 4

_GOLDEN = 0.3819660112501051  # 2 - φ
_ITER = 56  # golden-section steps: bracket 0.618^56 ≈ 2e-12 of the segment


@_jit
def _project(kind, dim, x, out):
    """Projection of a point x (3,) (obstacle frame) onto a box or a cylinder."""
    if kind == BOX:
        for k in range(3):
            out[k] = min(max(x[k], -dim[k]), dim[k])
    else:
        rxy = math.sqrt(x[0] * x[0] + x[1] * x[1])
        s = 1.0 if rxy <= dim[0] else dim[0] / rxy
        out[0], out[1] = x[0] * s, x[1] * s
        out[2] = min(max(x[2], -dim[1]), dim[1])


@_jit
def _gap2(kind, dim, a, u, t, x, px):
    for k in range(3):
        x[k] = a[k] + t * u[k]
    _project(kind, dim, x, px)
    return (x[0] - px[0]) ** 2 + (x[1] - px[1]) ** 2 + (x[2] - px[2]) ** 2


@_jit
def convex_closest(kind, dim, a, b, s_out, p_out):
    """Closest points of segment [a, b] (obstacle frame) and a box / cylinder: s on the segment, p on the set.

    Golden-section search of the convex :math:`f(t)^2 = \\|e(t) - P(e(t))\\|^2` over t ∈ [0, 1].
    """
    u = np.empty(3)
    x, px = np.empty(3), np.empty(3)
    for k in range(3):
        u[k] = b[k] - a[k]
    lo, hi = 0.0, 1.0
    t1 = lo + _GOLDEN * (hi - lo)
    t2 = hi - _GOLDEN * (hi - lo)
    f1, f2 = _gap2(kind, dim, a, u, t1, x, px), _gap2(kind, dim, a, u, t2, x, px)
    for _ in range(_ITER):
        if f1 <= f2:
            hi, t2, f2 = t2, t1, f1
            t1 = lo + _GOLDEN * (hi - lo)
            f1 = _gap2(kind, dim, a, u, t1, x, px)
        else:
            lo, t1, f1 = t1, t2, f2
            t2 = hi - _GOLDEN * (hi - lo)
            f2 = _gap2(kind, dim, a, u, t2, x, px)
    best_t, best_f = 0.5 * (lo + hi), _gap2(kind, dim, a, u, 0.5 * (lo + hi), x, px)
    for t in (0.0, 1.0):  # a minimum at an end of the segment is found exactly
        f = _gap2(kind, dim, a, u, t, x, px)
        if f < best_f:
            best_t, best_f = t, f
    _gap2(kind, dim, a, u, best_t, x, px)
    for k in range(3):
        s_out[k], p_out[k] = x[k], px[k]


@_jit
def box_closest(h, a, b, s_out, p_out, ts):
    r"""Closest points of segment [a, b] and the box [-h, h] (its frame): exact, piece by piece.

    ``ts``: scratch (≥ 8,) for the piece boundaries (the caller's, so that no call allocates).

    Between consecutive parameters where :math:`e(t) = a + t(b - a)` crosses a face plane
    :math:`x_k = \pm h_k`, each axis is below, inside or above its slab throughout, so
    :math:`f^2(t) = \sum_{\text{outside}} (e_k(t) - c_k)^2` is one quadratic
    :math:`A t^2 + B t + C`; its minimum on the piece is at :math:`-B/2A` clamped.
    """
    n = 0
    ts[n] = 0.0
    n += 1
    for k in range(3):
        u = b[k] - a[k]
        if u != 0.0:
            for c in (-h[k], h[k]):
                t = (c - a[k]) / u
                if 0.0 < t < 1.0:
                    ts[n] = t
                    n += 1
    ts[n] = 1.0
    n += 1
    for i in range(1, n):  # insertion sort of at most 8 values
        v, j = ts[i], i - 1
        while j >= 0 and ts[j] > v:
            ts[j + 1] = ts[j]
            j -= 1
        ts[j + 1] = v
    best_f, best_t = math.inf, 0.0
    for i in range(n - 1):
        lo, hi = ts[i], ts[i + 1]
        tm = 0.5 * (lo + hi)
        A, B = 0.0, 0.0
        for k in range(3):
            u = b[k] - a[k]
            x = a[k] + tm * u
            if x > h[k]:
                c = h[k]
            elif x < -h[k]:
                c = -h[k]
            else:
                continue
            A += u * u
            B += 2.0 * u * (a[k] - c)
        t = lo if A <= 0.0 else min(max(-B / (2.0 * A), lo), hi)
        f = 0.0
        for k in range(3):
            x = a[k] + t * (b[k] - a[k])
            e = x - min(max(x, -h[k]), h[k])
            f += e * e
        if f < best_f:
            best_f, best_t = f, t
    for k in range(3):
        x = a[k] + best_t * (b[k] - a[k])
        s_out[k], p_out[k] = x, min(max(x, -h[k]), h[k])


@_jit
def _apply(J, support, cols, body, p, fx, fy, fz, tau):
    w3 = p[1] * fz - p[2] * fy
    w4 = p[2] * fx - p[0] * fz
    w5 = p[0] * fy - p[1] * fx
    for c in range(cols[body, 0], cols[body, 1]):
        if support[body, c]:
            tau[c] += fx * J[0, c] + fy * J[1, c] + fz * J[2, c] + w3 * J[3, c] + w4 * J[4, c] + w5 * J[5, c]


@_jit
def closest_points(kind, oR, op, dim, e0, e1, sb, so, tmp, ts):
    """Closest points s_b (body axis) and s_o (obstacle surface or axis), world; returns the obstacle's radius.

    ``tmp`` (4, 3) and ``ts`` (8,): scratch."""
    if kind == HALFSPACE:  # oR[:, 2] is the outward normal, op a point of the plane
        s0 = oR[0, 2] * (e0[0] - op[0]) + oR[1, 2] * (e0[1] - op[1]) + oR[2, 2] * (e0[2] - op[2])
        s1 = oR[0, 2] * (e1[0] - op[0]) + oR[1, 2] * (e1[1] - op[1]) + oR[2, 2] * (e1[2] - op[2])
        e, s = (e0, s0) if s0 <= s1 else (e1, s1)
        for k in range(3):
            sb[k] = e[k]
            so[k] = e[k] - s * oR[k, 2]
        return 0.0
    if kind == SPHERE or kind == CAPSULE:
        h = dim[1] if kind == CAPSULE else 0.0
        for k in range(3):
            tmp[0, k] = op[k] - h * oR[k, 2]
            tmp[1, k] = op[k] + h * oR[k, 2]
        segment_closest(e0, e1, tmp[0], tmp[1], tmp[2:4])
        for k in range(3):
            sb[k], so[k] = tmp[2, k], tmp[3, k]
        return dim[0]
    # box, cylinder: in the obstacle frame x' = Rᵀ (x - p)
    a, b, s_l, p_l = tmp[0], tmp[1], tmp[2], tmp[3]
    for r in range(3):
        a[r] = oR[0, r] * (e0[0] - op[0]) + oR[1, r] * (e0[1] - op[1]) + oR[2, r] * (e0[2] - op[2])
        b[r] = oR[0, r] * (e1[0] - op[0]) + oR[1, r] * (e1[1] - op[1]) + oR[2, r] * (e1[2] - op[2])
    if kind == BOX:
        box_closest(dim, a, b, s_l, p_l, ts)
    else:
        convex_closest(kind, dim, a, b, s_l, p_l)
    for r in range(3):
        sb[r] = oR[r, 0] * s_l[0] + oR[r, 1] * s_l[1] + oR[r, 2] * s_l[2] + op[r]
        so[r] = oR[r, 0] * p_l[0] + oR[r, 1] * p_l[1] + oR[r, 2] * p_l[2] + op[r]
    return 0.0


@_jit
def obstacle_forces(Rot, Tr, slot, ends, cen, rho, rad, bodies, kind, oR, op, dim, ocen, orho, Rp, rp, gp, J,
                    support, cols, tau, dist, wit, stats):
    """One evaluation (module docstring); writes its outputs.

    Args:
        Rot, Tr: joint-slot world rotations (S+1, 3, 3) and origins (S+1, 3) (as the capsule kernel).
        slot, ends, cen, rho, rad: the body arrays of :class:`~fleet.bodies.capsule_path.CapsulePath`.
        bodies: the moving bodies taking part (M,) int64 (global indices).
        kind: obstacle kinds (O,); oR, op: obstacle world rotations (O, 3, 3) and origins (O, 3)
            (halfspace: third column the outward normal, origin on the plane);
        dim: (O, 3) half extents (box), (radius, half-length, 0) (cylinder, capsule), (radius, 0, 0) (sphere);
        ocen, orho: bounding-sphere centres (O, 3) and radii (O,) (halfspace: unused).
        Rp, rp, gp: R, r, κ per obstacle (O,).
        J, support, cols: stacked world joint Jacobians (6, nv), (B, nv) bool, (B, 2) column ranges.
        tau: (nv,) Σ κ ∂V/∂q is *added* to it (zero it first for the term alone);
        dist: output (M * O,), +inf for dropped pairs and meshes;
        wit: output (M * O, 3, 3) body witness, obstacle witness, normal (obstacle → body); stats: output (5,).
    """
    n_obs = kind.shape[0]
    e0, e1, c = np.empty(3), np.empty(3), np.empty(3)
    sb, so = np.empty(3), np.empty(3)
    tmp, ts = np.empty((4, 3)), np.empty(8)
    best, arg, pot, cand, act = math.inf, -1, 0.0, 0, 0
    for m in range(bodies.shape[0]):
        bd = bodies[m]
        k = slot[bd]
        for r in range(3):
            c[r] = Rot[k, r, 0] * cen[bd, 0] + Rot[k, r, 1] * cen[bd, 1] + Rot[k, r, 2] * cen[bd, 2] + Tr[k, r]
        placed = False  # the axis ends, placed at the body's first candidate (most bodies have none)
        for o in range(n_obs):
            p = m * n_obs + o
            dist[p] = math.inf
            kd = kind[o]
            if kd == MESH:
                continue
            if kd == HALFSPACE:
                gap = (oR[o, 0, 2] * (c[0] - op[o, 0]) + oR[o, 1, 2] * (c[1] - op[o, 1])
                       + oR[o, 2, 2] * (c[2] - op[o, 2])) - rho[bd]
            elif kd == BOX:  # the bounding centre's distance to the box: clamp each coordinate (as _project)
                g2 = 0.0
                for r in range(3):
                    x = (oR[o, 0, r] * (c[0] - op[o, 0]) + oR[o, 1, r] * (c[1] - op[o, 1])
                         + oR[o, 2, r] * (c[2] - op[o, 2]))
                    g2 += (x - min(max(x, -dim[o, r]), dim[o, r])) ** 2
                gap = math.sqrt(g2) - rho[bd]
            elif kd == CYLINDER:  # the bounding centre's distance to the solid itself
                for r in range(3):
                    tmp[0, r] = (oR[o, 0, r] * (c[0] - op[o, 0]) + oR[o, 1, r] * (c[1] - op[o, 1])
                                 + oR[o, 2, r] * (c[2] - op[o, 2]))
                _project(kd, dim[o], tmp[0], tmp[1])
                gap = math.sqrt((tmp[0, 0] - tmp[1, 0]) ** 2 + (tmp[0, 1] - tmp[1, 1]) ** 2
                                + (tmp[0, 2] - tmp[1, 2]) ** 2) - rho[bd]
            else:
                gap = math.sqrt((c[0] - ocen[o, 0]) ** 2 + (c[1] - ocen[o, 1]) ** 2 + (c[2] - ocen[o, 2]) ** 2) \
                    - rho[bd] - orho[o]
            if gap >= Rp[o]:
                continue
            cand += 1
            if not placed:
                for r in range(3):
                    e0[r] = (Rot[k, r, 0] * ends[bd, 0, 0] + Rot[k, r, 1] * ends[bd, 0, 1]
                             + Rot[k, r, 2] * ends[bd, 0, 2] + Tr[k, r])
                    e1[r] = (Rot[k, r, 0] * ends[bd, 1, 0] + Rot[k, r, 1] * ends[bd, 1, 1]
                             + Rot[k, r, 2] * ends[bd, 1, 2] + Tr[k, r])
                placed = True
            a_o = closest_points(kd, oR[o], op[o], dim[o], e0, e1, sb, so, tmp, ts)
            nx, ny, nz = sb[0] - so[0], sb[1] - so[1], sb[2] - so[2]
            s = math.sqrt(nx * nx + ny * ny + nz * nz)
            if kd == HALFSPACE:  # signed: below the plane is negative
                s = ((sb[0] - op[o, 0]) * oR[o, 0, 2] + (sb[1] - op[o, 1]) * oR[o, 1, 2]
                     + (sb[2] - op[o, 2]) * oR[o, 2, 2])
                nx, ny, nz = oR[o, 0, 2], oR[o, 1, 2], oR[o, 2, 2]
            elif s > 0.0:
                nx, ny, nz = nx / s, ny / s, nz / s
            else:  # the axis touches the obstacle: the force is NaN there anyway
                nx, ny, nz = 0.0, 0.0, 1.0
            d = s - rad[bd] - a_o
            dist[p] = d
            wit[p, 2, 0], wit[p, 2, 1], wit[p, 2, 2] = nx, ny, nz
            wit[p, 0, 0], wit[p, 0, 1], wit[p, 0, 2] = sb[0] - rad[bd] * nx, sb[1] - rad[bd] * ny, sb[2] - rad[bd] * nz
            wit[p, 1, 0], wit[p, 1, 1], wit[p, 1, 2] = so[0] + a_o * nx, so[1] + a_o * ny, so[2] + a_o * nz
            if d < best:
                best, arg = d, p
            R, rr, kap = Rp[o], rp[o], gp[o]
            if d >= R:
                continue
            act += 1
            d2 = d * d if d > rr else 0.0  # a body inside the obstacle (d < 0) is inside r as well
            R2, r2 = R * R, rr * rr
            pot += kap * potential(d2, R2, r2)
            f = kap * coefficient(d2, R2, r2) * force_distance(d, rr)  # κ dV/dd, clamped inside r: away
            _apply(J, support, cols, bd, wit[p, 0], f * nx, f * ny, f * nz, tau)
    stats[MIN_D], stats[ARGMIN], stats[POTENTIAL], stats[CANDIDATES], stats[ACTIVE] = best, arg, pot, cand, act
