r"""Random initial configurations for Monte Carlo sweeps, drawn outside Ω.

Ω is the set of configurations with two tracked points within the avoidance
radius r. A sweep's seed draws every agent's initial configuration with
``numpy.random.default_rng(seed)`` (the same seed gives the same draw for every
parameter value: common random numbers):

- **joint space** (x_i = q_i): uniformly in the box spanned by the scenario's
  initial positions, expanded by the sensing radius R on each side,
  :math:`[\min_i q_{i,k} - R,\ \max_i q_{i,k} + R]` per coordinate k, clipped to
  the robot's finite joint limits;
- **task space** (arms): q0 perturbed by a uniform step of ±0.1 rad per joint,
  :math:`q = q_0 \oplus u`, :math:`u \sim U[-0.1, 0.1]^{n_v}`
  (``Robot.integrate``, so continuous joints with nq ≠ nv stay on their manifold).

Agents are placed in order; each is redrawn until all its avoidance points are
more than 1.05 r from the points of the agents already placed (at most
:data:`MAX_DRAWS` draws, then the run fails with a message).
"""

from __future__ import annotations

import numpy as np

from ..errors import ScenarioError

INIT_METHOD = (
    "box+R|q0+-0.1rad|clear1.05r|v1"  # part of every run key: change it if the draw changes
)
CLEARANCE = 1.05  # accepted points are more than CLEARANCE * r apart
JOINT_STEP = 0.1  # [rad] half-width of the task-space perturbation
MAX_DRAWS = 10_000  # per agent


def joint_space_box(system) -> tuple[np.ndarray, np.ndarray]:
    """The box (lower, upper), each of shape (nv,), that joint-space draws come from."""
    q0 = np.array([a.q0 for a in system.agents])  # (N, nv)
    return q0.min(axis=0) - system.R, q0.max(axis=0) + system.R


def random_initial_configurations(system, seed: int) -> list[np.ndarray]:
    """One configuration per agent (shapes (nq_i,)), pairwise clear of Ω by the margin.

    Args:
        system: a :class:`~fleet.loop.system.FleetSystem` built from the scenario (its
            agents' ``q0`` are the nominal initial configurations).
        seed: seeds ``numpy.random.default_rng``.

    Raises:
        ScenarioError: an agent could not be placed within :data:`MAX_DRAWS` draws.
    """
    rng = np.random.default_rng(seed)
    clear = CLEARANCE * system.r
    placed: list[np.ndarray] = []  # avoidance points of the agents placed so far, (P_i, m)
    out = []
    draw = _joint_draw(system, rng) if system.joint_space else _task_draw(rng)
    for a in system.agents:
        for _ in range(MAX_DRAWS):
            q = draw(a)
            pts = _points(system, a, q)
            if all(_min_dist(pts, p) > clear for p in placed):
                break
        else:
            raise ScenarioError(
                f"could not place agent '{a.name}' more than {CLEARANCE} r = {clear:.4g} from "
                f"the others in {MAX_DRAWS} random draws (seed {seed}); use fewer agents, a "
                "larger spread of q0, or --no-randomize"
            )
        placed.append(pts)
        out.append(q)
    return out


def _joint_draw(system, rng: np.random.Generator):
    lo, hi = joint_space_box(system)

    def draw(a) -> np.ndarray:
        jl, ju = a.robot.lower_position_limit, a.robot.upper_position_limit
        ok = np.isfinite(jl) & np.isfinite(ju) & (ju > jl)
        lo_a = np.where(ok, np.maximum(lo, jl), lo)
        hi_a = np.where(ok, np.minimum(hi, ju), hi)
        bad = lo_a >= hi_a  # the box misses the limits: keep the box
        return rng.uniform(np.where(bad, lo, lo_a), np.where(bad, hi, hi_a))

    return draw


def _task_draw(rng: np.random.Generator):
    def draw(a) -> np.ndarray:
        return a.robot.integrate(a.q0, rng.uniform(-JOINT_STEP, JOINT_STEP, a.nv))

    return draw


def _points(system, a, q: np.ndarray) -> np.ndarray:
    """The avoidance points of agent ``a`` at ``q``, shape (P_a, m)."""
    if system.joint_space:
        return q[None, :]
    return np.array([a.robot.frame_position(q, f) for f in (a.frame, *a.extra_frames)])


def _min_dist(p: np.ndarray, q: np.ndarray) -> float:
    return float(np.min(np.linalg.norm(p[:, None, :] - q[None, :, :], axis=-1)))
