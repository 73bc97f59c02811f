r"""The numbers a run derives from a scenario, checked before it starts.

:func:`fleet.io.build.build_system` validates every key on its own; a value can
still be in range alone and make a derived number overflow: ``mass_scale =
1e308`` makes M(q) infinite, ``formation.sensing_radius = 1e200`` makes R² and
every V_ij infinite, ``formation.target = [1e308, 0, 0]`` the formation energy.
The run would only notice at its end, when the guarantees' report
(:func:`fleet.io.guarantees.theory_report`) meets the non-finite bound V̄ on V_col.

:func:`check_derived` computes, at the initial state, what the run and its
report need, in the order they depend on each other, and maps the first
non-finite (or out of range) one back to the scenario key that produced it:

0. while building (:func:`check_disturbance`, :func:`check_gains`): each disturbance
   term's bounds sup ‖d‖, sup ‖ḋ‖ and largest jump, and the law's constants k 𝓛,
   k (𝓛 c + x*), R², 4 κ (R² − r²), before the law is built from them;
1. per agent, the nominal and the plant robot: M(q0) (finite, symmetric
   positive definite: λ_min > 0), g(q0), the tracked points x_i(q0) [m];
2. the kinetic energy ½ q̇₀ᵀ M q̇₀ (``agents[i].v0``);
3. the formation energy ½ k ‖S X̃‖² (``formation.target``, ``agents[i].offset``,
   ``control.k``);
4. the point barrier κ Σ V_ij with R², r² (``formation.sensing_radius``,
   ``formation.avoidance_gain``) and the body barrier (``bodies.*``);
5. the observers' η, ω, ρ, c, squared over the fleet (``observer.*``, or the
   disturbance an ``"auto"`` one came from);
6. the observers' transient energy W and the report's own numbers at t = 0:
   V̄ = V_col(0) + W, d_V, g, the formation radius, σ̄ (``observer``,
   ``agents[i].d_hat0``, ``disturbance``).

``fleet check`` and ``fleet run`` both call it (through ``build_system``), so
whatever the run would refuse, check refuses first, with the key.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import FleetError, ScenarioError

#: Numbers of the t = 0 report that the run needs finite (:func:`fleet.io.guarantees.theory_report`).
REPORT_KEYS = ("V_col_initial", "transient_energy", "V_col_bound", "r_bar_lyapunov", "r_bar", "g",
               "c3", "formation_radius")


def _finite(x) -> bool:
    return bool(np.all(np.isfinite(np.asarray(x, dtype=float))))


def _plant_key(sc, i: int) -> str:
    """The sub-key of ``agents[i].plant`` that can change the plant's inertias."""
    p = sc.cfg.agents[i].plant
    if p is None:
        return f"agents[{i}].armature"
    for sub in ("payload", "mass_scale", "robot", "armature"):
        if getattr(p, sub, None) is not None:
            return f"agents[{i}].plant.{sub}"
    return f"agents[{i}].plant"


def _check_robot(sc, key: str, robot, q0: np.ndarray, what: str) -> None:
    """M(q0) finite and positive definite, g(q0) finite; else a ScenarioError on ``key``."""
    with np.errstate(all="ignore"):
        try:
            M = np.asarray(robot.mass_matrix(q0), dtype=float)
            g = np.asarray(robot.gravity(q0), dtype=float)
            lam = float(np.linalg.eigvalsh(0.5 * (M + M.T))[0]) if _finite(M) else math.nan
        except (np.linalg.LinAlgError, ValueError, ArithmeticError):
            M, g, lam = np.full(1, math.nan), np.full(1, math.nan), math.nan
    if not (_finite(M) and _finite(g)):
        raise sc.error(key, f"{what}: its mass matrix M(q0) or gravity g(q0) is not finite (an inertia or "
                       "mass overflows double precision); use physical masses and inertias")
    if not lam > 0:
        raise sc.error(key, f"{what}: its mass matrix M(q0) is not positive definite (smallest eigenvalue "
                       f"{lam:.4g}); masses and armature must keep M(q) invertible")


def _blame_largest(sc, candidates: list[tuple[str, np.ndarray]], what: str) -> ScenarioError:
    """An error on the candidate key whose value is largest in magnitude (the one that overflowed)."""
    key, value = max(candidates, key=lambda kv: float(np.max(np.abs(kv[1]), initial=0.0))
                     if _finite(kv[1]) else math.inf)
    return sc.error(key, f"{what} is not finite with {key} = {np.asarray(value).tolist()}; "
                    "use values whose squares stay finite (|x| well below 1e150)")


def check_disturbance(sc, key: str, d) -> None:
    """A disturbance term's bounds sup ‖d‖, sup ‖ḋ‖ and largest jump finite, well below overflow
    (the observers' η and c ω, and the report, square them)."""
    with np.errstate(all="ignore"):
        try:
            bounds = [d.sup_norm(), d.sup_rate(), d.max_jump()]
        except (ArithmeticError, ValueError):
            bounds = [math.inf]
        ok = all(_finite(np.float64(b) * np.float64(b) * 1e6) for b in bounds)
    if not ok:
        raise sc.error(key, f"the disturbance's bounds (sup ‖d‖, sup ‖ḋ‖, largest jump) = {bounds} are too large "
                       "for the observers' bounds to stay finite; use amplitudes and frequencies well below 1e150")


def check_gains(sc, graph, k: float, target: np.ndarray, agents, formation) -> None:
    """The law's constants (:mod:`fleet.controller.law`) finite, before the law is built:
    k 𝓛, k 𝓛 c + k x* (offsets c, target x*), R², r² and 4 κ (R² − r²)."""
    lap = np.asarray(graph.laplacian(), float)
    offsets = np.array([a.offset for a in agents], dtype=float)
    with np.errstate(all="ignore"):
        if not _finite(k * lap):
            raise sc.error("control.k", f"k 𝓛 (the formation term of the law) is not finite with k = {k:g}; "
                           "use a smaller k")
        if not _finite(k * (lap @ offsets)) or not _finite(k * np.asarray(target, float)):
            raise _blame_largest(sc, [("formation.target", np.asarray(target, float))]
                                 + [(f"agents[{i}].offset", o) for i, o in enumerate(offsets)],
                                 f"the law's formation term k (𝓛 c + x*) with k = {k:g}")
        R, r = np.float64(formation.sensing_radius), np.float64(formation.avoidance_radius)
        kappa = float(formation.avoidance_gain)
        ok = _finite(R * R - r * r) and _finite((R * R - r * r) ** 2)
        if not ok:
            raise sc.error("formation.sensing_radius", f"R = {R:g} is too large: (R² − r²)² in V_ij is not finite; "
                           "use R well below 1e75 (in the scenario's length unit)")
        if not _finite(kappa * 4.0 * (R * R - r * r)):
            raise sc.error("formation.avoidance_gain", f"κ 4 (R² − r²) is not finite with κ = {kappa:g}; "
                           "use a smaller avoidance_gain")


def check_derived(sc, system, infos: list[dict]) -> None:
    """Refuse a scenario whose derived numbers (module docstring) are not finite, naming its key.

    Raises:
        ScenarioError: the key that produced the first non-finite number, its value, what is valid.
    """
    for i, a in enumerate(system.agents):
        _check_robot(sc, f"agents[{i}].robot", a.robot, np.asarray(a.q0), f"robot '{a.robot.name}'")
        if a.plant is not None:
            _check_robot(sc, _plant_key(sc, i), a.plant, np.asarray(a.q0), f"the plant of agent '{a.name}'")
    # y(0) without δ(0): V_col reads q and v only, and choosing δ(0) would build the law, which the
    # run may rather close through a controller's own (fleet.loop.system.FleetSystem.close_through)
    y0 = np.concatenate([*(a.q0 for a in system.agents), *(a.v0 for a in system.agents), np.zeros(system.nv_total)])
    qs = system.split(y0)[0]
    with np.errstate(all="ignore"):
        points, _ = system.kinematics(qs)
    _check_points(sc, system, points)
    terms = _check_energies(sc, system, y0, qs, points)
    _check_observers(sc, system, infos)
    _check_report(sc, _AtStart(system), infos, terms, float(system.lyapunov(y0)))


def _check_points(sc, system, points: np.ndarray) -> None:
    with np.errstate(all="ignore"):
        sq = np.sum(np.asarray(points, float) ** 2, axis=-1)
    for p in np.flatnonzero(~np.isfinite(sq)):
        i = int(system.point_owner[p])
        a = sc.cfg.agents[i]
        key = f"agents[{i}].base" if a.base is not None and not system.joint_space else f"agents[{i}].q0"
        raise sc.error(key, f"agent '{a.name}' starts with a tracked point at {np.asarray(points[p]).tolist()} "
                       "whose squared norm is not finite; use positions well below 1e150 [m]")


def _check_energies(sc, system, y0: np.ndarray, qs, points: np.ndarray) -> dict[str, float]:
    """Each term of V_col(0) finite; returns them, keyed by the scenario key that scales each."""
    from ..mathematics import avoidance
    from ..mathematics.formation import formation_energy

    terms: dict[str, float] = {}
    with np.errstate(all="ignore"):
        for i, a in enumerate(system.agents):
            v = np.asarray(a.v0, float)
            terms[f"agents[{i}].v0"] = kin = float(0.5 * v @ (np.asarray(a.robot.mass_matrix(np.asarray(a.q0))) @ v))
            if not _finite(kin):
                raise sc.error(f"agents[{i}].v0", f"the initial kinetic energy of agent '{a.name}' is not finite "
                               f"with v0 = {v.tolist()}; use velocities well below 1e150")
        X = system.tracked(points)
        if not _finite(formation_energy(X, system.target, system.offsets, system.edges, 1.0)):
            raise _blame_largest(sc, [("formation.target", system.target)]
                                 + [(f"agents[{i}].offset", o) for i, o in enumerate(system.offsets)],
                                 "the formation energy ½‖S X̃‖²")
        terms["control.k"] = form = formation_energy(X, system.target, system.offsets, system.edges, system.gains.k)
        if not _finite(form):
            raise sc.error("control.k", f"the formation energy ½ k ‖S X̃‖² is not finite with k = "
                           f"{system.gains.k:g}; use a smaller k")
        R, r = system.R, system.r  # (R², r², 4κ(R² − r²) finite: check_gains)
        pot = avoidance.avoidance_potential(points, R, r, owner=system.point_owner, allowed=system.allowed)
        if not _finite(pot):
            raise sc.error("formation.sensing_radius", f"the barrier Σ V_ij at the start is not finite with R = {R:g}, "
                           f"r = {r:g}; use a smaller sensing_radius")
        terms["formation.avoidance_gain"] = system.kappa * float(pot)
        if not _finite(terms["formation.avoidance_gain"]):
            raise sc.error("formation.avoidance_gain", f"κ Σ V_ij at the start is not finite with κ = "
                           f"{system.kappa:g}; use a smaller avoidance_gain")
    if system.bodies is not None:
        key, terms[key] = _check_bodies(sc, system, qs)
    with np.errstate(all="ignore"):
        total = system.lyapunov(y0)
    if not _finite(total):  # each term is finite, their sum is not
        raise _largest_term(sc, terms, f"V_col(0) = {total} is not finite although each of its terms is")
    return terms


def _largest_term(sc, terms: dict[str, float], why: str) -> ScenarioError:
    """An error on the key of the largest term of V_col(0) (the one that made its bound overflow)."""
    key = max(terms, key=lambda k: abs(terms[k]))
    return sc.error(key, f"{why}: the largest term of V_col(0), {terms[key]:.4g}, comes from {key}; "
                    "lower it (V_col(0) must stay well below 1e300 for the guarantees' bounds to be finite)")


def _barrier_classes(sc) -> list[tuple[str, float | None, float | None, float]]:
    """(key, R, r, κ) of ``[bodies]`` and of each cell table ([[obstacles]], [self_collision],
    [joint_limits]); a radius or gain a table leaves unset is the one of ``[bodies]``."""
    b = sc.cfg.bodies

    def own(cfg, name):
        v = getattr(cfg, name, None)
        return float(v) if v is not None else (float(getattr(b, name)) if b is not None else None)

    out = [("bodies", float(b.sensing_radius), float(b.avoidance_radius), float(b.gain))] if b is not None else []
    out += [(f"obstacles[{k}]", own(o, "sensing_radius"), own(o, "avoidance_radius"), own(o, "gain") or 1.0)
            for k, o in enumerate(sc.cfg.obstacles)]
    s = sc.cfg.self_collision
    if s is not None and s.enabled:
        out.append(("self_collision", own(s, "sensing_radius"), own(s, "avoidance_radius"), own(s, "gain") or 1.0))
    j = sc.cfg.joint_limits
    if j is not None and j.enabled:
        out.append(("joint_limits", None, None, float(j.gain)))  # radii in [rad]: margin, clearance
    return out


def _check_bodies(sc, system, qs) -> tuple[str, float]:
    """(key, Σ κ V of every body barrier at the start), the key the one that scales it most; a
    radius or gain that overflows is refused on its own key (an obstacle's, not ``[bodies]``'s)."""
    classes = _barrier_classes(sc)
    for key, R, r, _ in classes:
        if R is None or r is None:
            continue
        with np.errstate(all="ignore"):
            ok = _finite((np.float64(R) ** 2 - np.float64(r) ** 2) ** 2)
        if not ok:
            raise sc.error(f"{key}.sensing_radius", f"sensing_radius = {R:g} [m] is too large: (R² − r²)² in "
                           "the body barrier is not finite; use a sensing_radius well below 1e75 [m]")
    with np.errstate(all="ignore"):
        try:
            pot = float(system.bodies.potential(qs))
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            pot = math.nan
    key, _, _, gain = max(classes, key=lambda c: c[3])  # the largest gain scales the potential most
    if not _finite(pot):
        if gain > 1.0:
            raise sc.error(f"{key}.gain", f"the body barrier Σ κ_b V at the start is not finite ({pot}) with "
                           f"{key}.gain = {gain:g}; use a smaller gain")
        radii = [c for c in classes if c[1] is not None]
        if radii:
            key, R, _, _ = max(radii, key=lambda c: c[1])
            raise sc.error(f"{key}.sensing_radius", f"the body barrier Σ κ_b V at the start is not finite "
                           f"({pot}) with {key}.sensing_radius = {R:g} [m]; use a smaller sensing_radius")
        raise sc.error("joint_limits", f"the cell's barrier potential at the start is not finite ({pot}); "
                       "start farther from the joint limits")
    return f"{key}.gain", pot


#: Observer numbers the report squares and sums over agents, and the key behind each when not 'auto'.
_OBSERVER_FIELDS = {"eta": "eta", "omega": "omega", "robust_gain": "robust_gain", "c": "L"}


def _observer_key(sc, i: int, field: str) -> str:
    """The key that set an observer number of agent i: its override or [observer]; for an 'auto'
    number, the disturbance it was derived from."""
    over = sc.cfg.agents[i].observer
    base = f"agents[{i}].observer" if over is not None and getattr(over, field, None) is not None else "observer"
    cfg = over if base != "observer" else sc.cfg.observer
    if getattr(cfg, field, None) == "auto":
        return f"agents[{i}].disturbance" if sc.cfg.agents[i].disturbance is not None else "disturbance"
    return f"{base}.{field}"


def _check_observers(sc, system, infos: list[dict]) -> None:
    """Each observer number (η, ω, ρ, c) squared times N² stays finite: the report's ν and forcing
    terms square and sum them over agents (an ω of 1e308 overflowed there)."""
    n2 = float(system.N) ** 2
    for i, info in enumerate(infos):
        for name, field in _OBSERVER_FIELDS.items():
            v = info.get(name)
            if v is None or isinstance(v, str):
                continue
            with np.errstate(all="ignore"):
                ok = _finite(np.float64(v) * np.float64(v) * n2)
            if not ok:
                key = _observer_key(sc, i, field)
                raise sc.error(key, f"the observer's {name} = {float(v):.4g} of agent '{system.agents[i].name}' is "
                               "too large: its square over the fleet overflows the guarantees' bounds; use a value "
                               "well below 1e150")


class _AtStart:
    """The fleet as the guarantees' report sees it before the run: nothing evaluated (no torque
    saturated), and no law built for it (attributes otherwise those of the system)."""

    def __init__(self, system):
        self._system = system
        self.saturated = np.zeros(system.N, dtype=int)

    def __getattr__(self, name: str):
        return getattr(self._system, name)


def _check_report(sc, system, infos: list[dict], terms: dict[str, float], v0: float) -> None:
    """The guarantees' report at t = 0 (what the run computes at its end) must be finite."""
    from .guarantees import theory_report

    start = {"t": np.zeros(1), "V_col": np.array([v0])}  # one sample: V_col(0), no trajectory
    try:
        with np.errstate(all="ignore"):
            rep = theory_report(sc, system, infos, start, {}, min_distance=math.inf, status="completed", search=False)
        bad = [k for k in REPORT_KEYS if rep.get(k) is not None and not _finite(rep[k])]
        why = ", ".join(f"{k} = {rep[k]}" for k in bad)
    except (FleetError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        bad, why = ["error"], str(exc)
    if not bad:
        return
    W = rep.get("transient_energy") if bad != ["error"] else None
    if W is None or (_finite(W) and W <= max(abs(t) for t in terms.values())):
        raise _largest_term(sc, terms, f"the guarantees' numbers at the start are not finite ({why})")
    keys = [f"agents[{i}].d_hat0" for i, a in enumerate(sc.cfg.agents) if a.d_hat0 is not None]
    raise sc.error(
        "observer" if not keys else keys[0],
        f"the guarantees' numbers at the start are not finite ({why}): the observers' initial error "
        "‖d(0) − d̂(0)‖, their gains or the disturbance bounds overflow; use smaller d_hat0, disturbance "
        "amplitudes or observer gains",
    )
