r"""``theory.sampled``: the largest control period for which the zero-order-hold controller still
avoids collisions over the run (:mod:`fleet.mathematics.sampled_guarantee`), and whether the
scenario's ``simulation.control_rate`` meets it.

Joint space with constant M only (point masses, prismatic chains: the bound has no Coriolis
or Ṁ terms; the task-space Hessian needs the arm's second kinematic derivatives, not bounded
here). Latency and measurement noise are not in the condition: with a non-ideal ``[sensing]``
chain (delays, quantisation, noise, a velocity estimate; :mod:`fleet.loop.sensing`) the block
states no period.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..mathematics import theory
from ..mathematics.sampled_guarantee import SampledData, max_period, power
from .certified import cell_barriers
from .engine_check import control_rate
from .sensing_config import sensing_specs


def _rate_of_change(agent, info: dict) -> float:
    """ω_i: sup‖ḋ_i‖ for smooth d, J/T (largest jump over the shortest time between jumps) for pulses."""
    d = agent.disturbance
    if d.is_continuous:
        return float(d.sup_rate())
    T = d.min_jump_interval()
    return float(d.sup_rate()) + (d.max_jump() / T if T > 0 and np.isfinite(T) else np.inf)


def sampled_constants(sc, system, infos, covers, v_bar: float, lam_min: float, lam_max: float, mb) -> SampledData:
    """The fleet constants of :class:`SampledData` (ω_i from the disturbance model)."""
    omega = np.array([_rate_of_change(a, i) for a, i in zip(system.agents, infos, strict=True)])
    return SampledData(
        v_bar=v_bar, duration=float(sc.cfg.simulation.duration), N=system.N, b=system.gains.b, k=system.gains.k,
        kappa=system.kappa, R=system.R, r=system.r, lam_max=lam_max, sigma_min=mb.sigma_min,
        rho=np.array([float(a.robust_gain) for a in system.agents]),
        omega=omega, d_sup=np.array([float(a.disturbance.sup_norm()) for a in system.agents]),
        z_max=theory.formation_radius(2.0 * v_bar, system.gains.k, lam_min),
    )


def latency_ticks(sc) -> int:
    """The largest measurement + torque delay [ticks] of any agent's ``[sensing]`` chain (0: none)."""
    return max((s.delay_ticks + s.torque_delay_ticks for s in sensing_specs(sc)), default=0)


def sampled_block(sc, system, infos, covers, *, v_bar: float, lam_min: float, lam_max: float, mb) -> dict:
    """The ``theory.sampled`` dict: max_period_s, its condition and the scenario's period against it."""
    rate = control_rate(sc.cfg.simulation)  # 1/dt on MuJoCo at control_rate = 0
    out: dict = {"max_period_s": None, "control_rate": rate, "control_period_s": 1.0 / rate if rate > 0 else 0.0,
                 "meets": None, "latency_included": False}
    if latency_ticks(sc) > 0:
        out["condition"] = "none: measurement or torque delays (the bound covers the hold, not latency)"
        return out
    if not all(s.ideal for s in sensing_specs(sc)):
        out["condition"] = "none: the [sensing] chain is not ideal (the bound assumes exact measurements)"
        return out
    if not system.joint_space:
        out["condition"] = "none: task space (the bound needs the arms' kinematic curvature)"
        return out
    cell = cell_barriers(sc.cfg)
    if cell or (sc.cfg.bodies is not None and sc.cfg.bodies.enabled):
        out["condition"] = (f"none: {', '.join(cell) or 'bodies'} barriers in V_col (their curvature is not in "
                            "the bound)")
        return out
    if mb is None or any(c.e_bound is None for c in covers):
        out["condition"] = "none: no mass bounds or no bound on some observer error"
        return out
    if not mb.exact:
        out["condition"] = "none: M(q) not constant (the bound is for point masses and prismatic chains)"
        return out
    data = sampled_constants(sc, system, infos, covers, v_bar, lam_min, lam_max, mb)
    g = max_period(data)
    if rate > 0:  # P(h) at the scenario's period: V_col(t) <= V_bar + t P(h) while V_col <= level
        out["power_at_control_period"] = power(data, 1.0 / rate, g.level)
    out.update(max_period_s=g.max_period_s, level=g.level, floor=g.floor,
               condition=g.reason + "; assumes ||e_i|| <= rho_i at the ticks for the controller's discrete observer "
               "update (not analysed); no latency (no measurement chain here)")
    if g.max_period_s is not None:
        out["meets"] = bool(rate > 0 and 1.0 / rate <= g.max_period_s) or rate == 0
    return out


def _delays(sc) -> tuple[int, int] | None:
    """(D, D_τ) when every agent's ``[sensing]`` chain is exact but for the same delays, else None."""
    specs = sensing_specs(sc)
    pairs = {(s.delay_ticks, s.torque_delay_ticks) for s in specs}
    exact = all(dataclasses.replace(s, delay_ticks=0, torque_delay_ticks=0, seed=0).ideal for s in specs)
    return pairs.pop() if exact and len(pairs) == 1 else (0, 0) if not specs else None


def run_certificate_reason(sc, system) -> str:
    """Why a sampled run of this scenario gets no run certificate ('' if it gets one)."""
    if control_rate(sc.cfg.simulation) <= 0:
        return "continuous control"
    if sc.cfg.simulation.engine != "pinocchio":
        return "the MuJoCo plant (the hold's model M x'' = tau - g + d is checked on the Pinocchio plant only)"
    if _delays(sc) is None:
        return ("the [sensing] chain is not exact (noise, quantisation or a velocity estimate; delays must be "
                "the same for every agent): the bound needs the exact, possibly delayed, state")
    if energy_route(sc, system):
        return ""
    return reach_reason(system)


def energy_route(sc, system) -> bool:
    """Whether the energy certificate (:class:`~fleet.controller.run_certificate.RunCertificate`: joint space,
    constant M, no barriers but the points', a fixed target, gravity compensated) covers the fleet; else the
    reach certificate (:class:`~fleet.controller.reach_certificate.ReachCertificate`) is tried."""
    from ..controller.run_certificate import unsupported

    return not (unsupported(system.spec) or cell_barriers(sc.cfg)) and bool(
        system.gains.gravity_compensation or all(a.robot.gravity_free for a in system.agents))


def reach_reason(system) -> str:
    """Why the reach certificate does not cover the fleet ('' if it does)."""
    from ..controller.reach_certificate import unsupported

    off = [a.name for a in system.agents if a.plant is not None or a.friction is not None]
    if off:
        return (f"model error or friction on {', '.join(off)} (the joints' travel is bounded with the "
                "controller's model)")
    why = unsupported(system.spec)
    if why:
        return why
    for a in system.agents:
        if not math.isfinite(float(a.disturbance.sup_norm())):
            return f"{a.name}: a disturbance without a finite bound on ||d(t)||"
    return ""


def arm_constants(system) -> list | str:
    """Per agent the :class:`~fleet.mathematics.reach_bound.ArmConstants` of the reach certificate (the
    certified σ_min and sup (M⁻¹)_kk, L_g of :mod:`fleet.mathematics.model_bounds`, d̄_i = sup‖d_i(t)‖),
    or why some agent has none (a str)."""
    return certified_arm_constants(system.agents, [float(a.disturbance.sup_norm()) for a in system.agents])


def certified_arm_constants(agents, d_sup) -> list | str:
    """:func:`arm_constants` for agents with a ``robot`` (a :class:`~fleet.controller.spec.FleetSpec`'s
    agents on a real cell) and the caller's bounds d̄_i ≥ sup‖d_i(t)‖ [N m]: ``ctrl.certificate =
    ReachCertificate(spec, period, certified_arm_constants(spec.agents, d_sup))`` (docs/controller.md)."""
    from ..mathematics.model_bounds import gravity_jacobian_bound
    from ..mathematics.reach_bound import ArmConstants
    from .certified_constants import agent_inverse_diagonal_certified, agent_sigma_min_certified

    out = []
    for a, dsup in zip(agents, np.broadcast_to(np.asarray(d_sup, dtype=float), (len(agents),)), strict=True):
        sigma = agent_sigma_min_certified(a)  # first: a model it does not prove pays for no second search
        # where σ_min is only the armature's (its search gave up: the Panda, the Kinova), γ takes its armature
        # floor 1/a_k without the inverse-diagonal search, the same pivot test, which gave up there too (77 s)
        arm = np.asarray(a.robot.model.armature, dtype=float)
        searched = sigma is not None and not (arm.size and sigma <= float(arm.min()))
        gamma = agent_inverse_diagonal_certified(a, search=searched) if sigma is not None else None
        L_g = gravity_jacobian_bound(a.robot.model)
        if sigma is None or gamma is None or L_g is None:
            what = "sigma_min" if sigma is None else "sup (M^-1)_kk" if gamma is None else "the gravity Jacobian"
            return f"{a.name}: {what} of {a.robot.name} is not certified (docs/guarantees.md)"
        out.append(ArmConstants(sigma=float(sigma), gamma=np.asarray(gamma, dtype=float), L_g=float(L_g),
                                d_sup=float(dsup)))
    return out


def hold_disturbance_bounds(system) -> dict:
    """The run certificate's disturbance bounds per agent: ``e_tick`` = ρ_i (the assumption
    ‖e_i(t_k)‖ ≤ ρ_i) [N], ``omega`` = sup‖ḋ_i‖ of the smooth part [N/s], ``jump`` the largest jump [N]
    and ``jump_interval`` the shortest time between jumps [s] (inf: none)."""
    out: dict = {"e_tick": [], "omega": [], "jump": [], "jump_interval": []}
    for a in system.agents:
        d = a.disturbance
        jumps = not d.is_continuous
        out["e_tick"].append(float(a.robust_gain))
        out["omega"].append(float(d.sup_rate()))
        out["jump"].append(float(d.max_jump()) if jumps else 0.0)
        out["jump_interval"].append(float(d.min_jump_interval()) if jumps else math.inf)
    return {k: np.array(v) for k, v in out.items()}


def run_certificate(sc, system, period: float):
    """The :class:`~fleet.controller.run_certificate.RunCertificate` of a sampled run whose controller ticks
    every ``period`` [s], or the reason there is none (a str)."""
    from ..controller.reach_certificate import ReachCertificate
    from ..controller.run_certificate import RunCertificate

    why = run_certificate_reason(sc, system)
    if why:
        return why
    if not energy_route(sc, system):
        D, Dt = _delays(sc) or (0, 0)
        constants = arm_constants(system)
        if isinstance(constants, str):
            return constants
        return ReachCertificate(system.spec, float(period), constants, delay_ticks=D, torque_delay_ticks=Dt)
    b = hold_disturbance_bounds(system)
    if not all(np.all(np.isfinite(b[k])) for k in ("e_tick", "omega", "jump")) or np.any(b["jump_interval"] <= 0):
        return "a disturbance without a finite jump or rate bound"
    D, Dt = _delays(sc) or (0, 0)
    obs = observer_recursion(sc, system, float(period), b) if D == Dt == 0 else None
    return RunCertificate(system.spec, float(period), b["e_tick"], b["omega"], b["jump"], b["jump_interval"],
                          delay_ticks=D, torque_delay_ticks=Dt, observer=obs)


def observer_recursion(sc, system, period: float, b: dict):
    """The :class:`~fleet.mathematics.hold_certificate.DiscreteObserverBound` of the fleet's observers, or None
    where it does not apply (an agent without an observer, an observer filter, a non-symmetric L, model
    error or friction: then the run certificate assumes ‖e_i(t_k)‖ ≤ ρ_i)."""
    from ..mathematics.hold_certificate import discrete_observer_bound
    from .observer_filter import observer_filters

    agents = system.agents
    if any(a.plant is not None or a.friction is not None for a in agents) or any(observer_filters(sc)):
        return None
    kinds, gains, iota, smin, smax, e0 = [], [], [], [], [], []
    for a in agents:
        obs = a.observer
        if obs.kind == "advanced":
            L = np.asarray(obs.L, dtype=float)
            if not np.allclose(L, L.T, atol=1e-12) or np.linalg.eigvalsh(L)[0] <= 0:
                return None
            gains.append(L)
            iota.append(1.0 if obs.uses_identity_r else 0.0)
        elif obs.kind == "simple":
            gains.append(float(obs.s))
            iota.append(0.0)
        else:
            return None
        kinds.append(obs.kind)
        ev = np.linalg.eigvalsh(a.robot.mass_matrix(a.q0))
        smin.append(float(ev[0]))
        smax.append(float(ev[-1]))
        e0.append(float(np.linalg.norm(np.asarray(a.disturbance(0.0)) - np.asarray(a.d_hat0))))
    return discrete_observer_bound(kinds, gains, smin, smax, b["omega"], b["jump"], b["jump_interval"], e0, period,
                                   iota)
