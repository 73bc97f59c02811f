r"""Verified supremum of the formation error over the limit set 𝒜: interval branch-and-bound.

The set (joint space, x_i = q_i, avoidance inside the potential Φ; docs/guarantees.md):

.. math:: \mathcal A = \{X : \|\nabla_i\Phi(X)\| \le B_i\ \forall i,\ \Phi(X) \le \bar V\},\qquad
          \Phi = \tfrac12 k\|SZ\|^2 + \kappa\sum_{(i,j)} V_{ij},

with B_i = ρ_i + ē_i and, on 𝒜, ‖x_1 − x*‖ ≤ μ = Σ_i B_i / k. The search runs over the
positions relative to the master, y_i = x_i − x_1 (y_1 = 0), shape (N − 1, m):

- the master term k(x_1 − x*) enters only ∇_1Φ; it is relaxed to ‖·‖ ≤ kμ, so agent 1's
  constraint becomes ‖∇_1Φ − k(x_1 − x*)‖ ≤ B_1 + kμ and every constraint depends on y only;
- with all offsets c_i equal, every remaining term is invariant under rotations and
  reflections of y, so y_2 is put on the first axis (≥ 0) and y_3 in the upper half plane
  (m = 2, 3): 2 of 6 coordinates go for the paper's fleets;
- Φ ≤ V̄ gives every avoidance pair d ≥ d_V (κ V_ij ≤ V̄): boxes closer are pruned, and
  the avoidance coefficient c(d²) of (2) is monotone in d² on (r², ∞), so its enclosure over
  a box is the enclosure at the two ends (tight).

A box is *pruned* when the interval enclosure of some ‖∇_iΦ‖² lies above B_i², or of Φ
above V̄, or of some pair's d² below d_V². The objectives are ‖SZ‖² ≤ μ² + Σ_edges ‖z_i − z_j‖²
and ‖Z‖² ≤ Σ_i (μ + ‖y_i − (c_i − c_1)‖)². The result is max(L, max of the objective's upper
enclosure over the boxes not pruned), L the best value at a box centre not pruned: boxes whose
upper enclosure is below L are dropped (they cannot raise the supremum above L). So the bound
holds however early the search stops (budget); it is tight when ``complete``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .intervals import Interval, norm_squared


@dataclass(frozen=True)
class LimitSetProblem:
    """Data of 𝒜 (joint space).

    Attributes:
        k: formation stiffness; kappa: avoidance gain κ; R, r: radii [m].
        edges: graph edges (i, j), agent 0 the master; pairs: avoidance pairs (i, j), i < j.
        offsets: c_i − c_0, shape (N, m).
        B: ρ_i + ē_i per agent, shape (N,); mu: bound on ‖x_1 − x*‖.
        v_bar: V̄; d_floor: d_V (≤ every avoidance pair's distance on 𝒜).
        box: initial half-width of every y_i component [m] (sound: from ‖SZ‖² ≤ 2V̄/k).
    """

    k: float
    kappa: float
    R: float
    r: float
    edges: tuple[tuple[int, int], ...]
    pairs: tuple[tuple[int, int], ...]
    offsets: np.ndarray
    B: np.ndarray
    mu: float
    v_bar: float
    d_floor: float
    box: np.ndarray

    @property
    def N(self) -> int:
        return int(self.offsets.shape[0])

    @property
    def m(self) -> int:
        return int(self.offsets.shape[1])

    @property
    def symmetric(self) -> bool:
        """All offsets equal: Φ's relative part is invariant under rotations of y."""
        return bool(np.all(np.abs(self.offsets) <= 0.0))


@dataclass(frozen=True)
class LimitSetBound:
    """sup over 𝒜 of ‖SZ‖ (``formation``) and ‖Z‖ (``state``), with the values attained."""

    formation: float
    state: float
    formation_attained: float  # at a box centre not pruned: the supremum is near this when complete
    state_attained: float
    boxes: int
    rounds: int
    complete: bool


def _layout(p: LimitSetProblem) -> list[tuple[int, int]]:
    """Free coordinates (agent, component) of y after the symmetry reduction."""
    free = []
    for i in range(1, p.N):
        for c in range(p.m):
            if p.symmetric and p.m in (2, 3) and ((i == 1 and c >= 1) or (i == 2 and c >= 2)):
                continue  # y_2 on axis 0, y_3 in the plane of axes 0, 1
            free.append((i, c))
    return free


def free_dimension(p: LimitSetProblem) -> int:
    """Number of coordinates the search bisects (after the symmetry reduction)."""
    return len(_layout(p))


def _initial_box(p: LimitSetProblem, free) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array([-p.box[i] for i, _ in free], float)
    hi = np.array([p.box[i] for i, _ in free], float)
    if p.symmetric:
        for n, (i, c) in enumerate(free):
            if (i == 1 and c == 0) or (i == 2 and c == 1 and p.m >= 2):
                lo[n] = 0.0  # rotation puts y_2 on axis 0 (≥ 0), reflection y_3 above it
    return lo[None], hi[None]


def _positions(p: LimitSetProblem, free, lo, hi) -> list[list[Interval]]:
    K = lo.shape[0]
    zero = Interval.point(np.zeros(K))
    P = [[zero for _ in range(p.m)] for _ in range(p.N)]
    for n, (i, c) in enumerate(free):
        P[i][c] = Interval(lo[:, n], hi[:, n])
    return P


def _coefficient(D: Interval, R2: float, r2: float, kappa: float, floor2) -> tuple[Interval, Interval]:
    """Enclosures of κ c(d²) (gradient coefficient, increasing) and κ V (decreasing) over D, D ≥ floor²."""
    dlo = np.minimum(np.maximum(D.lo, floor2), R2)
    dhi = np.minimum(np.maximum(D.hi, floor2), R2)

    def c_at(x):
        q = Interval.point(x) - r2
        return (Interval.point(x) - R2) * (q.square() * q).reciprocal() * (4.0 * (R2 - r2) * kappa)

    def v_at(x):
        q = Interval.point(x) - r2
        return ((R2 - Interval.point(x)) * q.reciprocal()).square() * kappa

    c = Interval(np.minimum(c_at(dlo).lo, 0.0), np.minimum(c_at(dhi).hi, 0.0))
    v = Interval(np.maximum(v_at(dhi).lo, 0.0), v_at(dlo).hi)
    return c, v


def _push_table(p: LimitSetProblem) -> tuple[np.ndarray, np.ndarray]:
    """Distances d_g (increasing, from d_floor to R) and lower enclosures of κ|c(d_g)|d_g (decreasing)."""
    t = np.linspace(0.0, 1.0, 4001) ** 2
    d = p.d_floor + (p.R - p.d_floor) * t
    D = Interval.point(d).square()
    c, _ = _coefficient(D, p.R * p.R, p.r * p.r, p.kappa, p.d_floor**2)
    return d, np.maximum(-c.hi * d * (1.0 - 1e-15), 0.0)


def _box_floor(p: LimitSetProblem, table, T: np.ndarray) -> np.ndarray:
    """Per box, a distance below which a pair's push κ|c(d)|d exceeds T (the cut bound), shape (K,)."""
    d, push = table
    idx = np.searchsorted(-push, -T, side="left") - 1  # last grid point with push > T
    return np.where(idx >= 0, d[np.clip(idx, 0, len(d) - 1)], p.d_floor)


def _subsets(N: int) -> list[frozenset]:
    """Agent sets whose gradient sums are checked: all proper non-empty subsets up to N = 6,
    else the single agents and their complements."""
    if N <= 6:
        return [frozenset(i for i in range(N) if mask >> i & 1) for mask in range(1, 2**N - 1)]
    singles = [frozenset([i]) for i in range(N)]
    return singles + [frozenset(range(N)) - s for s in singles]


def _evaluate(p: LimitSetProblem, free, lo, hi, table=None):
    """(not pruned (K,), upper ‖SZ‖² (K,), upper ‖Z‖² (K,))."""
    P = _positions(p, free, lo, hi)
    K = lo.shape[0]
    ok = np.ones(K, bool)
    R2, r2 = p.R * p.R, p.r * p.r
    terms = []  # (a, b, vector): the term enters ∇_aΦ with +, ∇_bΦ with −
    energy = Interval.point(np.zeros(K))
    lengths = np.zeros(K)  # Σ_e upper enclosure of ‖z_a − z_b‖
    for a, b in p.edges:
        w = [P[a][c] - P[b][c] - float(p.offsets[a, c] - p.offsets[b, c]) for c in range(p.m)]
        e2 = norm_squared(w)
        energy = energy + e2
        lengths = lengths + e2.sqrt().hi
        terms.append((a, b, [wc * p.k for wc in w]))
    phi = energy * (0.5 * p.k)
    floor2 = np.full(K, p.d_floor * p.d_floor)
    if table is not None and p.edges:  # cut bound: every pair's push <= sum B + k mu + k sum_e |z_a - z_b|
        T = float(np.sum(p.B)) + p.k * p.mu + p.k * lengths * (1.0 + 1e-12)
        floor = np.maximum(_box_floor(p, table, T), p.d_floor)
        floor2 = floor * floor
    for a, b in p.pairs:
        delta = [P[a][c] - P[b][c] for c in range(p.m)]
        D = norm_squared(delta)
        ok &= D.hi >= floor2
        cf, v = _coefficient(D, R2, r2, p.kappa, floor2)
        phi = phi + v
        terms.append((a, b, [cf * dc for dc in delta]))
    ok &= phi.lo <= p.v_bar
    for S in _subsets(p.N):  # Σ_{i∈S} ∇_iΦ: terms inside S cancel exactly, only crossing ones remain
        g = None
        for a, b, vec in terms:
            sign = (a in S) - (b in S)
            if sign:
                g = [x if sign > 0 else -x for x in vec] if g is None else \
                    [gc + x if sign > 0 else gc - x for gc, x in zip(g, vec, strict=True)]
        bound = float(sum(p.B[i] for i in S)) + (p.k * p.mu if 0 in S else 0.0)
        if g is not None:
            ok &= norm_squared(g).lo <= bound * bound
    form = energy + p.mu * p.mu
    state = Interval.point(np.full(K, p.mu * p.mu))
    for i in range(1, p.N):
        u = norm_squared([P[i][c] - float(p.offsets[i, c]) for c in range(p.m)]).sqrt()
        state = state + (u + p.mu).square()
    return ok, form.hi, state.hi


def _potential(p: LimitSetProblem, y: np.ndarray) -> tuple[float, np.ndarray]:
    """Φ with x_1 = x* and its gradient in y, shape (N − 1, m) (floats: for the seeds only)."""
    X = np.vstack([np.zeros((1, p.m)), y.reshape(p.N - 1, p.m)])
    g = np.zeros_like(X)
    phi = 0.0
    for a, b in p.edges:
        w = X[a] - X[b] - (p.offsets[a] - p.offsets[b])
        phi += 0.5 * p.k * float(w @ w)
        g[a] += p.k * w
        g[b] -= p.k * w
    R2, r2 = p.R * p.R, p.r * p.r
    for a, b in p.pairs:
        dl = X[a] - X[b]
        D = float(dl @ dl)
        if D >= R2:
            continue
        if D <= r2:
            return math.inf, np.zeros(y.size)
        phi += p.kappa * ((R2 - D) / (D - r2)) ** 2
        f = p.kappa * 4.0 * (R2 - r2) * (D - R2) / (D - r2) ** 3 * dl
        g[a] += f
        g[b] -= f
    return phi, g[1:].ravel()


def _canonical(p: LimitSetProblem, free, y: np.ndarray) -> np.ndarray:
    """y rotated/reflected into the reduced coordinates (y_2 on axis 0 ≥ 0, y_3 with axis 1 ≥ 0)."""
    y = y.reshape(p.N - 1, p.m).copy()
    if p.symmetric and p.m in (2, 3):
        e1 = y[0] / max(float(np.linalg.norm(y[0])), 1e-300)
        v = y[1] - (y[1] @ e1) * e1 if p.N >= 3 else np.zeros(p.m)
        if np.linalg.norm(v) < 1e-12:
            v = np.eye(p.m)[int(np.argmin(np.abs(e1)))] - e1 * e1[int(np.argmin(np.abs(e1)))]
        e2 = v / np.linalg.norm(v)
        Q = np.column_stack([e1, e2] + ([np.cross(e1, e2)] if p.m == 3 else []))
        y = y @ Q
    elif p.symmetric and p.m == 1:
        y = y * (1.0 if y[0, 0] >= 0 else -1.0)
    return np.array([y[i - 1, c] for i, c in free])


def _seeds(p: LimitSetProblem, free, count: int) -> np.ndarray:
    """Local minima of Φ (x_1 = x*) from ``count`` seeded random starts: points of 𝒜, shape (S, n)."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(0)
    out = []
    spread = 2.0 * p.R
    for _ in range(count):
        y0 = rng.uniform(-spread, spread, size=(p.N - 1) * p.m)
        if not math.isfinite(_potential(p, y0)[0]):
            continue
        res = minimize(lambda y: _potential(p, y), y0, jac=True, method="BFGS", options={"maxiter": 2000})
        out.append(_canonical(p, free, res.x))
    return np.array(out) if out else np.zeros((0, len(free)))


#: Results of :func:`limit_set_bound` by problem and settings (the search is deterministic: its
#: seeds come from a fixed generator), so a sweep or a test suite that certifies the same fleet
#: again pays for the search once per process. Bounded: cleared when it holds ``_MEMO_SIZE``.
_MEMO: dict[tuple, LimitSetBound] = {}
_MEMO_SIZE = 64


def _memo_key(p: LimitSetProblem, settings: tuple) -> tuple:
    arrays = tuple(np.ascontiguousarray(a, dtype=float).tobytes() for a in (p.offsets, p.B, p.box))
    return (p.k, p.kappa, p.R, p.r, p.edges, p.pairs, p.mu, p.v_bar, p.d_floor, arrays, settings)


def limit_set_bound(p: LimitSetProblem, *, tol: float = 0.02, max_boxes: int = 60_000,
                    max_rounds: int = 400, seeds: int = 12, state: bool = True) -> LimitSetBound:
    r"""Certified sup over 𝒜 of ‖SZ‖ and ‖Z‖ (module docstring), to relative ``tol`` when complete.

    Each round bisects every live box along its widest free coordinate, prunes, and drops
    the boxes that cannot raise either supremum by more than ``tol`` above the best centre
    value. Stops when no box is live (``complete``), or at ``max_boxes`` live boxes or
    ``max_rounds`` rounds (the bound is then looser, still sound). The same problem with the
    same settings is searched once per process (``_MEMO``).
    """
    key = _memo_key(p, (tol, max_boxes, max_rounds, seeds, state))
    if key not in _MEMO:
        if len(_MEMO) >= _MEMO_SIZE:
            _MEMO.clear()
        _MEMO[key] = _search(p, tol=tol, max_boxes=max_boxes, max_rounds=max_rounds, seeds=seeds, state=state)
    return _MEMO[key]


def _search(p: LimitSetProblem, *, tol: float, max_boxes: int, max_rounds: int, seeds: int,
            state: bool) -> LimitSetBound:
    """The branch-and-bound of :func:`limit_set_bound`."""
    free = _layout(p)
    table = _push_table(p)
    if not free:
        return LimitSetBound(p.mu, p.mu, p.mu, p.mu, 0, 0, True)
    lo, hi = _initial_box(p, free)
    best_f = best_s = 0.0  # squared objectives at feasible-looking centres (and seeds)
    pts = _seeds(p, free, seeds)
    if len(pts):
        okc, cf, cs = _evaluate(p, free, pts, pts)
        if np.any(okc):
            best_f, best_s = float(cf[okc].max()), float(cs[okc].max())
    done_f = done_s = 0.0  # upper enclosures of retired boxes
    rounds = 0
    while lo.shape[0] and rounds < max_rounds and lo.shape[0] <= max_boxes:
        rounds += 1
        ok, uf, us = _evaluate(p, free, lo, hi, table)
        lo, hi, uf, us = lo[ok], hi[ok], uf[ok], us[ok]
        if not lo.shape[0]:
            break
        mid = 0.5 * (lo + hi)
        okc, cf, cs = _evaluate(p, free, mid, mid)
        if np.any(okc):
            best_f, best_s = max(best_f, float(cf[okc].max())), max(best_s, float(cs[okc].max()))
        live = uf > best_f * (1 + tol) ** 2
        if state:
            live |= us > best_s * (1 + tol) ** 2
        retired = ~live
        if np.any(retired):
            done_f, done_s = max(done_f, float(uf[retired].max())), max(done_s, float(us[retired].max()))
        lo, hi, mid = lo[live], hi[live], mid[live]
        if not lo.shape[0]:
            break
        j = np.argmax(hi - lo, axis=1)
        rows = np.arange(lo.shape[0])
        split = mid[rows, j]  # children [lo, split] and [split, hi] cover the parent
        lo2, hi2 = lo.copy(), hi.copy()
        hi[rows, j] = split
        lo2[rows, j] = split
        lo, hi = np.concatenate([lo, lo2]), np.concatenate([hi, hi2])
    complete = lo.shape[0] == 0
    if not complete:  # budget hit: the live boxes' enclosures bound what they hold
        ok, uf, us = _evaluate(p, free, lo, hi, table)
        if np.any(ok):
            done_f, done_s = max(done_f, float(uf[ok].max())), max(done_s, float(us[ok].max()))
    up_f, up_s = max(best_f, done_f), max(best_s, done_s)
    return LimitSetBound(math.sqrt(up_f), math.sqrt(up_s), math.sqrt(best_f), math.sqrt(best_s),
                         int(lo.shape[0]), rounds, complete)
