r"""The largest fleet ``fleet`` accepts, refused before any expensive work.

The closed loop holds dense N x N arrays (the adjacency and Laplacian of the
communication graph, the Laplacian with the master term that the stacked
dynamics build, temporaries): about :data:`DENSE_MATRICES` of them, each
:math:`8 N^2` bytes. Validation loads a robot and samples M(q) for σ̄ per agent
(measured: about :data:`SECONDS_PER_AGENT` s per point-mass agent on a 2-core
machine; arms cost more). At N = 100 000 that is about 400 GB and 800 s, so a
fleet of more than :data:`MAX_AGENTS` agents is refused right after the TOML
is parsed, with these estimates, before the schema, any robot or any graph
(``fleet check`` of a 100 000-agent file answers in the time ``tomllib``
takes to read it, about 4 s for 7.7 MB).
"""

from __future__ import annotations

from .errors import ScenarioError

MAX_AGENTS = 2000  # 5 dense 2000 x 2000 arrays: 160 MB; validation about 16 s
DENSE_MATRICES = 5  # N x N float64 arrays alive at once while a fleet is built
SECONDS_PER_AGENT = 0.008  # [s] validation per agent, measured (3000 point masses: 24 s)


def estimate(n_agents: int) -> tuple[float, float]:
    """(bytes of the dense N x N arrays, seconds of validation) for a fleet of ``n_agents``."""
    return DENSE_MATRICES * 8.0 * n_agents**2, SECONDS_PER_AGENT * n_agents


def check_fleet_size(raw, source: str | None) -> None:
    """Refuse a raw scenario table with more than :data:`MAX_AGENTS` ``[[agents]]``.

    Raises:
        ScenarioError: at key ``agents``, with the memory and time estimates.
    """
    agents = raw.get("agents") if isinstance(raw, dict) else None
    if not isinstance(agents, list) or len(agents) <= MAX_AGENTS:
        return
    n = len(agents)
    memory, seconds = estimate(n)
    raise ScenarioError(
        f"{n} agents are more than fleet supports (at most {MAX_AGENTS}): the fleet's dense N x N "
        f"graph arrays alone would take about {memory / 1e9:.3g} GB and validating it about "
        f"{seconds:.0f} s; use at most {MAX_AGENTS} agents",
        source=source,
        key="agents",
    )
