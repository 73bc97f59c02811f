"""``[supervisor]`` and ``[agents.supervisor]``: the options of the sampled controller's supervisor
(:class:`~fleet.controller.supervisor.Supervisor`, docs/controller.md). Imports nothing of the plant or the loop."""

from __future__ import annotations

import math

from ..controller.supervisor import JUMP_MARGIN, LIMIT_MARGIN
from .scenario import Scenario


def supervisor_options(sc: Scenario, robots, simulated: bool = True) -> dict:
    """The keyword arguments ``max_velocity``, ``jump_margin``, ``limit_margin`` of
    :class:`~fleet.controller.controller.FleetController` (``robots``: the agents' nominal robots).

    ``max_velocity`` per agent: None (the URDF velocity limits), a number or an (nv,) list [rad/s or m/s].

    Raises:
        ScenarioError: (``simulated``) the table in a continuous-time run (the supervisor screens the
            ticks of the sampled controller); a per-joint list of the wrong length or with an entry ≤ 0.
    """
    cfg = sc.cfg.supervisor
    overrides = [a.supervisor for a in sc.cfg.agents]
    if simulated and sc.cfg.simulation.control_rate == 0 and (cfg is not None or any(overrides)):
        key = "supervisor" if cfg is not None else f"agents[{overrides.index(next(o for o in overrides if o))}]" \
            ".supervisor"
        raise sc.error(key, "the supervisor screens the ticks of the sampled controller: set "
                       "simulation.control_rate > 0 (e.g. 1000) or remove the table")
    default = None if cfg is None else cfg.max_velocity
    velocities: list = []
    for i, (over, rb) in enumerate(zip(overrides, robots, strict=True)):
        v = over.max_velocity if over is not None and over.max_velocity is not None else default
        if isinstance(v, list):
            key = f"agents[{i}].supervisor.max_velocity"
            if len(v) != rb.nv:
                raise sc.error(key, f"one bound per joint: {rb.nv} numbers for this robot, got {len(v)}")
            bad = [x for x in v if not (math.isfinite(x) and x > 0)]
            if bad:
                raise sc.error(key, f"every bound must be a number > 0 [rad/s or m/s], got {bad[0]!r}")
        velocities.append(v)
    jump = JUMP_MARGIN if cfg is None or cfg.jump_margin is None else float(cfg.jump_margin)
    limit = LIMIT_MARGIN if cfg is None or cfg.limit_margin is None else float(cfg.limit_margin)
    return {"max_velocity": velocities, "jump_margin": jump, "limit_margin": limit}
