r"""What the theory guarantees for one run: the bounds of :mod:`fleet.mathematics.theory` and the named
conditions they rest on (``summary.json["theory"]``; docs/guarantees.md explains every entry).

Each condition is ``{name, holds, reason, needed_for}`` with ``needed_for`` a subset of
``("collision_avoidance", "ultimate_bound")``:

- ``no_saturation``, ``continuous_control``, ``gravity_compensated``: the closed loop is (15);
- ``sensing_is_ideal`` (sampled runs): exact, fresh measurements, torques applied when commanded
  (``[sensing]``; :mod:`fleet.io.sensing_report` says why the bounds fail otherwise);
- ``observer_error_covered``: ‖e_i(t)‖ ≤ ρ_i for all t a priori, or (advanced observer) the
  transient's injected energy is bounded and counted in V̄;
- ``no_boundary_layer``: ε = 0, or no recorded sample had 0 < ‖q̇_i‖ < ε;
- ``fixed_target``: x* does not move; a moving one keeps avoidance only with the feedforward, in joint
  space, without body avoidance and along a cubic path (:mod:`fleet.controller.target`), never the
  ultimate bounds;
- ``mass_matrix_positive_definite``: at every sampled configuration;
- ``all_pairs_avoid``: (18) sums over all pairs;
- ``run_completed``; ``above_r_bar`` (measured: the run never went below r̄);
- ``joint_space`` and ``mass_bounds_exact``: for the ultimate bound only.

The system is read only through its public attributes: ``agents`` (``name``, ``robot``,
``observer``, ``robust_gain``, ``disturbance``, ``d_hat0``, ``offset``), ``N``, ``R``, ``r``,
``kappa``, ``joint_space``, ``target``, ``path``, ``feedforward``, ``graph.connection_gram``, ``gains``,
``formation.avoid``, ``saturated``, ``lyapunov`` and ``initial_state``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import FleetError
from ..mathematics import theory
from ..mathematics.model_bounds import certified_sigma_max, coriolis_bound
from .certified import certified_block
from .certified_constants import fleet_sigma_min_certified
from .engine_check import control_rate
from .sampled import energy_route, latency_ticks, run_certificate_reason, sampled_block
from .sensing_config import sensing_specs
from .sensing_report import sensing_reason

AVOID, ULTIMATE = "collision_avoidance", "ultimate_bound"
BOTH = (AVOID, ULTIMATE)
MASS_MARGIN = 1.05  # sampled σ_max, k_C are multiplied by this, σ_min divided (an estimate, not a proof)
RANDOM_CONFIGURATIONS = 32
RECORDED_CONFIGURATIONS = 25


@dataclass(frozen=True)
class Condition:
    """One named condition of a guarantee; ``reason`` is one line."""

    name: str
    holds: bool
    reason: str
    needed_for: tuple[str, ...] = BOTH

    def as_dict(self) -> dict:
        return {"name": self.name, "holds": bool(self.holds), "reason": self.reason,
                "needed_for": list(self.needed_for)}


@dataclass(frozen=True)
class ObserverCover:
    """Per agent: is ‖e_i‖ ≤ ρ_i covered, the bound ē_i on ‖e_i‖ (ultimately), the energy W_i."""

    covered: bool
    e_bound: float | None
    energy: float
    reason: str


def observer_cover(agent, info: dict, b: float) -> ObserverCover:
    """Whether the robust term ρ_i dominates agent i's observer error, a priori (SPEC section 2)."""
    d, obs, rho = agent.disturbance, agent.observer, float(agent.robust_gain)
    e0 = float(np.linalg.norm(np.asarray(d(0.0)) - np.asarray(agent.d_hat0)))
    name = agent.name
    if obs.kind == "simple":
        sigma, how = certified_sigma_max(agent.robot)
        if sigma is None:
            sigma, how = float(info["sigma_max"]), "sampled sigma (not certified)"
        if d.sup_rate() > 0:
            return ObserverCover(False, None, 0.0, f"{name}: the simple observer assumes piecewise-constant d, "
                                 f"but sup||d'|| = {d.sup_rate():.4g}")
        try:
            eta = obs.eta(e0, d.max_jump(), d.min_jump_interval(), sigma)
        except FleetError as exc:
            return ObserverCover(False, None, 0.0, f"{name}: {exc}")
        ok = rho >= eta * (1 - 1e-12)
        rel = "<=" if ok else ">"
        return ObserverCover(ok, eta, 0.0, f"{name}: ||e|| <= eta = {eta:.4g} {rel} rho = {rho:.4g} "
                             f"(sigma_max {sigma:.4g}, {how.split(':')[0]})")
    if obs.kind == "advanced":
        L = np.asarray(obs.L)
        if not np.allclose(L, L.T, atol=1e-12):
            return ObserverCover(False, None, 0.0, f"{name}: L is not symmetric; the transient bound needs "
                                 "a symmetric positive-definite L")
        if not d.is_continuous:
            return ObserverCover(False, None, 0.0, f"{name}: d jumps, so ||d'|| <= omega fails at the jumps")
        omega = float(info["omega"])
        if omega < d.sup_rate() * (1 - 1e-12):
            return ObserverCover(False, None, 0.0, f"{name}: omega = {omega:.4g} < sup||d'|| = {d.sup_rate():.4g}")
        lam = float(np.linalg.eigvalsh(L)[0])
        cw = omega / lam
        if rho < cw * (1 - 1e-12):
            return ObserverCover(False, cw, 0.0, f"{name}: rho = {rho:.4g} < c*omega = {cw:.4g}")
        if e0 <= rho:
            return ObserverCover(True, cw, 0.0, f"{name}: ||e(0)|| = {e0:.4g} <= rho = {rho:.4g}, so ||e|| <= rho")
        w = theory.transient_energy(np.array([e0]), np.array([rho]), np.array([lam]), b)
        return ObserverCover(True, cw, w, f"{name}: transient ||e(0)|| = {e0:.4g} > rho = {rho:.4g} adds at most "
                             f"W = {w:.4g} to V_col (V_col may rise)")
    sup = d.sup_norm()  # no observer: e = d
    ok = rho >= sup
    return ObserverCover(ok, sup, 0.0, f"{name}: no observer, ||e|| = ||d|| <= {sup:.4g} "
                         f"{'<=' if ok else '>'} rho = {rho:.4g}")


@dataclass(frozen=True)
class MassSample:
    """Extreme eigenvalues of M(q), ‖C‖/‖q̇‖ and ‖g(q)‖ over the sampled configurations."""

    sigma_min: float
    sigma_max: float
    k_C: float
    gravity_max: float
    constant: bool
    count: int


def _configurations(robot, recorded: np.ndarray | None, q0, rng) -> list[np.ndarray]:
    qs = [np.asarray(q0, float)]
    if recorded is not None and len(recorded):
        idx = np.unique(np.linspace(0, len(recorded) - 1, RECORDED_CONFIGURATIONS).astype(int))
        qs += [q for q in recorded[idx] if np.all(np.isfinite(q))]
    return qs + [robot.random_configuration(rng) for _ in range(RANDOM_CONFIGURATIONS)]


def sample_mass(agents, recorded_q: list[np.ndarray] | None) -> MassSample:
    r"""Sample M(q), C(q, ·) and g(q) of every agent at its recorded configurations (up to 25,
    evenly spaced), q0 and 32 random ones (seeded).

    k_C(q) = √(Σ_j ‖C(q, e_j)‖_F²) ≥ ‖C(q, q̇)‖/‖q̇‖ (C is linear in q̇; Cauchy-Schwarz,
    and the Frobenius norm bounds the spectral one).
    """
    rng = np.random.default_rng(0)
    lo, hi, kc, grav, count, constant = math.inf, 0.0, 0.0, 0.0, 0, True
    for i, a in enumerate(agents):
        rb = a.robot
        qs = _configurations(rb, None if recorded_q is None else recorded_q[i], a.q0, rng)
        Ms = np.array([rb.mass_matrix(q) for q in qs])  # (K, nv, nv)
        eig = np.linalg.eigvalsh(0.5 * (Ms + np.swapaxes(Ms, 1, 2)))
        lo, hi = min(lo, float(eig[:, 0].min())), max(hi, float(eig[:, -1].max()))
        eye = np.eye(rb.nv)
        for q in qs:
            c2 = sum(float(np.sum(rb.coriolis_matrix(q, e) ** 2)) for e in eye)
            kc = max(kc, math.sqrt(c2))
            grav = max(grav, float(np.linalg.norm(rb.gravity(q))))
        constant = constant and float(np.max(np.abs(Ms - Ms[0]))) <= 1e-12 * float(np.max(np.abs(Ms[0])))
        count += len(qs)
    return MassSample(lo, hi, kc, grav, constant and kc == 0.0, count)


def mass_bounds(ms: MassSample, sigma_certified: float | None = None, kc_certified: float | None = None,
                sigma_min_certified: float | None = None) -> theory.MassBounds | None:
    """Bounds for :func:`theory.ultimate_bound` (None if some sampled M is not positive definite).

    ``sigma_certified``, ``kc_certified``: σ̄ and k_C that hold for every q
    (:mod:`fleet.mathematics.model_bounds`), used in place of the sampled ones when given;
    ``sigma_min_certified`` likewise (:mod:`fleet.mathematics.sigma_min`; None: σ_min stays sampled).
    """
    if not ms.sigma_min > 0:
        return None
    if ms.constant:
        return theory.MassBounds(ms.sigma_min, ms.sigma_max, 0.0, True,
                                 f"exact: M(q) constant and C = 0 at all {ms.count} sampled configurations")
    top = ms.sigma_max * MASS_MARGIN if sigma_certified is None else max(sigma_certified, ms.sigma_max)
    kc = ms.k_C * MASS_MARGIN if kc_certified is None else max(kc_certified, ms.k_C)
    bottom = ms.sigma_min / MASS_MARGIN if sigma_min_certified is None else min(sigma_min_certified, ms.sigma_min)
    pairs = (("sigma_min", sigma_min_certified), ("sigma_max", sigma_certified), ("k_C", kc_certified))
    which = [n for n, v in pairs if v is not None]
    if len(which) == 3:
        return theory.MassBounds(bottom, top, kc, False, "certified for every q: sigma_min (articulated-body pivots), "
                                 "sigma_max (tr M), k_C (dM/dq bounds)", certified=True)
    return theory.MassBounds(
        bottom, top, kc, False,
        (f"{', '.join(which)} certified for every q; the rest " if which else "") +
        f"sampled: {ms.count} configurations (recorded, q0, {RANDOM_CONFIGURATIONS} random per agent), "
        f"{MASS_MARGIN:g}x margin: an estimate, not a proof",
    )


#: certified σ_min per robot model, for the process: the search runs once per model, however many
#: runs, checks and tests read it (key: name, URDF, locked joints, armature)
def fleet_kc_certified(agents) -> float | None:
    """max_i of the certified k_C,i (None if some agent's is not certified)."""
    vals = [coriolis_bound(a.robot.model) for a in agents]
    known = [v for v in vals if v is not None]
    return max(known) if len(known) == len(vals) else None


def fleet_sigma_certified(agents) -> float | None:
    """max_i of the certified σ̄_i (None if some agent's is not certified)."""
    vals = [certified_sigma_max(a.robot)[0] for a in agents]
    known = [v for v in vals if v is not None]
    return max(known) if len(known) == len(vals) else None


def _boundary_layer(system, v_arrays) -> Condition:
    eps = system.gains.boundary_layer
    if eps == 0:
        return Condition("no_boundary_layer", True, "boundary_layer = 0: the paper's unit vector")
    inside = []
    for a, v in zip(system.agents, v_arrays or [], strict=False):
        n = np.linalg.norm(v, axis=1)
        k = int(np.sum((n > 0) & (n < eps)))
        if k:
            inside.append(f"{a.name} ({k})")
    if not inside:
        return Condition("no_boundary_layer", True, f"no recorded sample had 0 < ||q'|| < epsilon = {eps:g}")
    return Condition("no_boundary_layer", False, f"inside the layer ||q'|| < epsilon = {eps:g} at recorded samples of "
                     f"{', '.join(inside[:3])}{', ...' if len(inside) > 3 else ''}: there (19) fails")


def _control_conditions(rate: float, sampled: dict | None) -> list[Condition]:
    """continuous_control (rate 0); for a zero-order hold, ``sampled_period_guaranteed`` holds when the
    a-priori period covers the scenario's, or the run certificate held at every tick (either with the
    observer errors measured within ρ_i, both bounds' assumption); then avoidance needs it and
    continuous_control is needed for the ultimate bound alone. The reason says which one holds."""
    if rate == 0:
        return [Condition("continuous_control", True, "continuous-time control law")]
    sp = sampled or {}
    h = sp.get("max_period_s")
    errs = bool(sp.get("observer_errors_within_rho"))
    rc = sp.get("run_certificate") or {}
    apriori = h is not None and bool(sp.get("meets"))
    run_ok = bool(rc.get("holds"))
    proved_e = run_ok and str(rc.get("observer_bound", "")).startswith("discrete")  # no assumption on e
    reach = run_ok and rc.get("kind") == "reach"  # the observer's error does not enter the reach bound
    sampled_ok = (apriori and errs) or (run_ok and (errs or proved_e or reach))
    cont = Condition("continuous_control", False, f"sampled control at {rate:g} Hz (zero-order hold): the "
                     "proofs of the ultimate bounds are for continuous time",
                     (ULTIMATE,) if sampled_ok else BOTH)
    if h is None and (not rc or "reason" in rc):  # neither certificate applies: continuous_control says it
        return [cont]
    parts = []
    if h is not None:
        parts.append(f"a priori: period {1 / rate:.3g} s {'<=' if apriori else '>'} guaranteed {h:.3g} s")
    if rc:
        parts.append(_run_certificate_text(rc))
    if reach:
        parts.append("the observer's error does not enter it (the joints' travel is bounded from ||d|| <= d_sup)")
    elif proved_e:
        parts.append("observer errors at the ticks bounded by the discrete observer's recursion")
    elif not errs:
        parts.append("observer errors not within rho at every recorded sample (the bounds' assumption)")
    elif sampled_ok:
        parts.append("observer errors within rho at the recorded samples (assumed at the ticks)")
    return [cont, Condition("sampled_period_guaranteed", sampled_ok, "; ".join(parts) + " (theory.sampled)", (AVOID,))]


def _run_certificate_text(rc: dict) -> str:
    """One phrase on the run certificate: held at every tick (its floors), where it failed, or why there is none."""
    if "reason" in rc:
        return f"no run certificate ({rc['reason']})"
    if rc.get("holds") and rc.get("kind") == "reach":
        fl = rc.get("reach_floors") or {}
        parts = ", ".join(f"{k} {v:.4g}" for k, v in fl.items() if v is not None)
        return (f"run certificate (reach): every one of {rc['ticks']} holds certified, nothing within its radius "
                f"(reach floors: {parts or 'none'})")
    if rc.get("holds"):
        floor = rc["reach_floor"]
        return (f"run certificate: every one of {rc['ticks']} holds certified (reach floor "
                f"{'none within R' if floor is None else f'{floor:.6g}'}, V_col <= {rc['V_cert_max']:.6g})")
    ff = rc.get("first_failure") or {}
    return f"run certificate FAILED at tick {ff.get('tick')} (t = {ff.get('t', 0):.6g} s): {ff.get('reason')}"


def _loop_conditions(sc, system, ms: MassSample, status: str, sampled: dict | None = None) -> list[Condition]:
    sat = int(np.sum(system.saturated)) if system.gains.torque_limits else 0
    rate = control_rate(sc.cfg.simulation)  # MuJoCo's loop ticks at every step when it is 0
    grav = system.gains.gravity_compensation or ms.gravity_max == 0.0
    out = [
        Condition("no_saturation", sat == 0, "torque limits off" if not system.gains.torque_limits else
                  (f"{sat} saturated evaluations: tau is not (14)" if sat else "torque limits on, never reached")),
        *_control_conditions(rate, sampled),
        Condition("gravity_compensated", grav, "g(q) compensated" if system.gains.gravity_compensation else
                  ("g(q) = 0 at every sampled configuration" if grav else
                   f"gravity not compensated (||g|| up to {ms.gravity_max:.4g}): not in V_col")),
        Condition("mass_matrix_positive_definite", ms.sigma_min > 0,
                  f"smallest eigenvalue of M(q) over {ms.count} sampled configurations: {ms.sigma_min:.4g}"),
        Condition("all_pairs_avoid", system.formation.avoid == "all", "every pair within R repels"
                  if system.formation.avoid == "all" else "avoid = 'neighbors': only neighbour pairs are covered"),
        Condition("run_completed", status == "completed", f"run {status}"),
    ]
    if rate > 0:  # the [sensing] chain of a sampled run (fleet.io.sensing_report)
        ideal, why = sensing_reason(sensing_specs(sc))
        rc = (sampled or {}).get("run_certificate") or {}
        if not ideal and rc.get("holds") and rc.get("kind") == "reach":  # it bounds the delayed windows itself
            out.insert(2, Condition("sensing_is_ideal", False, why + "; avoidance is proved by the reach "
                                    "certificate over the delayed windows", (ULTIMATE,)))
        else:
            out.insert(2, Condition("sensing_is_ideal", ideal, why))
    return out


def _cover_reason(agents, covers: list[ObserverCover], W: float) -> str:
    """One line: the first failing agent (and how many fail), else the transients, else all covered."""
    bad = [c.reason for c in covers if not c.covered]
    if bad:
        return bad[0] + (f" (and {len(bad) - 1} more agents)" if len(bad) > 1 else "")
    tr = [a.name for a, c in zip(agents, covers, strict=True) if c.energy > 0]
    if tr:
        first = next(c.reason for c in covers if c.energy > 0)
        more = f"; also {', '.join(tr[1:4])}{', ...' if len(tr) > 4 else ''}" if len(tr) > 1 else ""
        return f"{first}{more}; total W = {W:.4g} counted in the V_col bound"
    return "||e_i(t)|| <= rho_i for all t, every agent"


def _joint_state(system, arrays, agent_arrays) -> np.ndarray | None:
    """‖ξ(t)‖ of :func:`theory.state_norm`, shape (T,); None in task space."""
    if not system.joint_space or not agent_arrays.get("v"):
        return None
    off = np.array([a.offset for a in system.agents], float)
    return theory.state_norm(arrays["x"], agent_arrays["v"], arrays["target"], off)


def _paper_eta(infos: list[dict]) -> float | None:
    """η of (30): max η_i (simple), max c_i · max ω_i (advanced, (37)); None for mixed/none."""
    kinds = {i["type"] for i in infos}
    if kinds == {"simple"}:
        return max(i["eta"] for i in infos)
    if kinds == {"advanced"}:
        return max(i["c"] for i in infos) * max(i["omega"] for i in infos)
    return None


def theory_report(sc, system, infos: list[dict], arrays: dict, agent_arrays: dict, *,
                  min_distance: float, status: str, search: bool = True, run_certificate: dict | None = None) -> dict:
    """The ``theory`` block of the summary (keys in docs/guarantees.md); ``search=False`` gives the
    certified block's closed forms only (no branch-and-bound: fleet check's report at t = 0)."""
    N, R, r, kap = system.N, system.R, system.r, system.kappa
    b, k = system.gains.b, system.gains.k
    lam_min, lam_max = theory.gram_spectrum(system.graph.connection_gram())
    covers = [observer_cover(a, inf, b) for a, inf in zip(system.agents, infos, strict=True)]
    T = len(arrays["t"])
    v0 = float(arrays["V_col"][0]) if T else float(system.lyapunov(system.initial_state()))
    W = sum(c.energy for c in covers)
    v_bar = v0 + W
    d_v = theory.distance_floor(v_bar, R, r, kap)
    user = sc.cfg.formation.r_bar
    r_bar = float(user) if user is not None else d_v
    source = ("user: formation.r_bar" if user is not None else
              "lyapunov: the distance at which one pair's V_ij alone reaches V_col(0) + W")
    g = theory.gradient_bound_at(R, r, r_bar, kap)
    c3 = theory.c3_choice(b, k, lam_min)
    eta = _paper_eta(infos)
    ms = sample_mass(system.agents, agent_arrays.get("q") if T else None)
    sig_cert = fleet_sigma_certified(system.agents)
    # σ_min enters only the joint-space bounds (state_bound, the ultimate bound): search only there
    sig_min_cert = None if ms.constant or not system.joint_space else fleet_sigma_min_certified(system.agents)
    mb = mass_bounds(ms, sig_cert, fleet_kc_certified(system.agents), sig_min_cert)
    sampled = sampled_block(sc, system, infos, covers, v_bar=v_bar, lam_min=lam_min, lam_max=lam_max, mb=mb)
    sampled["observer_errors_within_rho"] = _errors_within_rho(system, arrays) if "e_norm" in arrays else False
    if run_certificate is not None:  # the sampled run's tick-by-tick certificate (fleet.controller.run_certificate)
        sampled["run_certificate"] = run_certificate
    conds = _conditions(sc, system, covers, W, ms, mb, agent_arrays.get("v"), status=status,
                        min_distance=min_distance, r_bar=r_bar, sampled=sampled)
    out = {
        "lambda_min_StS": lam_min, "lambda_max_StS": lam_max, "S_norm": math.sqrt(lam_max), "c3": c3,
        "V_col_initial": v0, "transient_energy": W, "V_col_bound": v_bar,
        "r_bar_lyapunov": d_v, "r_bar": r_bar, "r_bar_source": source,
        "g": g, "avoidance_term_bound": N**1.5 * g,
        "observer_error_bounds": [c.e_bound for c in covers],
        "observer_total_bound": None if eta is None else math.sqrt(N) * eta,
        "nu": None if eta is None else theory.nu_paper(N, g, eta, c3),
    }
    if not system.joint_space:  # joint torques and Cartesian forces do not add: meaningless in task space
        out.update(g=None, avoidance_term_bound=None, observer_total_bound=None, nu=None,
                   task_space_note="g, the avoidance-term bound, nu and the observer total bound add "
                   "Cartesian forces [N] to joint torques [N m]: not reported in task space")
    out["body_floor"] = _body_floor(sc, v_bar)
    out.update(_ultimate(system, covers, conds, mb, ms, lam_min, lam_max, c3, g, v_bar, sig_min_cert))
    if out.get("state_bound") is not None:
        out.update(_state_bound_basis(sc, sampled, v_bar, k, lam_min, mb.sigma_min))
    guaranteed = all(c.holds for c in conds if AVOID in c.needed_for)
    out["sampled"] = sampled
    xi = _joint_state(system, arrays, agent_arrays) if T else None
    out["certified"] = certified_block(sc, system, infos, covers, arrays, v_bar=v_bar, lam_min=lam_min,
                                       d_floor=d_v, guaranteed=guaranteed and control_rate(sc.cfg.simulation) == 0,
                                       xi=xi, search=search)
    out["measured"] = {
        "min_distance": min_distance,
        "V_col_max": float(np.nanmax(arrays["V_col"])) if T else math.nan,
        "xi_norm_initial": None if xi is None else float(xi[0]),
        "xi_norm_final": None if xi is None else float(xi[-1]),
    }
    out["conditions"] = [c.as_dict() for c in conds]
    return out


def _state_bound_basis(sc, sampled: dict, v_bar: float, k: float, lam_min: float, sigma_min: float) -> dict:
    """``state_bound`` = √(2V/min(σ_min, kλ_min)) at the level V its run is proved to keep, and that basis:
    V̄ (the continuous law: V_col(t) ≤ V̄ for all t); a sampled run's run certificate (V_col ≤ V_cert,max at
    every tick) or its a-priori period (V_col ≤ 2V̄ at the ticks); none (null) for a sampled run with neither."""
    if control_rate(sc.cfg.simulation) == 0:
        return {"state_bound_basis": "V_col(t) <= V_bar for all t (the continuous-time law)"}
    rc = sampled.get("run_certificate") or {}
    if rc.get("holds") and rc.get("V_cert_max") is not None:
        level = max(v_bar, float(rc["V_cert_max"]))
        return {"state_bound": theory.state_bound(level, k, lam_min, sigma_min),
                "state_bound_basis": "the run certificate: V_col <= V_cert_max at every tick (sampled control)"}
    if sampled.get("meets") and sampled.get("max_period_s") is not None:
        return {"state_bound": theory.state_bound(2.0 * v_bar, k, lam_min, sigma_min),
                "state_bound_basis": "the a-priori sampled bound: V_col <= 2 V_bar at the ticks"}
    return {"state_bound": None,
            "state_bound_basis": "none: sampled control with neither a met a-priori period nor a run certificate"}


def _errors_within_rho(system, arrays) -> bool:
    """Measured: ‖e_i‖ ≤ ρ_i (+ the summary's tolerance) at every recorded sample, every agent."""
    rho = np.array([float(a.robust_gain) for a in system.agents])
    return bool(np.all(np.asarray(arrays["e_norm"]) <= rho[None, :] + 1e-9))


def _conditions(sc, system, covers, W, ms, mb, v_arrays, *, status, min_distance, r_bar,
                sampled: dict | None = None) -> list[Condition]:
    """Every named condition, in the order of the module docstring."""
    conds = _loop_conditions(sc, system, ms, status, sampled)
    covered = all(c.covered for c in covers)
    conds.insert(1, Condition("observer_error_covered", covered, _cover_reason(system.agents, covers, W)))
    conds.insert(2, _plant_is_nominal(system))
    conds.insert(3, _boundary_layer(system, v_arrays))
    conds.insert(4, _fixed_target(system))
    above = min_distance >= r_bar
    which = "user" if sc.cfg.formation.r_bar is not None else "d_V"
    conds.append(Condition("above_r_bar", above, f"min distance {min_distance:.4g} {'>=' if above else '<'} "
                           f"r_bar = {r_bar:.4g} ({which}): g holds only if so", (ULTIMATE,)))
    conds.append(Condition("joint_space", system.joint_space, "x_i = q_i" if system.joint_space else
                           "task space: J^T grad = 0 can hold away from the formation", (ULTIMATE,)))
    conds.append(Condition("mass_bounds_exact", bool(mb and (mb.exact or mb.certified)), mb.source if mb else
                           "some sampled M(q) is not positive definite", (ULTIMATE,)))
    return conds


def _fixed_target(system) -> Condition:
    """The paper's guarantees are for a fixed x*. A moving one (fleet/controller/target.py) keeps collision
    avoidance only with the feedforward, in joint space (no pseudo-inverse residual), without body avoidance
    (whose potential is not translation-invariant in q) and along a cubic path (ẋ* continuous and 0 at the
    start, so that W starts at V_col(0) and never jumps); the ultimate bounds are never claimed for it."""
    path = system.path
    if path is None:
        return Condition("fixed_target", True, "the master's target x* is fixed")
    smooth = path.interpolation == "cubic"  # ẋ* continuous, and 0 where it starts and ends (clamped)
    bodies = system.bodies is not None
    if system.feedforward and system.joint_space and smooth and not bodies:
        return Condition("fixed_target", False, "x* moves: with the feedforward, W = sum 1/2 s^T M s + Phi(X - x*) "
                         "+ kappa V_col does not increase (s = q' - q'_d), so avoidance holds; the ultimate bounds "
                         "are for a fixed target", (ULTIMATE,))
    why = ("no feedforward: the target's motion feeds k (x_1 - x*) . x*' into V_col" if not system.feedforward else
           "task space: J J+ != I by the pseudo-inverse damping, a residual enters W" if not system.joint_space else
           "body, obstacle or joint-limit barriers: their potential is not invariant to moving every q_i by x*', "
           "a residual enters W"
           if bodies else "a linear path's velocity jumps at its waypoints: each jump changes W by "
           "1/2 ds^T M ds")
    return Condition("fixed_target", False, f"x* moves ({why}): neither avoidance nor the ultimate bounds are "
                     "guaranteed by the theory")


def sampled_theory(sc, system, infos: list[dict]) -> dict:
    """``theory.sampled`` before a run (``fleet check``): V̄ from V_col(0) and the observers' W."""
    b = system.gains.b
    covers = [observer_cover(a, inf, b) for a, inf in zip(system.agents, infos, strict=True)]
    v_bar = float(system.lyapunov(system.initial_state())) + sum(c.energy for c in covers)
    lam_min, lam_max = theory.gram_spectrum(system.graph.connection_gram())
    mb = mass_bounds(sample_mass(system.agents, None), fleet_sigma_certified(system.agents),
                     fleet_kc_certified(system.agents))
    out = sampled_block(sc, system, infos, covers, v_bar=v_bar, lam_min=lam_min, lam_max=lam_max, mb=mb)
    if out["control_rate"] > 0:
        why = run_certificate_reason(sc, system)
        delayed = latency_ticks(sc) > 0
        if why:
            plan = "run certificate: not available (" + why + ")"
        elif not energy_route(sc, system):
            plan = ("run certificate (reach): where the robots' sigma_min and sup (M^-1)_kk are proved, every hold's "
                    "joint travel and every distance of the cell are checked "
                    "tick by tick during the run (theory.sampled.run_certificate; docs/guarantees.md)")
        else:
            plan = ("run certificate: every hold is checked tick by tick during the run "
                    "(theory.sampled.run_certificate)" + ("; with the delays the observer error at the ticks is "
                                                           "assumed <= rho" if delayed else ""))
        out["run_certificate_plan"] = plan
    return out


#: The cell's floors in the theory block (fleet.bodies.cell_checks.cell_floors) and their names in the table.
CELL_FLOORS = (("obstacle_floor", "obstacle"), ("self_floor", "self"), ("joint_limit_floor", "joint-limit"))


def _body_floor(sc, v_bar: float) -> float | None:
    """d_V of the bodies' barrier [m]: no two bodies come closer while V_col ≤ V̄ (None without bodies)."""
    bc = sc.cfg.bodies
    if bc is None or not bc.enabled:
        return None
    return theory.distance_floor(v_bar, bc.sensing_radius, bc.avoidance_radius, bc.gain)


def _plant_is_nominal(system) -> Condition:
    """The observers' bounds (η, c·ω) come from the disturbance model: model error ([agents.plant]) is not in it."""
    off = [a.name for a in system.agents if a.plant is not None or a.friction is not None]
    if not off:
        return Condition("plant_is_nominal", True, "the plant is the controller's model: d is all the observers see")
    return Condition("plant_is_nominal", False, f"model error on {', '.join(off)}: the observers estimate d plus it, "
                     "and the bounds eta / c*omega cover d only")


def _ultimate(system, covers, conds, mb, ms, lam_min, lam_max, c3, g, v_bar, sig_min_cert=None) -> dict:
    N, b, k = system.N, system.gains.b, system.gains.k
    e_bounds = [c.e_bound for c in covers]
    out: dict = {"mass_bounds": None if mb is None else {
        "sigma_min": mb.sigma_min, "sigma_max": mb.sigma_max, "k_C": mb.k_C, "exact": mb.exact, "source": mb.source,
        "sigma_max_certified": fleet_sigma_certified(system.agents), "sigma_max_sampled": ms.sigma_max,
        "sigma_min_sampled": ms.sigma_min, "k_C_sampled": ms.k_C, "k_C_certified": fleet_kc_certified(system.agents),
        "sigma_min_certified": sig_min_cert,
        "certified": mb.certified}}
    z_max = theory.formation_radius(v_bar, k, lam_min)
    out["formation_radius"] = z_max
    if mb is None or any(e is None for e in e_bounds) or not system.joint_space:
        why = ("task space: the ultimate bounds of Theorems 1-2 do not carry over" if not system.joint_space else
               "no bound on some observer error" if mb is not None else "some sampled M(q) is not positive definite")
        out.update(state_bound=None, eps=None, c1=None, c2=None, nu_decrease=None, ultimate_bound=None,
                   ultimate_bound_guaranteed=False, ultimate_bound_reason=why)
        return out
    rho = max(float(a.robust_gain) for a in system.agents)
    f1, f2 = theory.forcing(N, g, rho, max(e_bounds))
    ub = theory.ultimate_bound(b, k, lam_min, lam_max, mb, c3, f1, f2, z_max)
    failed = [c.name for c in conds if not c.holds and ULTIMATE in c.needed_for]
    out.update(
        state_bound=theory.state_bound(v_bar, k, lam_min, mb.sigma_min), eps=ub.eps, c1=ub.c1, c2=ub.c2,
        nu_decrease=ub.radius, ultimate_bound=ub.bound, ultimate_bound_guaranteed=not failed,
        ultimate_bound_reason=("every condition holds" if not failed else "fails: " + ", ".join(failed)),
    )
    return out


def sampled_lines(th: dict) -> list[str]:
    """The sampled-controller lines: the a-priori period against the scenario's, and the run certificate
    (after a run: whether every hold was certified; before it, ``fleet check``: whether it will be checked)."""
    sp = th.get("sampled")
    if not sp:
        return []
    h = sp.get("max_period_s")
    rate = sp["control_rate"]
    mine = "continuous control" if rate == 0 else f"control_rate {rate:g} Hz (period {1 / rate:.3g} s)"
    if h is None:
        out = [f"              sampled control: no a-priori period ({sp.get('condition')})"]
    else:
        verdict = "meets it" if sp.get("meets") else "does NOT meet it"
        out = [f"              sampled control: avoidance guaranteed a priori for periods <= {h:.3g} s; {mine} "
               f"{verdict}"]
    rc = sp.get("run_certificate")
    if rc is not None:
        out.append("              " + _run_certificate_text(rc))
    elif sp.get("run_certificate_plan"):
        out.append("              " + sp["run_certificate_plan"])
    return out


def avoidance_holds(theory_block: dict) -> bool:
    """``guarantees_hold``: every condition the collision-avoidance guarantee needs holds."""
    return all(c["holds"] for c in theory_block["conditions"] if AVOID in c["needed_for"])


def table_lines(summary: dict) -> list[str]:
    """Lines of the ``fleet run`` result table about the guarantees (from a summary dict)."""
    th = summary.get("theory") or {}
    conds = th.get("conditions") or []
    if not conds:
        return []

    def failing(what: str) -> list[str]:
        return [c["name"] for c in conds if what in c["needed_for"] and not c["holds"]]

    bad_avoid = failing(AVOID)
    lines = ["guarantees    collision avoidance: " + ("holds (every condition below)" if not bad_avoid else
                                                       "NOT guaranteed (fails: " + ", ".join(bad_avoid) + ")")]
    outside = [(a["name"], n) for a, n in zip(summary.get("agents") or [], summary.get("joint_limit_violations")
                                              or [], strict=False) if n]
    if outside:  # the guarantee is about the model, which has no joint limits; the arm has them
        where = ", ".join(f"{name} {n} of {summary.get('samples', '?')}" for name, n in outside)
        lines[0] = (lines[0].replace("holds (every", "holds for the model (every")
                    + f"; NOT for the real arms: samples with joints outside their URDF limits ({where})")
    ub = th.get("ultimate_bound")
    if ub is None:
        lines.append(f"              ultimate bound: none ({th.get('ultimate_bound_reason')})")
    else:
        ok = th.get("ultimate_bound_guaranteed")
        state = "guaranteed" if ok else "NOT guaranteed, " + th["ultimate_bound_reason"]
        sb, basis = th.get("state_bound"), str(th.get("state_bound_basis", ""))
        when = (f"for all t: {sb:.4g}" if sb is not None and "tick" not in basis else
                f"at every tick: {sb:.4g}" if sb is not None else f"for all t: none ({basis})")
        lines.append(f"              ultimate bound ||xi|| <= {ub:.4g} ({state}); {when}")
    cert = th.get("certified") or {}
    if cert.get("master_error") is not None:
        ms = cert["measured"]
        lines.append(f"              certified late: ||x1 - x*|| <= {cert['master_error']:.4g} (measured "
                     f"{ms['master_error_late_max']:.4g}), formation error <= {cert['formation_error']:.4g} "
                     f"(measured {ms['formation_error_late_max']:.4g})"
                     + ("" if cert.get("guaranteed") else " NOT guaranteed"))
    elif cert:
        lines.append(f"              certified late bounds: none ({cert.get('reason')})")
    lines.extend(sampled_lines(th))
    src = str(th.get("r_bar_source", "")).split(":")[0]
    nu = th.get("nu")
    g = "" if th.get("g") is None else f", g {th['g']:.4g}"
    lines.append(f"              r_bar {th['r_bar']:.4g} ({src}){g}"
                 + ("" if nu is None else f", nu of (30) {nu:.4g}")
                 + ("" if th.get("body_floor") is None else f", body floor {th['body_floor']:.4g}")
                 + "".join(f", {name} floor {th[key]:.4g}" for key, name in CELL_FLOORS if th.get(key) is not None))
    for c in conds:
        if not c["holds"]:
            only = "" if AVOID in c["needed_for"] else " (ultimate bound)"
            lines.append(f"  NO          {c['name']}{only}: {c['reason']}")
    if (th.get("transient_energy") or 0) > 0:
        cover = next((c for c in conds if c["name"] == "observer_error_covered" and c["holds"]), None)
        if cover:
            lines.append(f"  note        {cover['name']}: {cover['reason']}")
    ok = [c["name"] for c in conds if c["holds"]]
    for k in range(0, len(ok), 4):
        lines.append("  ok          " + ", ".join(ok[k : k + 4]))
    return lines
