r"""A certified σ_min ≤ λ_min(M(q)) for every q within the joint limits, by articulated-body pivots.

**The test at one level t.** For a tree of revolute joints with body spatial inertias 𝕄_i (6×6, in
joint i's frame, pinocchio's [v; ω] order), axes S_i and X_i(q_i) the motion transform from the
parent's frame to i's, q̇ᵀ(M(q) − tI)q̇ = Σ_i V_iᵀ𝕄_iV_i − t‖q̇‖², V_i = X_iV_parent + S_iq̇_i.
Minimising over q̇_i from the leaves up (the articulated-body recursion with armature −t):

.. math:: I^A_i = 𝕄_i + \sum_{c \in children(i)} X_c^T I^a_c X_c, \quad
          D_i = S_i^T I^A_i S_i + \mathrm{armature}_i - t, \quad
          I^a_i = I^A_i - \frac{I^A_i S_i S_i^T I^A_i}{D_i},

and M(q) ≻ tI ⟺ D_i > 0 for every i (the D_i are the pivots of a triangular factorisation).
vᵀI^a v = min_x (v + S x)ᵀI^A(v + S x) − t x² is monotone in I^A (Loewner order), so Loewner
*lower* bounds can replace every I^a: if L_c ⪯ I^a_c(q) for all q in a box, D_i > 0 computed
from them holds for every q in the box.

**A box of angles** θ_c ± w_c (every non-root joint c: a root joint's angle moves the whole
subtree rigidly and changes nothing). X_c(θ) = Rot(δ)Rot(θ_c)P_c with Rot(x) = diag(R(x)ᵀ, R(x)ᵀ),
R the rotation about the axis a_c, δ = θ − θ_c, P_c the fixed placement. With
Rot(δ) = I + sB₁ + uB₂ (s = sin δ, u = 1 − cos δ, B₁ = −diag([a]×, [a]×), B₂ = diag([a]×², [a]×²))

.. math:: Rot(δ)^T L Rot(δ) - L = s K_1 + u K_2 + s^2 K_3 + s u K_4 + u^2 K_5
          = s K_1 + u (K_2 + 2K_3) + s u K_4 + u^2 (K_5 - K_3)
          \succeq -\big(\bar s|K_1| + \bar s\bar u|K_4| + \bar u(K_2 + 2K_3)^- + \bar u^2(K_5 - K_3)^-\big)
          =: -E(L, w)

(s² = 2u − u²; K₂ + 2K₃ is the second derivative at δ = 0, where the two cancel):
|K| = (K²)^{1/2} the matrix absolute value where the coefficient changes sign (cK ⪰ −|c||K|), K⁻
the negative part where it is ≥ 0, s̄ = sin min(w, π/2) and ū = 1 − cos min(w, π) the largest for
|δ| ≤ w. So X_c(θ)ᵀL_cX_c(θ) ⪰ P_cᵀRot(θ_c)ᵀ(L_c − E(L_c, w_c))Rot(θ_c)P_c for the whole
interval: one matrix per level, and each level sees one angle (no product of intervals). A root's
pivot reads the terms as scalars yᵀK'_ky instead (y its axis in the child's frame: only it loses).

**The search** keeps t = ``factor`` × (the smallest λ_min(M(q_c)) met so far: a value M attains),
halves a failing box along the angle whose width costs its margin most (the margin gained when that
half-width alone is 0), and returns t once every box passes (None past ``max_boxes``). The answer
is a proved lower bound within ``factor`` of an attained value. Floating point: the recursion and
the eigendecompositions are not rounded outward; a pivot passes only above 10⁻⁹ × its scale
S_iᵀ𝕄_iS_i, far above their rounding (~10⁻¹⁵ relative).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

PIVOT_MARGIN = 1e-9  # relative slack a pivot must clear (rounding of the 6×6 recursion is ~1e-15)


@dataclass(frozen=True)
class SigmaMinResult:
    """``bound`` (None if not proved) ≤ λ_min(M(q)) for every q; ``attained``: the smallest λ_min(M(q_c))
    met (an upper bound on inf_q λ_min); ``boxes``: boxes tested."""

    bound: float | None
    attained: float
    boxes: int


@dataclass(frozen=True)
class Tree:
    """What the test needs of a revolute tree: per joint i = 1..n (index 0 unused) its parent, axis a_i
    (joint frame), spatial inertia 𝕄_i (6, 6), placement motion transform P_i = (jointPlacement)⁻¹.action,
    armature; ``angles``: the non-root joints (box dimensions); ``lower``, ``upper`` their limits [rad]."""

    parents: tuple[int, ...]
    axes: np.ndarray
    inertias: np.ndarray
    placements: np.ndarray
    armature: np.ndarray
    angles: tuple[int, ...]
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def from_model(cls, model: pin.Model) -> Tree | None:
        """None unless every joint is revolute with nv = 1 (bounded or continuous)."""
        n = model.njoints
        axes, inertias, placements = np.zeros((n, 3)), np.zeros((n, 6, 6)), np.zeros((n, 6, 6))
        for i in range(1, n):
            jm = model.joints[i]
            if jm.nv != 1 or not jm.shortname().startswith("JointModelR"):
                return None
            jd = jm.createData()
            jm.calc(jd, pin.neutral(model)[jm.idx_q:jm.idx_q + jm.nq])
            S = np.array(jd.S).reshape(6)
            if np.linalg.norm(S[:3]) > 1e-12 or abs(np.linalg.norm(S[3:]) - 1) > 1e-12:
                return None
            axes[i] = S[3:]
            inertias[i] = np.array(model.inertias[i].matrix())
            placements[i] = np.array(model.jointPlacements[i].inverse().action)
        angles = tuple(k for k in range(1, n) if model.parents[k] != 0)
        lo, hi = np.full(len(angles), -np.pi), np.full(len(angles), np.pi)
        for a, k in enumerate(angles):  # a limit spanning ≥ 2π (or none) is one whole period
            i = model.idx_qs[k]
            low, up = float(model.lowerPositionLimit[i]), float(model.upperPositionLimit[i])
            if model.joints[k].nq == 1 and np.isfinite(low) and np.isfinite(up) and 0 <= up - low < 2 * np.pi:
                lo[a], hi[a] = low, up
        arm = np.zeros(n)
        arm[1:] = [float(model.armature[model.idx_vs[i]]) for i in range(1, n)]
        return cls(tuple(int(p) for p in model.parents), axes, inertias, placements, arm, angles, lo, hi)


def _cross(a: np.ndarray) -> np.ndarray:
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _rot(axis: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rot(θ) = diag(R(θ)ᵀ, R(θ)ᵀ), shape (B, 6, 6), R the rotation by θ about ``axis``."""
    A = _cross(axis)
    s, u = np.sin(theta)[:, None, None], (1 - np.cos(theta))[:, None, None]
    Rt = np.eye(3) - s * A + u * (A @ A)
    out = np.zeros((len(theta), 6, 6))
    out[:, :3, :3] = Rt
    out[:, 3:, 3:] = Rt
    return out


def _abs(K: np.ndarray) -> np.ndarray:
    """Matrix absolute value (K²)^{1/2} of symmetric matrices, shape (B, 6, 6)."""
    lam, U = np.linalg.eigh(0.5 * (K + np.swapaxes(K, -1, -2)))
    return np.einsum("bij,bj,bkj->bik", U, np.abs(lam), U)


def _rotation_terms(L: np.ndarray, axis: np.ndarray) -> list[np.ndarray]:
    """K₁, K₂ + 2K₃, K₄, K₅ − K₃ of Rot(δ)ᵀLRot(δ) − L = sK₁ + uK₂ + s²K₃ + suK₄ + u²K₅, regrouped
    with s² = 2u − u² (K₂ + 2K₃ is the second derivative at δ = 0: the terms cancel), each (B, 6, 6)."""
    A = _cross(axis)
    B1, B2 = np.zeros((6, 6)), np.zeros((6, 6))
    B1[:3, :3] = B1[3:, 3:] = -A
    B2[:3, :3] = B2[3:, 3:] = A @ A
    LB1, LB2 = L @ B1, L @ B2
    cross = B1.T @ LB2
    K3 = B1.T @ LB1
    return [LB1 + np.swapaxes(LB1, -1, -2), LB2 + np.swapaxes(LB2, -1, -2) + 2 * K3,
            cross + np.swapaxes(cross, -1, -2), B2.T @ LB2 - K3]


def _coefficient_bounds(w: np.ndarray) -> list[np.ndarray]:
    """Largest |s|, u, |s|u, u² over |δ| ≤ w (s = sin δ, u = 1 − cos δ), each shape (B,)."""
    s = np.sin(np.minimum(w, np.pi / 2))
    u = 1 - np.cos(np.minimum(w, np.pi))
    return [s, u, s * u, u * u]


def _rotation_loss(L: np.ndarray, axis: np.ndarray, w: np.ndarray) -> np.ndarray:
    """E(L, w) ⪰ 0 with Rot(δ)ᵀLRot(δ) − L ⪰ −E for every |δ| ≤ w, shape (B, 6, 6): |K| for the
    terms whose coefficient changes sign (s, su), the negative part K⁻ for those ≥ 0 (u, u²)."""
    s, u, su, uu = _coefficient_bounds(w)
    K1, K2, K4, K5 = _rotation_terms(L, axis)
    return (s[:, None, None] * _abs(K1) + su[:, None, None] * _abs(K4)
            + u[:, None, None] * _negative_part(K2) + uu[:, None, None] * _negative_part(K5))


def _negative_part(K: np.ndarray) -> np.ndarray:
    """K⁻ ⪰ 0 with K ⪰ −K⁻ (symmetric K, (B, 6, 6)): the negative eigenvalues' part."""
    lam, U = np.linalg.eigh(0.5 * (K + np.swapaxes(K, -1, -2)))
    return np.einsum("bij,bj,bkj->bik", U, np.maximum(-lam, 0.0), U)


def _quadratic_low(L: np.ndarray, axis: np.ndarray, w: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A lower bound on yᵀRot(δ)ᵀLRot(δ)y over |δ| ≤ w (y: (B, 6)), shape (B,): the scalar form of
    :func:`_rotation_loss` (only this direction loses), for the pivots of root joints."""
    def quad(K):
        return np.einsum("bi,bij,bj->b", y, K, y)
    s, u, su, uu = _coefficient_bounds(w)
    k1, k2, k4, k5 = (quad(k) for k in _rotation_terms(L, axis))
    return (quad(L) - s * np.abs(k1) - su * np.abs(k4) + u * np.minimum(k2, 0.0)
            + uu * np.minimum(k5, 0.0))


def pivots_positive(tree: Tree, centre: np.ndarray, half: np.ndarray, t: float) -> np.ndarray:
    """Per box (centre, half: (B, len(angles)) [rad]): every pivot D_i > 0 at level t, proved for the
    whole box (module docstring), shape (B,) bool."""
    return pivot_margin(tree, centre, half, t) > 0


def pivot_margin(tree: Tree, centre: np.ndarray, half: np.ndarray, t) -> np.ndarray:
    """min_i (D_i − 10⁻⁹ scale_i)/scale_i over the box's proved pivot bounds, shape (B,): > 0 proves
    M(q) ≻ tI on the box (scale_i = S_iᵀ𝕄_iS_i + armature_i). ``t`` a scalar, or per tree joint (n,)
    (index 0 unused): then M(q) ≻ diag(t_1..t_n), the recursion with armature_i − t_i."""
    B, n = centre.shape[0], len(tree.parents)
    shift = np.broadcast_to(np.asarray(t, dtype=float), (n,))
    col = {k: a for a, k in enumerate(tree.angles)}
    IA = np.broadcast_to(tree.inertias, (B, n, 6, 6)).copy()
    root_pivot = np.zeros((B, n))  # root joints: Σ_c lower bounds of S_pᵀX_cᵀL_cX_cS_p (scalars)
    margin = np.full(B, np.inf)
    for i in range(n - 1, 0, -1):  # children have larger indices than their parents (pinocchio)
        S = np.zeros(6)
        S[3:] = tree.axes[i]
        IS = IA[:, i] @ S  # (B, 6)
        scale = float(S @ tree.inertias[i] @ S) + tree.armature[i]
        D = IS @ S + root_pivot[:, i] + tree.armature[i] - shift[i]
        scale = max(scale, 1e-300)
        margin = np.minimum(margin, D / scale - PIVOT_MARGIN)
        p = tree.parents[i]
        if p == 0:
            continue
        Dsafe = np.where(D > 0, D, 1.0)
        La = IA[:, i] - np.einsum("bi,bj->bij", IS, IS) / Dsafe[:, None, None]
        a = col[i]
        X = _rot(tree.axes[i], centre[:, a]) @ tree.placements[i]
        if tree.parents[p] == 0:  # only the root's pivot reads this term: keep it scalar
            Sp = np.zeros(6)
            Sp[3:] = tree.axes[p]
            root_pivot[:, p] += _quadratic_low(La, tree.axes[i], half[:, a], X @ Sp)
        else:
            La = La - _rotation_loss(La, tree.axes[i], half[:, a])
            IA[:, p] += np.swapaxes(X, -1, -2) @ La @ X
    return margin


def certify_sigma_min(model: pin.Model, factor: float = 0.95, max_boxes: int = 20_000,
                      chunk: int = 1024) -> SigmaMinResult | None:
    """The branch-and-bound of the module docstring (None for joints it does not cover)."""
    tree = Tree.from_model(model)
    if tree is None:
        return None
    return _certify(model, tree, lambda M: float(np.linalg.eigvalsh(M)[0]), np.ones(len(tree.parents)), factor,
                    max_boxes, chunk)


def certify_inverse_diagonal(model: pin.Model, k: int, factor: float = 0.95, max_boxes: int = 20_000,
                             chunk: int = 1024) -> SigmaMinResult | None:
    r"""A proved ``bound`` s ≤ 1/(M(q)⁻¹)_kk for every q, i.e. (M(q)⁻¹)_kk ≤ 1/s (velocity index k).

    M − s e_ke_kᵀ ≻ 0 ⟺ 1 − s e_kᵀM⁻¹e_k > 0 (Schur complement), and M − s e_ke_kᵀ is M with joint k's
    armature lowered by s: the same pivot test as σ_min with the shift on one joint only, at
    s = ``factor`` × the smallest 1/(M(q_c)⁻¹)_kk met. None for joints the tree does not cover."""
    tree = Tree.from_model(model)
    if tree is None or not 0 <= k < model.nv:
        return None
    joint = next(j for j in range(1, model.njoints) if model.joints[j].idx_v == k)
    direction = np.zeros(len(tree.parents))
    direction[joint] = 1.0
    return _certify(model, tree, lambda M: 1.0 / float(np.linalg.inv(M)[k, k]), direction, factor, max_boxes, chunk)


def sampled_inverse_diagonal(model: pin.Model, samples: int = 64, seed: int = 0) -> np.ndarray | None:
    """min over the centre of the limits and ``samples`` seeded random configurations of 1/(M(q)⁻¹)_kk, shape
    (nv,): values M attains, so every proved lower bound (e.g. :func:`certify_inverse_diagonal`'s) is below
    them (None for joints the tree does not cover)."""
    tree = Tree.from_model(model)
    if tree is None:
        return None
    data, q0 = model.createData(), pin.neutral(model)
    rng = np.random.default_rng(seed)
    random = rng.uniform(tree.lower, tree.upper, (samples, len(tree.angles)))
    angles = np.vstack([0.5 * (tree.lower + tree.upper), random])
    out = np.full(model.nv, np.inf)
    for x in angles:
        inv = np.linalg.inv(pin.crba(model, data, _configuration(model, q0, tree.angles, x)))
        out = np.minimum(out, 1.0 / np.diag(inv))
    return out


def _certify(model: pin.Model, tree: Tree, measure, direction: np.ndarray, factor: float, max_boxes: int,
             chunk: int) -> SigmaMinResult:
    """The search of the module docstring for M(q) ≻ t·diag(direction), t = factor × min ``measure(M(q_c))``."""
    data, q0 = model.createData(), pin.neutral(model)
    d = len(tree.angles)
    stack = [(0.5 * (tree.lower + tree.upper)[None, :], 0.5 * (tree.upper - tree.lower)[None, :])]
    attained, boxes = np.inf, 0
    while stack:
        c, w = stack.pop()
        if len(c) > chunk:
            stack.append((c[chunk:], w[chunk:]))
            c, w = c[:chunk], w[:chunk]
        boxes += len(c)
        if boxes > max_boxes:
            return SigmaMinResult(None, attained, boxes)
        for x in c:
            q = _configuration(model, q0, tree.angles, x)
            attained = min(attained, measure(pin.crba(model, data, q)))
        if not d:
            continue
        t = factor * attained * direction
        margin = pivot_margin(tree, c, w, t)
        bad = margin <= 0
        if bad.any():
            stack.append(_split(tree, c[bad], w[bad], t, margin[bad]))
    return SigmaMinResult(factor * attained, attained, boxes)


def _configuration(model: pin.Model, q0: np.ndarray, joints, angles) -> np.ndarray:
    """q with the given angles at ``joints`` (continuous joints stored as (cos, sin))."""
    q = q0.copy()
    for k, x in zip(joints, angles, strict=True):
        i = model.idx_qs[k]
        if model.joints[k].nq == 2:
            q[i], q[i + 1] = np.cos(x), np.sin(x)
        else:
            q[i] = x
    return q


def _split(tree: Tree, c: np.ndarray, w: np.ndarray, t: float, margin: np.ndarray):
    """Halve each failing box along the angle whose width costs its margin most (the gain when that
    half-width alone is set to 0: one test per angle), shapes (2B, d)."""
    gains = np.empty_like(w)
    for k in range(w.shape[1]):
        wk = w.copy()
        wk[:, k] = 0.0
        gains[:, k] = pivot_margin(tree, c, wk, t) - margin
    j = np.argmax(gains, axis=1)
    idx = np.arange(len(c))
    w2 = w.copy()
    w2[idx, j] *= 0.5
    c1, c2 = c.copy(), c.copy()
    c1[idx, j] -= w2[idx, j]
    c2[idx, j] += w2[idx, j]
    return np.concatenate([c1, c2]), np.concatenate([w2, w2])
