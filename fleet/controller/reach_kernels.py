r"""The reach certificate's distances at the measured q in one compiled call (:func:`reach_distances`).

The certificate (:mod:`fleet.controller.reach_certificate`) checks the control law, so it does not read the
law's kinematics pass or its barrier kernels' outputs: it runs its own forward kinematics and its own pair
loops on its own buffers. Per tick:

1. **forward kinematics** from the models' joint placements. Joint slot s (agents stacked, parents before
   children) has the fixed placement :math:`(R^0_s, p^0_s)` in its parent (the agent's base folded into
   the root joints) and a one-dof motion about or along its unit axis :math:`a_s` (joint frame): revolute
   :math:`R_s(\theta) = I + \sin\theta\,[a]_\times + (1 - \cos\theta)[a]_\times^2` (Rodrigues; an unbounded
   revolute joint stores :math:`(\cos\theta, \sin\theta)` in q), prismatic a translation :math:`a\,q`. So
   :math:`R^w_s = R^w_{\text{parent}} R^0_s R_s(q)` and :math:`o^w_s = R^w_{\text{parent}} p^0_s +
   o^w_{\text{parent}}`; the last slot is the world (identity), the parent of root joints and the slot of
   everything fixed to a base.
2. **points**: frame positions :math:`R^w_s p_f + o^w_s`; pair distances :math:`\|x_i - x_j\|`.
3. **bodies** (capsules; a sphere is a capsule of half-length 0) of different robots, and own-link pairs:
   the bounding spheres' gap :math:`g = \|c_a - c_b\| - \rho_a - \rho_b \le d`; where
   :math:`g - \delta_a - \delta_b < R` (δ the bodies' reach over the window) the exact
   :math:`d = \|s_a - s_b\| - r_a - r_b` of the axis segments' closest points
   (:func:`fleet.bodies.capsule_kernel.segment_closest`), elsewhere g (a lower bound: its floor stays ≥ R).
4. **obstacles**: every moving body (and obstacle point) against every obstacle, exact
   (:func:`fleet.bodies.obstacle_kernel.box_closest` in the box's frame;
   :func:`~fleet.bodies.obstacle_kernel.closest_points` for halfspaces, spheres, capsules, and cylinders by
   golden section to 2·10⁻¹² of the segment); a point is a segment of length 0 and radius 0.

Pairs with a shape this kernel does not handle (convex-hull bodies, mesh obstacles) are listed in ``todo``
for the caller's coal path, with the world shape placements ``H`` (B, 3, 4) of every body.

The readable Python/coal path this replaces is the oracle in ``tests/oracle.py`` (``reach_distances``);
``tests/test_reach_kernels.py`` checks that both give the same floors.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..bodies.capsule_kernel import segment_closest
from ..bodies.obstacle_kernel import BOX, HALFSPACE, MESH, box_closest, closest_points

_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)

#: Joint kinds of :func:`joint_placements`.
REVOLUTE, REVOLUTE_UNBOUNDED, PRISMATIC = 0, 1, 2
#: ``todo`` classes: a body pair, an own-link pair, an obstacle row.
TODO_BODIES, TODO_SELF, TODO_OBSTACLES = 0, 1, 2


@_jit
def joint_placements(q, parent, kind, axis, qi, R0, p0, Rot, Tr):
    """World rotations Rot (S+1, 3, 3) and origins Tr (S+1, 3) of every joint slot at q (Σ nq,) (step 1).

    parent (S,) the parent slot (S: the world); kind (S,) of :data:`REVOLUTE` ...; axis (S, 3) unit axes in
    the joint frame; qi (S,) the joint's first entry of q; R0 (S, 3, 3), p0 (S, 3) its fixed placement in
    its parent (base included for root joints). Row S (the world) must hold the identity and 0.
    """
    L = np.empty((3, 3))
    for s in range(parent.shape[0]):
        x, y, z = axis[s, 0], axis[s, 1], axis[s, 2]
        k = kind[s]
        if k == PRISMATIC:
            u = q[qi[s]]
            for r in range(3):
                for c in range(3):
                    L[r, c] = R0[s, r, c]
            px = p0[s, 0] + R0[s, 0, 0] * x * u + R0[s, 0, 1] * y * u + R0[s, 0, 2] * z * u
            py = p0[s, 1] + R0[s, 1, 0] * x * u + R0[s, 1, 1] * y * u + R0[s, 1, 2] * z * u
            pz = p0[s, 2] + R0[s, 2, 0] * x * u + R0[s, 2, 1] * y * u + R0[s, 2, 2] * z * u
        else:
            if k == REVOLUTE:
                cs, sn = math.cos(q[qi[s]]), math.sin(q[qi[s]])
            else:
                cs, sn = q[qi[s]], q[qi[s] + 1]
            t = 1.0 - cs
            J00, J01, J02 = cs + t * x * x, t * x * y - sn * z, t * x * z + sn * y
            J10, J11, J12 = t * x * y + sn * z, cs + t * y * y, t * y * z - sn * x
            J20, J21, J22 = t * x * z - sn * y, t * y * z + sn * x, cs + t * z * z
            for r in range(3):
                a0, a1, a2 = R0[s, r, 0], R0[s, r, 1], R0[s, r, 2]
                L[r, 0] = a0 * J00 + a1 * J10 + a2 * J20
                L[r, 1] = a0 * J01 + a1 * J11 + a2 * J21
                L[r, 2] = a0 * J02 + a1 * J12 + a2 * J22
            px, py, pz = p0[s, 0], p0[s, 1], p0[s, 2]
        m = parent[s]
        for r in range(3):
            b0, b1, b2 = Rot[m, r, 0], Rot[m, r, 1], Rot[m, r, 2]
            for c in range(3):
                Rot[s, r, c] = b0 * L[0, c] + b1 * L[1, c] + b2 * L[2, c]
            Tr[s, r] = b0 * px + b1 * py + b2 * pz + Tr[m, r]


@_jit
def _place(Rot, Tr, k, x, out):
    for r in range(3):
        out[r] = Rot[k, r, 0] * x[0] + Rot[k, r, 1] * x[1] + Rot[k, r, 2] * x[2] + Tr[k, r]


@_jit
def _pairs(first, second, R, W, rho, rad, capsule, move, dist, todo, n_todo, which):
    """Step 3 on the pairs (first, second) (K,) with sensing radii R (K,): distances into dist (K,); returns the
    new length of ``todo``."""
    cl = np.empty((2, 3))
    for k in range(first.shape[0]):
        a, b = first[k], second[k]
        gx, gy, gz = W[a, 2, 0] - W[b, 2, 0], W[a, 2, 1] - W[b, 2, 1], W[a, 2, 2] - W[b, 2, 2]
        gap = math.sqrt(gx * gx + gy * gy + gz * gz) - rho[a] - rho[b]
        dist[k] = gap
        if not gap - move[a] - move[b] < R[k]:
            continue
        if not (capsule[a] and capsule[b]):
            todo[n_todo, 0], todo[n_todo, 1] = which, k
            n_todo += 1
            continue
        segment_closest(W[a, 0], W[a, 1], W[b, 0], W[b, 1], cl)
        nx, ny, nz = cl[0, 0] - cl[1, 0], cl[0, 1] - cl[1, 1], cl[0, 2] - cl[1, 2]
        dist[k] = math.sqrt(nx * nx + ny * ny + nz * nz) - rad[a] - rad[b]
    return n_todo


@_jit
def _obstacles(orow, X, W, rad, capsule, kind, oR, op, dim, dist, todo, n_todo):
    """Step 4: row m of ``orow`` (M, 2) is a body (0, b) or a point (1, row of X); dist (M * O,)."""
    n_obs = kind.shape[0]
    sb, so, tmp, ts = np.empty(3), np.empty(3), np.empty((4, 3)), np.empty(8)
    e0, e1, la, lb = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for m in range(orow.shape[0]):
        point, b = orow[m, 0] == 1, orow[m, 1]
        for r in range(3):
            e0[r], e1[r] = (X[b, r], X[b, r]) if point else (W[b, 0, r], W[b, 1, r])
        r_b = 0.0 if point else rad[b]
        for o in range(n_obs):
            p = m * n_obs + o
            kd = kind[o]
            if kd == MESH or not (point or capsule[b]):
                dist[p] = math.nan
                todo[n_todo, 0], todo[n_todo, 1] = TODO_OBSTACLES, p
                n_todo += 1
                continue
            if kd == BOX:  # in the box's frame x' = Rᵀ(x − p), where the distance is the same
                for r in range(3):
                    la[r] = (oR[o, 0, r] * (e0[0] - op[o, 0]) + oR[o, 1, r] * (e0[1] - op[o, 1])
                             + oR[o, 2, r] * (e0[2] - op[o, 2]))
                    lb[r] = (oR[o, 0, r] * (e1[0] - op[o, 0]) + oR[o, 1, r] * (e1[1] - op[o, 1])
                             + oR[o, 2, r] * (e1[2] - op[o, 2]))
                box_closest(dim[o], la, lb, sb, so, ts)
                dist[p] = math.sqrt((sb[0] - so[0]) ** 2 + (sb[1] - so[1]) ** 2 + (sb[2] - so[2]) ** 2) - r_b
                continue
            a_o = closest_points(kd, oR[o], op[o], dim[o], e0, e1, sb, so, tmp, ts)
            if kd == HALFSPACE:  # signed: below the plane is negative
                s = ((sb[0] - op[o, 0]) * oR[o, 0, 2] + (sb[1] - op[o, 1]) * oR[o, 1, 2]
                     + (sb[2] - op[o, 2]) * oR[o, 2, 2])
            else:
                s = math.sqrt((sb[0] - so[0]) ** 2 + (sb[1] - so[1]) ** 2 + (sb[2] - so[2]) ** 2)
            dist[p] = s - r_b - a_o
    return n_todo


@_jit
def reach_distances(q, delta, parent, kind, axis, qi, R0, p0, Rot, Tr, fslot, fpos, X, pi, pj, dpts, bslot, local,
                    ends, cen, rho, rad, capsule, brow, W, H, move, bI, bJ, bR, dbod, sI, sJ, sR, dself, orow, okind,
                    oR, op, odim, dobs, todo, n_todo):
    """One tick's distances (module docstring); writes its outputs.

    Args:
        q: the measured configurations, agents stacked (Σ nq,); delta: the movers' reach (rows + 1,) [m]
            (last entry 0: a static partner).
        parent, kind, axis, qi, R0, p0, Rot, Tr: :func:`joint_placements`'s.
        fslot, fpos: per frame its joint slot (F,) and its position in that joint's frame (F, 3); X: output
            (F, 3) world positions. pi, pj: the point pairs (rows of X, Kp,); dpts: output (Kp,).
        bslot: per body its slot (B,); local: its shape frame in the joint frame (B, 3, 4); ends, cen: its
            axis ends (B, 2, 3) and bounding-sphere centre (B, 3) in the joint frame; rho, rad: bounding and
            capsule radii (B,); capsule: (B,) whether step 3 handles it; brow: its mover row (B,) in delta.
        W: output (B, 3, 3) world axis ends and centre; H: output (B, 3, 4) world shape placements;
            move: output (B,) δ of each body.
        bI, bJ, bR, dbod: the pairs of different robots, their R_ab (K,), output distances (K,);
        sI, sJ, sR, dself: the same for own-link pairs.
        orow: (M, 2) the obstacle class's rows, (0, body) or (1, row of X); okind, oR, op, odim: the obstacles
            as :func:`fleet.bodies.obstacle_kernel.obstacle_forces` takes them; dobs: output (M * O,).
        todo: output (≥ pairs, 2) the (class, index) of the pairs left to coal (NaN or the gap written);
            n_todo: output (1,) their number.
    """
    joint_placements(q, parent, kind, axis, qi, R0, p0, Rot, Tr)
    for f in range(fslot.shape[0]):
        _place(Rot, Tr, fslot[f], fpos[f], X[f])
    for k in range(pi.shape[0]):
        a, b = pi[k], pj[k]
        dpts[k] = math.sqrt((X[a, 0] - X[b, 0]) ** 2 + (X[a, 1] - X[b, 1]) ** 2 + (X[a, 2] - X[b, 2]) ** 2)
    for b in range(bslot.shape[0]):
        s = bslot[b]
        _place(Rot, Tr, s, ends[b, 0], W[b, 0])
        _place(Rot, Tr, s, ends[b, 1], W[b, 1])
        _place(Rot, Tr, s, cen[b], W[b, 2])
        for r in range(3):
            for c in range(4):
                H[b, r, c] = Rot[s, r, 0] * local[b, 0, c] + Rot[s, r, 1] * local[b, 1, c] \
                    + Rot[s, r, 2] * local[b, 2, c]
            H[b, r, 3] += Tr[s, r]
        move[b] = delta[brow[b]]
    n = _pairs(bI, bJ, bR, W, rho, rad, capsule, move, dbod, todo, 0, TODO_BODIES)
    n = _pairs(sI, sJ, sR, W, rho, rad, capsule, move, dself, todo, n, TODO_SELF)
    n_todo[0] = _obstacles(orow, X, W, rad, capsule, okind, oR, op, odim, dobs, todo, n)


@_jit
def reach_distances_bound(b):  # pragma: no cover - compiled
    """:func:`reach_distances` with every argument bound once (:class:`fleet.mathematics.bound_call.Bound`)."""
    reach_distances(*b.args)
