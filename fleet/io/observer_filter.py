"""``observer.filter_hz``: the low-pass on the estimate the sampled controller applies, per agent, and what
it adds to the observers' bounds (docs/controller.md). Imports nothing of the plant or the loop."""

from __future__ import annotations

import math

from .scenario import Scenario


def observer_filters(sc: Scenario, simulated: bool = True) -> list[float]:
    """Per agent ``observer.filter_hz`` [Hz] (the agent's ``[agents.observer]`` value if set; 0 = none).

    Raises:
        ScenarioError: (``simulated``) a filter in a continuous-time run (the controller that filters
            d̂ ticks); a controller for real arms (``simulated=False``) always ticks.
    """
    out = []
    for i, a in enumerate(sc.cfg.agents):
        over = a.observer.filter_hz if a.observer is not None else None
        f = float(over if over is not None else sc.cfg.observer.filter_hz)
        if simulated and f > 0 and sc.cfg.simulation.control_rate == 0:
            key = f"agents[{i}].observer.filter_hz" if over is not None else "observer.filter_hz"
            raise sc.error(key, f"filter_hz = {f:g} filters the estimate the sampled controller applies: "
                           "set simulation.control_rate > 0 (e.g. 1000) or filter_hz = 0")
        out.append(f)
    return out


def filter_lag_bound(d, filter_hz: float) -> float | None:
    r"""What ``observer.filter_hz`` adds to the bound on the applied estimate's error [N m].

    The filter F (first order, ω_f = 2π f_c, impulse response ω_f e^{−ω_f t} ≥ 0 of integral 1)
    gives d̂_f = F d̂, so d − d̂_f = (d − F d) + F e and ‖F e‖ ≤ sup ‖e‖ (the observer's bound).
    For a differentiable d, ‖d − F d‖ ≤ sup ‖ḋ‖ / ω_f; for a piecewise-constant d with jumps of
    at most J at least T apart, ‖d − F d‖ ≤ J / (1 − e^{−ω_f T}). None: neither applies.
    """
    omega = 2 * math.pi * filter_hz
    if d.is_continuous:
        return d.sup_rate() / omega
    if d.sup_rate() == 0 and d.min_jump_interval() > 0:
        return d.max_jump() / (1.0 - math.exp(-omega * d.min_jump_interval()))
    return None

