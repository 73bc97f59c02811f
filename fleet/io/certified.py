r"""``theory.certified``: the ultimate certificate with the avoidance inside the potential, for one run.

:mod:`fleet.mathematics.certificate` (closed forms) and :mod:`fleet.mathematics.limit_set`
(verified branch-and-bound) do the mathematics; this module decides whether they apply to the
run, computes B_i = ρ_i + ē_i per agent and puts the certified bounds beside the measured late
maxima (the second half of the run, as ``observer_error_late_max``).

The certificate needs x_i = q_i (joint space), avoidance on the tracked points only (no extra
``points``, no ``[bodies]``: their joint-space gradients do not cancel in pairs, so
Σ_i ∇_iΦ = k(x_1 − x*) fails) and every condition of the collision-avoidance guarantee
(``guaranteed``). It is a limit (limsup) statement: ``from_time`` is null (Barbalat gives
Ẋ → 0 without a rate).
"""

from __future__ import annotations

import math

import numpy as np

from ..mathematics import certificate as cert
from ..mathematics.limit_set import LimitSetProblem, free_dimension, limit_set_bound
from ..mathematics.model_bounds import certified_sigma_max
from .engine_check import control_rate

BNB_MAX_BOXES = 15_000  # live boxes of the branch-and-bound before it stops (the bound stays sound)
BNB_TOL = 0.05  # stop when the certified supremum is within 5 % of a value attained in 𝒜
BNB_MAX_DIMENSION = 12  # free coordinates (relative positions after the symmetry reduction) searched at most


def error_budget(agent, info: dict, cover) -> tuple[float, str] | None:
    """B_i = ρ_i + ē_i with ē_i the window-averaged limsup of the bound on ‖e_i‖; None if no bound."""
    rho = float(agent.robust_gain)
    if not cover.covered or cover.e_bound is None:
        return None
    if info["type"] == "simple":
        d = agent.disturbance
        sigma = certified_sigma_max(agent.robot)[0] or float(info["sigma_max"])  # σ̄ for every q when known
        avg = cert.averaged_error_bound(d.max_jump(), d.min_jump_interval(), info["s"], sigma)
        return rho + avg, f"rho + window average of ||e|| = {rho:.4g} + {avg:.4g}"
    return rho + float(cover.e_bound), f"rho + limsup ||e|| = {rho:.4g} + {float(cover.e_bound):.4g}"


def cell_barriers(cfg) -> list[str]:
    """The cell's barrier classes in V_col (obstacles, own links, joint limits; docs/cell.md)."""
    out = ["obstacles"] if cfg.obstacles else []
    if cfg.self_collision is not None and cfg.self_collision.enabled:
        out.append("self_collision")
    if cfg.joint_limits is not None and cfg.joint_limits.enabled:
        out.append("joint_limits")
    return out


def _why_not(system, has_bodies: bool, rate: float = 0.0, cell: list[str] | None = None) -> str | None:
    if rate > 0:
        return "sampled control: the limit-set argument is for the continuous-time law"
    if system.path is not None:
        return "a moving target: the limit-set argument is for a fixed x* (condition fixed_target)"
    if not system.joint_space:
        return "task space: J^T grad(Phi) = 0 can hold away from the formation"
    if any(a.extra_frames for a in system.agents):
        return "extra avoidance points: their gradients do not cancel in pairs"
    if has_bodies:
        return "body barriers: their joint-space gradients do not cancel in pairs"
    if cell:
        return f"cell barriers ({', '.join(cell)}): their gradients do not cancel in pairs"
    return None


def measured_late(system, arrays, xi) -> tuple[float, float, float | None]:
    """(max ‖x_1 − x*‖, max ‖SZ‖, max ‖ξ‖ or None) over the second half of the run."""
    t = arrays["t"]
    if not len(t) or "x" not in arrays:  # no trajectory (fleet check's report at t = 0)
        return math.nan, math.nan, None
    late = t >= t[-1] / 2
    target = np.asarray(arrays["target"]) if "target" in arrays else system.target
    target = target[late] if target.ndim == 2 else target  # x*(t) per sample, (T, m)
    master = np.linalg.norm(np.asarray(arrays["x"])[late, 0] - target, axis=1)
    return (float(master.max()), float(np.max(arrays["formation_error"][late])),
            None if xi is None else float(np.max(xi[late])))


def certified_block(sc, system, infos, covers, arrays, *, v_bar: float, lam_min: float, d_floor: float,
                    guaranteed: bool, xi=None, bnb_max_boxes: int = BNB_MAX_BOXES, search: bool = True) -> dict:
    """The ``theory.certified`` dict (docs/guarantees.md, "The certificate"); ``xi`` is ‖ξ(t)‖ (T,)."""
    m_master, m_form, m_xi = measured_late(system, arrays, xi)
    out: dict = {"master_error": None, "formation_error": None, "state_error": None, "from_time": None,
                 "from_time_reason": ("limit statement: int b|X'|^2 dt <= V_bar bounds how long |X'| is large, not "
                                      "when it stops being large; no rate (docs/guarantees.md)"),
                 "measured": {"master_error_late_max": m_master, "formation_error_late_max": m_form,
                              "xi_norm_late_max": m_xi}}
    has_bodies = sc.cfg.bodies is not None and sc.cfg.bodies.enabled
    why = _why_not(system, has_bodies, control_rate(sc.cfg.simulation), cell_barriers(sc.cfg))
    budgets = [error_budget(a, i, c) for a, i, c in zip(system.agents, infos, covers, strict=True)]
    if why is None and any(b is None for b in budgets):
        why = "no bound on some observer error"
    if why is not None:
        out.update(guaranteed=False, reason=why)
        return out
    B = np.array([b[0] for b in budgets if b is not None])
    k, N = system.gains.k, system.N
    mu = cert.master_bound(B, k)
    offs = system.offsets - system.offsets[0]
    pairs = tuple((i, j) for i in range(N) for j in range(i + 1, N)
                  if system.allowed is None or system.allowed[i, j])
    equal = bool(np.all(offs == 0.0))
    F, d_a = cert.formation_closed_form(v_bar, k, system.kappa, system.R, system.r, B, lam_min,
                                        len(system.edges), len(pairs), equal)
    box = np.sqrt(cert.hop_counts(N, system.edges)) * F + np.linalg.norm(offs, axis=1)
    prob = LimitSetProblem(k, system.kappa, system.R, system.r, tuple(map(tuple, system.edges)), pairs,
                           offs, B, mu, v_bar, max(d_a, d_floor), box)
    dims = free_dimension(prob)
    if dims > BNB_MAX_DIMENSION or not search:
        why_closed = (f"closed forms only: {dims} coordinates are more than the branch-and-bound searches "
                      f"({BNB_MAX_DIMENSION})" if search else "closed forms only: no branch-and-bound asked "
                      "(fleet check's report at t = 0, or a run that did not complete)")
        out.update(guaranteed=bool(guaranteed), master_error=mu, formation_error=F,
                   state_error=F / math.sqrt(lam_min), master_closed_form=mu, formation_closed_form=F,
                   pair_floor=d_a, branch_and_bound=None, error_budgets=[float(b) for b in B],
                   reason=why_closed)
        return out
    bb = limit_set_bound(prob, tol=BNB_TOL, max_boxes=bnb_max_boxes, state=True)
    form = min(F, bb.formation)
    out.update(
        guaranteed=bool(guaranteed),
        reason="every condition of the collision-avoidance guarantee holds" if guaranteed else
        "a condition of the collision-avoidance guarantee fails (see conditions)",
        master_error=mu, formation_error=form, state_error=min(bb.state, form / math.sqrt(lam_min)),
        error_budgets=[float(b) for b in B], error_budget_terms=[b[1] for b in budgets if b is not None],
        master_closed_form=mu, formation_closed_form=F, pair_floor=d_a,
        branch_and_bound={"formation": bb.formation, "attained_in_set": bb.formation_attained,
                          "state": bb.state, "state_attained_in_set": bb.state_attained,
                          "complete": bb.complete, "live_boxes": bb.boxes, "rounds": bb.rounds,
                          "max_boxes": bnb_max_boxes, "tol": BNB_TOL},
    )
    out["ratio"] = {"master": mu / m_master if m_master > 0 else None,
                    "formation": form / m_form if m_form > 0 else None}
    return out
