r"""Which body pairs avoid each other, with which radii and gain, and the broad phase.

Bodies of all agents are numbered globally (agent by agent, in body order).
Every pair of bodies of *different* agents is a candidate; per-pair parameters
are (B, B) symmetric matrices: sensing radius R, avoidance radius r, gain κ and
an ``enabled`` mask. :class:`PairOverride` changes them for the pairs of two
agents, optionally for one body of each.

The broad phase bounds each body by a sphere (centre :math:`c_b`, radius
:math:`\rho_b`) and keeps a pair when the spheres' gap
:math:`\|c_a - c_b\| - \rho_a - \rho_b < R_{ab}`: the body distance is at least
the gap, so no pair within its sensing radius is dropped. Below
:data:`KDTREE_MIN_BODIES` bodies every enabled pair is tested (vectorised);
from there on ``scipy.spatial.cKDTree.query_pairs`` over the centres with radius
:math:`\max R + 2\max\rho` proposes the pairs, and the same gap test filters them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from ..errors import ScenarioError

#: From this many bodies the broad phase uses a k-d tree instead of testing every pair.
#: Measured (fleet.bench.bodies): 3 UR5s = 24 bodies, brute force faster; 16 UR5s = 128 bodies, tree faster.
KDTREE_MIN_BODIES = 64


@dataclass(frozen=True)
class PairOverride:
    """Parameters for the body pairs of two agents (all their pairs, or one body of each).

    Attributes:
        agents: the two agent names.
        bodies: ``None`` (every pair of the two agents) or one body name of each, in
            the order of ``agents``.
        sensing_radius, avoidance_radius, gain: new values, ``None`` to keep.
        enabled: ``False`` drops the pairs from avoidance and from the checks.
    """

    agents: tuple[str, str]
    bodies: tuple[str, str] | None = None
    sensing_radius: float | None = None
    avoidance_radius: float | None = None
    gain: float | None = None
    enabled: bool = True


class PairTable:
    """Per-pair parameters over B bodies and the broad phase.

    Args:
        owner: agent index of every body, shape (B,).
        radii: bounding-sphere radius of every body [m], shape (B,).
        body_names: per agent, its body names.
        agent_names: agent names, in agent order.
        sensing_radius: R_body [m], default for every pair.
        avoidance_radius: r_body [m], default for every pair (0 < r < R).
        gain: κ_body, default for every pair (> 0).
        overrides: applied in order (a later one wins where they overlap).
        inter_robot: ``False`` disables every pair (the bodies still serve the cell's other barriers).

    Raises:
        ScenarioError: radii not ``R > r > 0``, non-positive gain, unknown agent or
            body in an override (the message lists the valid names).
    """

    def __init__(self, owner, radii, body_names, agent_names, sensing_radius, avoidance_radius, gain=1.0,
                 overrides=(), inter_robot=True):
        self.owner = np.asarray(owner, dtype=np.intp)
        self.radii = np.array(radii, dtype=float)
        B = len(self.owner)
        self.agent_names = tuple(agent_names)
        self.offsets = np.concatenate([[0], np.cumsum([len(n) for n in body_names])]).astype(np.intp)
        self.body_names = tuple(tuple(n) for n in body_names)
        self.R = np.full((B, B), float(sensing_radius))
        self.r = np.full((B, B), float(avoidance_radius))
        self.gain = np.full((B, B), float(gain))
        self.enabled = (self.owner[:, None] != self.owner[None, :]) & bool(inter_robot)
        self._source = np.full((B, B), -1, dtype=np.intp)  # override that last set a pair's radii
        for k, ov in enumerate(overrides):
            self._apply(k, ov)
        self._check()
        i, j = np.nonzero(np.triu(self.enabled, 1))
        self.I, self.J = i.astype(np.intp), j.astype(np.intp)
        self._R_pairs = self.R[self.I, self.J]
        self.R_max = float(self._R_pairs.max()) if len(self.I) else 0.0
        # brute force: R_ab + rho_a + rho_b on enabled pairs a < b, -inf elsewhere
        self._thr = np.full(self.R.shape, -np.inf)
        self._thr[self.I, self.J] = self._R_pairs + self.radii[self.I] + self.radii[self.J]

    # ------------------------------------------------------------------ set-up
    def _agent(self, k: int, name: str) -> int:
        if name not in self.agent_names:
            raise ScenarioError(f"unknown agent {name!r}; agents: {', '.join(self.agent_names)}",
                                key=f"bodies.pairs[{k}].agents")
        return self.agent_names.index(name)

    def _body_range(self, k: int, agent: int, body: str | None) -> np.ndarray:
        lo, hi = self.offsets[agent], self.offsets[agent + 1]
        if body is None:
            return np.arange(lo, hi)
        names = self.body_names[agent]
        if body not in names:
            raise ScenarioError(
                f"agent '{self.agent_names[agent]}' has no body {body!r}; bodies: {', '.join(names)}",
                key=f"bodies.pairs[{k}].bodies")
        return np.array([lo + names.index(body)])

    def _apply(self, k: int, ov: PairOverride) -> None:
        a, b = (self._agent(k, n) for n in ov.agents)
        if a == b:
            raise ScenarioError(f"a body pair needs two different agents, got {list(ov.agents)!r} "
                                "(a robot's own links: [self_collision])", key=f"bodies.pairs[{k}].agents")
        ba, bb = ov.bodies if ov.bodies is not None else (None, None)
        rows, cols = self._body_range(k, a, ba), self._body_range(k, b, bb)
        for M, v in ((self.R, ov.sensing_radius), (self.r, ov.avoidance_radius), (self.gain, ov.gain)):
            if v is not None:
                M[np.ix_(rows, cols)] = M[np.ix_(cols, rows)] = float(v)
        if ov.sensing_radius is not None or ov.avoidance_radius is not None:
            self._source[np.ix_(rows, cols)] = self._source[np.ix_(cols, rows)] = k
        self.enabled[np.ix_(rows, cols)] = self.enabled[np.ix_(cols, rows)] = bool(ov.enabled)

    def _check(self) -> None:
        m = self.enabled
        if not m.any():
            return
        R, r, g = self.R[m], self.r[m], self.gain[m]
        bad = ~(np.isfinite(R) & (r > 0) & (R > r))
        if bad.any():
            k = int(np.argmax(bad))
            a, b = self._pair_of(m, k)
            src = int(self._source[a, b])
            raise ScenarioError(
                f"body avoidance needs sensing_radius > avoidance_radius > 0 [m], got R_body = {R[k]:g}, "
                f"r_body = {r[k]:g} for {self.describe(a, b)}; raise sensing_radius or lower avoidance_radius",
                key=f"bodies.pairs[{src}]" if src >= 0 else "bodies.avoidance_radius")
        if not np.all(np.isfinite(g) & (g > 0)):
            raise ScenarioError(f"body avoidance gain must be positive, got {g[g <= 0][0]:g}", key="bodies.gain")

    def _pair_of(self, mask: np.ndarray, k: int) -> tuple[int, int]:
        i, j = np.nonzero(mask)
        return int(i[k]), int(j[k])

    # ----------------------------------------------------------------- naming
    def local(self, body: int) -> tuple[int, int]:
        """(agent index, body index within the agent) of a global body index."""
        agent = int(self.owner[body])
        return agent, int(body - self.offsets[agent])

    def name(self, body: int) -> tuple[int, str]:
        """(agent index, body name) of a global body index."""
        agent, k = self.local(body)
        return agent, self.body_names[agent][k]

    def describe(self, a: int, b: int) -> str:
        """``agent 'x' body 'y' and agent 'z' body 'w'`` for two global body indices."""
        (ia, na), (ib, nb) = self.name(a), self.name(b)
        return (f"agent '{self.agent_names[ia]}' body '{na}' and agent '{self.agent_names[ib]}' "
                f"body '{nb}'")

    # ------------------------------------------------------------ broad phase
    def candidates(self, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Enabled pairs (I, J), I < J, whose bounding spheres are less than R_IJ apart.

        Args:
            centres: world bounding-sphere centres (B, 3) [m].
        """
        if len(self.owner) < KDTREE_MIN_BODIES:
            i, j = np.nonzero(cdist(centres, centres) < self._thr)
            return i.astype(np.intp), j.astype(np.intp)
        radii = self.radii
        reach = self.R_max + 2.0 * float(radii.max(initial=0.0))
        found = cKDTree(centres).query_pairs(reach * (1 + 1e-9), output_type="ndarray")
        if len(found) == 0:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        i, j = np.sort(found, axis=1).T.astype(np.intp)
        keep = self.enabled[i, j]
        i, j = i[keep], j[keep]
        diff = centres[i] - centres[j]
        gap = np.sqrt(np.einsum("ij,ij->i", diff, diff)) - radii[i] - radii[j]
        close = gap < self.R[i, j]
        return i[close], j[close]
