"""What a run records: preallocated samples of the closed loop, and the finished (or stopped) run."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..io.results import RunData
from .system import FleetSystem


@dataclass
class SimulationResult(RunData):
    """A finished (or stopped) run: arrays, summary, and why it stopped."""

    status: str = "completed"  # "completed" | "diverged" | "interrupted"
    error: str | None = None
    cpu_time_s: float = math.nan  # CPU time of the simulating thread: not inflated by other threads or processes

    @property
    def ok(self) -> bool:
        return self.status == "completed"


class Recorder:
    """Preallocated storage for the recorded samples."""

    def __init__(self, system: FleetSystem, n: int):
        self.system, self.n, self.k = system, n, 0
        P, m, N = len(system.point_owner), system.m, system.N
        self.t = np.full(n, np.nan)
        self.y = np.full((n, system.nq_total + 2 * system.nv_total), np.nan)
        self.points = np.full((n, P, m), np.nan)
        self.tau = np.full((n, system.nv_total), np.nan)
        self.d = np.full((n, system.nv_total), np.nan)
        self.d_hat = np.full((n, system.nv_total), np.nan)
        self.d_lumped = np.full((n, system.nv_total), np.nan)
        self.e_norm = np.full((n, N), np.nan)
        self.q_measured: np.ndarray | None = None  # sampled runs: what the controller measured
        self.v_measured: np.ndarray | None = None

    def add(self, t: float, y: np.ndarray, info: dict) -> None:
        if self.k >= self.n:
            return
        k = self.k
        self.t[k] = t
        self.y[k] = y
        self.points[k] = info["points"]
        flat = info.get("_flat")  # the evaluator's (τ, d, d̂, d_lumped) already concatenated
        if flat is None:
            flat = [np.concatenate(info[key]) for key in ("tau", "d", "d_hat")]
            flat.append(np.concatenate(info["d_lumped"]) if "d_lumped" in info else flat[1])
        self.tau[k], self.d[k], self.d_hat[k], self.d_lumped[k] = flat
        e = info.get("e_norm")
        if e is None:
            lumped = info.get("d_lumped", info["d"])
            e = [float(np.linalg.norm(a - b)) for a, b in zip(lumped, info["d_hat"], strict=True)]
        self.e_norm[k] = e
        measured = info.get("measured")
        if measured is not None:
            if self.q_measured is None:
                self.q_measured = np.full_like(self.y[:, : self.system.nq_total], np.nan)
                self.v_measured = np.full_like(self.tau, np.nan)
            self.q_measured[k] = np.concatenate(measured[0])
            self.v_measured[k] = np.concatenate(measured[1])  # type: ignore[index]
        self.k += 1

    def arrays(self) -> tuple[dict, dict]:
        s, k = self.system, self.k
        nq, nv = s.nq_total, s.nv_total
        q, v = self.y[:k, :nq], self.y[:k, nq : nq + nv]
        agent = {
            "q": [q[:, sl] for sl in s.q_slices],
            "v": [v[:, sl] for sl in s.v_slices],
            "tau": [self.tau[:k, sl] for sl in s.v_slices],
            "d": [self.d[:k, sl] for sl in s.v_slices],
            "d_hat": [self.d_hat[:k, sl] for sl in s.v_slices],
            "d_lumped": [self.d_lumped[:k, sl] for sl in s.v_slices],
        }
        if self.q_measured is not None and self.v_measured is not None:
            agent["q_measured"] = [self.q_measured[:k, sl] for sl in s.q_slices]
            agent["v_measured"] = [self.v_measured[:k, sl] for sl in s.v_slices]
        pts = self.points[:k]
        x = pts[:, s.point_index[:-1]]
        target = np.array([s.target_at(t) for t in self.t[:k]]).reshape(k, s.m)  # x*(t), (T, m)
        moving = s.path is not None
        V = np.array([s.lyapunov(self.y[j], target[j] if moving else None) for j in range(k)])
        form = np.array([s.formation_error(pts[j], target[j] if moving else None) for j in range(k)])
        dmin = np.array([s.min_distance(pts[j]) for j in range(k)]) if s.N > 1 else np.full(k, np.inf)
        arrays = {
            "t": self.t[:k],
            "x": x,
            "points": pts,
            "point_owner": s.point_owner.copy(),
            "e_norm": self.e_norm[:k],
            "V_col": V,
            "formation_error": form,
            "min_distance": dmin,
            "target": target,
            "offsets": s.offsets.copy(),
            "edges": np.array(s.edges, dtype=int).reshape(-1, 2),
        }
        return arrays, agent
