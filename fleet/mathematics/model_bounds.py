r"""A bound on ‖M(q)‖ that holds for every configuration, from the model's constants.

For a chain of rigid bodies, M(q) = Σ_l (m_l J_{v,l}ᵀJ_{v,l} + J_{ω,l}ᵀ I_l J_{ω,l}) + diag(armature),
J_{v,l} the Jacobian of body l's centre of mass, J_{ω,l} of its angular velocity, I_l its
inertia about the centre of mass (world-aligned). M ⪰ 0, so ‖M‖ ≤ tr M, and

.. math:: \operatorname{tr} M = \sum_l \Big(m_l\|J_{v,l}\|_F^2 + \sum_{j \preceq l} a_j^T I_l a_j\Big)
          + \sum_j \mathrm{armature}_j
          \le \sum_l \Big(m_l \sum_{j \preceq l} \ell_{jl}^2 + n^{rev}_l\,\lambda_{max}(I_l)\Big)
          + \sum_j \mathrm{armature}_j,

over the joints j on the path to body l: a revolute joint's column of J_{v,l} is a_j × (c_l − p_j),
of norm ≤ ℓ_jl ≥ ‖c_l − p_j‖, and its column of J_{ω,l} the unit axis a_j; a prismatic joint's
columns are a_j (norm 1) and 0. ℓ_jl is the sum of the fixed offsets (joint placements) from
joint j to body l plus the centre-of-mass lever of l, plus the largest travel of every prismatic
joint between them (triangle inequality: true for every q). Joints with nv > 1 (free flyer,
spherical) are not covered (None).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .sigma_min import Tree, certify_sigma_min

SIGMA_MIN_FACTOR = 0.95  # the certified σ_min is ≥ this × a value λ_min(M(q)) attains


def _joint_kind(jm) -> str | None:
    name = jm.shortname()
    if jm.nv != 1:
        return None
    if "RevoluteUnbounded" in name or name.startswith("JointModelR"):
        return "revolute"
    if name.startswith("JointModelP"):
        return "prismatic"
    return None


def _kinds_and_travels(model: pin.Model) -> tuple[list, np.ndarray] | None:
    """Per joint (index 0: the universe, None) its kind, and the largest |q| a prismatic joint reaches
    within its limits [m] (inf without finite limits; 0 for revolute joints); None for unsupported joints."""
    kinds = [None] + [_joint_kind(model.joints[i]) for i in range(1, model.njoints)]
    if any(k is None for k in kinds[1:]):
        return None
    travel = np.zeros(model.njoints)
    for i in range(1, model.njoints):
        if kinds[i] == "prismatic":
            q = model.idx_qs[i]
            t = max(abs(model.lowerPositionLimit[q]), abs(model.upperPositionLimit[q]))
            travel[i] = t if np.isfinite(t) else np.inf
    return kinds, travel


def mass_trace_bound(model: pin.Model) -> float | None:
    """Upper bound on tr M(q) ≥ ‖M(q)‖ for every q [kg m² or kg] (None for unsupported joints)."""
    kt = _kinds_and_travels(model)
    if kt is None:
        return None
    kinds, travel = kt
    total = float(np.sum(model.armature)) if hasattr(model, "armature") else 0.0
    for body in range(1, model.njoints):
        inertia = model.inertias[body]
        m = float(inertia.mass)
        lam = float(np.linalg.eigvalsh(np.asarray(inertia.inertia))[-1])
        chain = []
        j = body
        while j > 0:
            chain.append(j)
            j = model.parents[j]
        # ℓ_jl for each joint j on the chain: offsets from j down to body, plus the lever
        length, lengths = float(np.linalg.norm(inertia.lever)), {}
        for j in chain:  # from the body up to the root
            lengths[j] = length
            length += float(np.linalg.norm(model.jointPlacements[j].translation)) + travel[j]
        n_rev = sum(1 for j in chain if kinds[j] == "revolute")
        for j in chain:
            total += m * (lengths[j] ** 2 if kinds[j] == "revolute" else 1.0)
        total += n_rev * lam
    return total if np.isfinite(total) else None


def certified_sigma_max(robot) -> tuple[float | None, str]:
    """(σ̄ ≥ ‖M(q)‖ for every q, how): exact λ_max(M) for all-prismatic chains (M constant),
    else :func:`mass_trace_bound`; None for unsupported joints."""
    model = robot.model
    kinds = [_joint_kind(model.joints[i]) for i in range(1, model.njoints)]
    if kinds and all(k == "prismatic" for k in kinds):
        M = robot.mass_matrix(pin.neutral(model))
        return float(np.linalg.eigvalsh(M)[-1]), "exact: prismatic joints only, M constant"
    bound = mass_trace_bound(model)
    if bound is None:
        return None, "not certified: a joint with nv > 1"
    return bound, "certified: tr M bounded from link masses, inertias and joint-to-CoM distances"


def _chain_lengths(model: pin.Model, body: int, kinds, travel) -> tuple[list[int], dict[int, float]]:
    """Joints from the root to ``body`` (root first) and ℓ_jl ≥ ‖c_l − p_j‖ for each."""
    chain, j = [], body
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    length, lengths = float(np.linalg.norm(model.inertias[body].lever)), {}
    for j in chain:
        lengths[j] = length
        length += float(np.linalg.norm(model.jointPlacements[j].translation)) + travel[j]
    return chain[::-1], lengths


def coriolis_bound(model: pin.Model) -> float | None:
    """k_C of :func:`mass_derivative_bounds`: (3/2)√(Σ_k T_k²) (None for unsupported joints)."""
    T = mass_derivative_bounds(model)
    return None if T is None else float(1.5 * np.sqrt(np.sum(T**2)))


def mass_derivative_bounds(model: pin.Model) -> np.ndarray | None:
    r"""T_k ≥ ‖∂M/∂q_k‖_F for every q, shape (nv,), and through it k_C with ‖C(q, q̇)‖ ≤ k_C‖q̇‖.

    With T_k ≥ ‖∂M/∂q_k‖_F and c_ijk = ½(∂_kM_ij + ∂_jM_ik − ∂_iM_jk),
    √(Σ_k ‖C(q, e_k)‖_F²) ≤ (3/2)√(Σ_k T_k²) (each of the three terms is a rearrangement of the
    tensor ∂M). T_k sums over the bodies 2m_l‖∂_kJ_v‖_F‖J_v‖_F + 2λ_I‖∂_kJ_ω‖_F‖J_ω‖_F + 2λ_I‖J_ω‖_F²
    (∂(R I Rᵀ)/∂q_k = [a_k]×RIRᵀ − RIRᵀ[a_k]×), with the columns' derivatives bounded by the
    rotations they ride on: ‖∂_k(a_j × (c − p_j))‖ ≤ 2ℓ_jl (k ≺ j), ℓ_jl (k = j), ℓ_kl (j ≺ k);
    ‖∂_k a_j‖ ≤ 1 (k ≺ j); prismatic k contribute 1 where they move c (j ≺ k).
    """
    kt = _kinds_and_travels(model)
    if kt is None or not np.all(np.isfinite(kt[1])):
        return None
    kinds, travel = kt
    T = np.zeros(model.njoints)
    for body in range(1, model.njoints):
        chain, ell = _chain_lengths(model, body, kinds, travel)
        m = float(model.inertias[body].mass)
        lam = float(np.linalg.eigvalsh(np.asarray(model.inertias[body].inertia))[-1])
        rev = [j for j in chain if kinds[j] == "revolute"]
        jv = np.sqrt(sum(ell[j] ** 2 if kinds[j] == "revolute" else 1.0 for j in chain))
        jw = np.sqrt(len(rev))
        for pos_k, k in enumerate(chain):
            dv2, dw2 = 0.0, 0.0
            for pos_j, j in enumerate(chain):
                if kinds[j] == "revolute":
                    if pos_k < pos_j:
                        dv2 += (2.0 * ell[j]) ** 2 if kinds[k] == "revolute" else 0.0
                        dw2 += 1.0 if kinds[k] == "revolute" else 0.0
                    elif pos_k == pos_j:
                        dv2 += ell[j] ** 2
                    else:
                        dv2 += (ell[k] if kinds[k] == "revolute" else 1.0) ** 2
                elif pos_k < pos_j and kinds[k] == "revolute":  # prismatic j: its axis turns with k
                    dv2 += 1.0
            di = 2.0 * lam if kinds[k] == "revolute" else 0.0
            T[k] += 2.0 * m * np.sqrt(dv2) * jv + 2.0 * lam * np.sqrt(dw2) * jw + di * jw * jw
    return T[1:]


def sigma_min_covered(robot) -> bool:
    """Whether :func:`certified_sigma_min` can prove anything for ``robot``: all-prismatic chains,
    revolute trees (:class:`fleet.mathematics.sigma_min.Tree`), or a positive armature."""
    model = robot.model
    kinds = [_joint_kind(model.joints[i]) for i in range(1, model.njoints)]
    return bool((kinds and all(k == "prismatic" for k in kinds)) or Tree.from_model(model) is not None
                or (model.nv and float(np.min(model.armature)) > 0))


def certified_sigma_min(robot, max_evaluations: int = 4000) -> float | None:
    r"""σ_min ≤ λ_min(M(q)) for every q within the joint limits, or None when not proved.

    Exact for all-prismatic chains (M constant). Revolute trees: the articulated-body
    branch-and-bound of :mod:`fleet.mathematics.sigma_min` (M(q) ≻ tI ⟺ every pivot of the
    recursion with armature −t is positive, proved per box of angles, t = 0.95 × the smallest
    λ_min(M) met), over at most ``max_evaluations`` boxes; None past it or for other joints (then
    min_j armature_j when > 0, which M ⪰ diag(armature) always gives).
    """
    model = robot.model
    kinds = [_joint_kind(model.joints[i]) for i in range(1, model.njoints)]
    armature = float(np.min(model.armature)) if model.nv else 0.0
    if kinds and all(k == "prismatic" for k in kinds):
        return float(np.linalg.eigvalsh(robot.mass_matrix(pin.neutral(model)))[0])
    res = certify_sigma_min(model, factor=SIGMA_MIN_FACTOR, max_boxes=max_evaluations)
    if res is None or res.bound is None:
        return armature if armature > 0 else None
    return max(res.bound, armature)


def _levers_to(model: pin.Model, joint: int, rho: float, kinds, travel) -> np.ndarray:
    """ℓ (nv,) of :func:`point_levers` for points within ρ [m] of joint ``joint``'s frame origin."""
    ell = np.zeros(model.nv)
    length, j = float(rho), joint
    while j > 0:  # from the point's joint up to the root: ℓ_j = ρ + Σ_{m below j} (‖t_m‖ + travel_m)
        v = model.joints[j].idx_v
        ell[v] = length if kinds[j] == "revolute" else 1.0
        length += float(np.linalg.norm(model.jointPlacements[j].translation)) + travel[j]
        j = model.parents[j]
    return ell


def point_levers(model: pin.Model, joint: int, rho: float) -> np.ndarray | None:
    r"""ℓ (nv,) with ‖p(t) − p(0)‖ ≤ Σ_k ℓ_k ∫₀ᵗ|q̇_k| for every point p rigidly attached to joint
    ``joint``'s frame within ρ [m] of its origin, along every motion q(·) [m/rad or 1] (None for
    unsupported joints or unbounded prismatic travel).

    ṗ = Σ_k q̇_k J_k(p): a revolute joint k on the path from the root moves p by a_k × (p − o_k), of norm
    ≤ ‖p − o_k‖ ≤ ρ + Σ_{m between k and the joint} (‖t_m‖ + travel_m) (t_m the fixed placement of
    joint m in its parent, travel_m the largest |q_m| of a prismatic joint m: the triangle inequality
    along the chain, true for every q); a prismatic one by its unit axis (ℓ_k = 1). Joints off the
    path do not move p (ℓ_k = 0). ``joint = 0`` (the universe: fixed to the base) gives ℓ = 0.
    """
    kt = _kinds_and_travels(model)
    if kt is None or not np.all(np.isfinite(kt[1])):
        return None
    return _levers_to(model, int(joint), float(rho), *kt)


def gravity_jacobian_bound(model: pin.Model) -> float | None:
    r"""L_g ≥ ‖∂g/∂q‖₂ for every q [N·m/rad], so ‖g(q') − g(q)‖ ≤ L_g ∫‖q̇‖ along any motion from q
    to q' (None for unsupported joints or unbounded prismatic travel).

    g = ∇U with U(q) = −Σ_l m_l γᵀc_l(q) (γ the model's gravity), so ∂g/∂q = ∇²U, and for joints j ⪯ k on
    the path to body l (j nearer the root): a revolute j turns the free vector ∂c_l/∂q_k rigidly, so
    ‖∂²c_l/∂q_j∂q_k‖ = ‖a_j × ∂c_l/∂q_k‖ ≤ ‖∂c_l/∂q_k‖ ≤ ℓ_kl (revolute k: ‖a_k × (c_l − o_k)‖) or 1
    (prismatic k); a prismatic j translates it, which changes nothing: 0. Hence
    |∇²U_jk| ≤ ‖γ‖ Σ_l m_l w_jkl =: H̄_jk and, H̄ being entrywise ≥ |∇²U|, ‖∇²U‖₂ ≤ ‖H̄‖₂ = λ_max(H̄).
    ℓ_kl is the centre-of-mass lever of :func:`_chain_lengths`.
    """
    kt = _kinds_and_travels(model)
    if kt is None or not np.all(np.isfinite(kt[1])):
        return None
    kinds, travel = kt
    H = np.zeros((model.nv, model.nv))
    for body in range(1, model.njoints):
        m = float(model.inertias[body].mass)
        if m == 0.0:
            continue
        chain, ell = _chain_lengths(model, body, kinds, travel)  # root first
        for pj, j in enumerate(chain):
            if kinds[j] != "revolute":
                continue
            for k in chain[pj:]:
                w = ell[k] if kinds[k] == "revolute" else 1.0
                a, b = model.joints[j].idx_v, model.joints[k].idx_v
                H[a, b] += m * w
                if a != b:
                    H[b, a] += m * w
    gamma = float(np.linalg.norm(model.gravity.linear))
    return float(gamma * np.linalg.eigvalsh(H)[-1]) if model.nv else 0.0


INVERSE_DIAGONAL_FACTORS = (0.7, 0.45)  # the levels tried, each a fraction of the attained value (UR5: 20 s)
LAST_LEVEL_BUDGET = 1.5  # the last level may test this many times the boxes of the others (UR5 + armature 0.1: 21 791)


def certified_inverse_diagonal(robot, max_evaluations: int = 12_000, search: bool = True) -> np.ndarray | None:
    r"""γ (nv,) with (M(q)⁻¹)_kk ≤ γ_k for every q within the joint limits [1/(kg m²) or 1/kg], or None.

    Exact for constant M (all-prismatic chains). Otherwise γ_k = 1/s_k with s_k the largest of two lower bounds
    on 1/(M(q)⁻¹)_kk = min_{x: x_k = 1} xᵀM(q)x (the Schur complement):

    - the armature a_k: M(q) = M_rigid(q) + diag(a) with M_rigid ⪰ 0, so xᵀM(q)x ≥ a_k x_k² = a_k;
    - revolute trees: the pivot search of :func:`fleet.mathematics.sigma_min.certify_inverse_diagonal` at the
      first of :data:`INVERSE_DIAGONAL_FACTORS` it proves within ``max_evaluations`` boxes
      (:data:`LAST_LEVEL_BUDGET` × as many at the last level). A level whose target, factor × the smallest
      1/(M⁻¹)_kk at 65 configurations (:func:`~fleet.mathematics.sigma_min.sampled_inverse_diagonal`), is not
      above a_k is not searched (nor the lower ones): it could hardly beat the armature.

    ``search=False``: the armature floor alone (no pivot search; for models whose σ_min search gave up, where
    this one, the same pivot test with the shift on one joint, gave up on every joint too: the Panda, the
    Kinova). None when some joint gets neither (no armature and no level proved).
    """
    from .sigma_min import certify_inverse_diagonal, sampled_inverse_diagonal

    model = robot.model
    kinds = [_joint_kind(model.joints[i]) for i in range(1, model.njoints)]
    if kinds and all(k == "prismatic" for k in kinds):
        return np.diag(np.linalg.inv(robot.mass_matrix(pin.neutral(model)))).copy()
    floor = np.asarray(model.armature, dtype=float).copy()
    probe = sampled_inverse_diagonal(model) if search else None
    out = np.empty(model.nv)
    last = len(INVERSE_DIAGONAL_FACTORS) - 1
    for k in range(model.nv):
        s = float(floor[k])
        for level, f in enumerate(INVERSE_DIAGONAL_FACTORS):
            if probe is None or f * probe[k] <= s:
                break
            budget = int(max_evaluations * (LAST_LEVEL_BUDGET if level == last else 1.0))
            res = certify_inverse_diagonal(model, k, factor=f, max_boxes=budget)
            if res is not None and res.bound is not None and res.bound > 0:
                s = max(s, res.bound)
                break
        if not s > 0:
            return None
        out[k] = 1.0 / s
    return out
