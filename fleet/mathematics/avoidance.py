r"""Avoidance functions (paper eq. (2)), their gradients and the pairs they act on.

For two points at distance :math:`d = \|x_i - x_j\|` [m], a sensing radius R
and an avoidance radius r with :math:`R > r > 0`,

.. math::  V_{ij} = \Big(\min\Big\{0, \frac{d^2 - R^2}{d^2 - r^2}\Big\}\Big)^2 \quad (d > r),
           \qquad
           \frac{\partial V_{ij}}{\partial x_i} = c(d^2)\,(x_i - x_j),\quad
           c = \frac{4 (R^2 - r^2)(d^2 - R^2)}{(d^2 - r^2)^3} \quad (r < d < R),

and :math:`c = 0` for :math:`d \ge R`. :math:`V_{ij} \to +\infty` as
:math:`d \to r^+` (eq. (20)) and :math:`c < 0` inside the sensing ring, so the
control term :math:`-\partial V_{ij}/\partial x_i` pushes i away from j. For d ≤ r,
V = +inf and c is clamped to its (finite, repulsive) value at d² = r²(1 + 1e-9): the one
implementation and decision is :mod:`fleet.mathematics.avoidance_kernel`.

A *point* is any tracked position (a point mass, an arm's tool or elbow); each
point has an ``owner`` agent and points of the same owner never avoid each
other. Arrays: ``points`` of shape (P, m), ``owner`` (P,) integer agent
indices, ``allowed`` (N, N) boolean mask over owners.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..errors import ScenarioError

#: ``close_pairs(method="auto")`` switches from brute force to a k-d tree at this
#: many points. Measured with ``timeit`` (best of 7) on the development machine
#: (2 cores, numpy 2.4, scipy 1.17), for uniform clouds with ~3 neighbours within
#: R per point, m = 2 and 3 alike; ``close_pairs`` brute / k-d tree [us]:
#: P = 4: 5.9 / 17.9, 16: 10.6 / 19.3, 24: 15.9 / 20.0, 32: 23.5 / 21.3,
#: 48: 47 / 24, 64: 77 / 27, 128: 289 / 39. The curves cross near 30 points.
KDTREE_MIN_POINTS = 32

METHODS = ("auto", "brute", "kdtree")


def _check_radii(R: float, r: float) -> tuple[float, float]:
    R, r = float(R), float(r)
    if not (math.isfinite(R) and R > r > 0.0):
        raise ScenarioError(
            f"avoidance radii need R > r > 0 (finite) [m], got R = {R}, r = {r}; "
            "R is the sensing radius, r the smallest safe distance"
        )
    return R, r


def pair_value(d2: np.ndarray, R: float, r: float) -> np.ndarray:
    """Avoidance function :math:`V_{ij}` of eq. (2) from squared distances
    (:func:`fleet.mathematics.avoidance_kernel.potential`, the one implementation).

    Args:
        d2: squared distances :math:`d^2` [m^2], any shape.
        R: sensing radius [m].
        r: avoidance radius [m], ``0 < r < R``.

    Returns:
        V of the shape of ``d2`` [dimensionless]: 0 for ``d >= R``,
        ``+inf`` for ``d <= r`` (inside the avoidance region).
    """
    from .avoidance_kernel import potentials

    R, r = _check_radii(R, r)
    return potentials(d2, R * R, r * r)


def pair_gradient_coefficient(d2: np.ndarray, R: float, r: float) -> np.ndarray:
    """Scalar c with :math:`\\partial V_{ij}/\\partial x_i = c\\,(x_i - x_j)`
    (:func:`fleet.mathematics.avoidance_kernel.coefficient`, the one implementation).

    .. math::  c = \\frac{4 (R^2 - r^2)(d^2 - R^2)}{(d^2 - r^2)^3} \\le 0 \\quad (r < d < R)

    Args:
        d2: squared distances [m^2], any shape.
        R: sensing radius [m].
        r: avoidance radius [m].

    Returns:
        c [1/m^2] of the shape of ``d2``: 0 for ``d >= R``; for ``d² <= r²(1 + 1e-9)`` (a collided
        pair, where V = +inf) clamped to its value at d² = r²(1 + 1e-9): finite and repulsive, so
        that a controller never outputs NaN (:mod:`fleet.mathematics.avoidance_kernel`).
    """
    from .avoidance_kernel import coefficients

    R, r = _check_radii(R, r)
    return coefficients(d2, R * R, r * r)


def force_distance(d: np.ndarray, r) -> np.ndarray:
    """d [m] where the force coefficient is evaluated: d, or r√(1 + 1e-9) at and inside the clamp
    (:func:`fleet.mathematics.avoidance_kernel.force_distance`); r scalar or of the shape of d."""
    from .avoidance_kernel import CLAMP

    d = np.asarray(d, dtype=float)
    dc = np.asarray(r, dtype=float) * np.sqrt(1.0 + CLAMP)
    return np.where(d > dc, d, dc)


def gradient_bound(R: float, r: float, r_bar: float) -> float:
    """Bound g of eq. (22) (corrected) on :math:`\\|\\partial V_{ij}/\\partial x_i\\|`.

    For every pair at distance :math:`d \\ge \\bar r` with :math:`r < \\bar r < R`,

    .. math::  \\Big\\|\\frac{\\partial V_{ij}}{\\partial x_i}\\Big\\|
               = \\frac{4 (R^2 - r^2)(R^2 - d^2)\\, d}{(d^2 - r^2)^3}
               \\le g := \\frac{4 R (R^2 - r^2)(R^2 - \\bar r^2)}{(\\bar r^2 - r^2)^3}.

    The middle expression decreases in d on (r, R), so its maximum over
    :math:`d \\ge \\bar r` is reached at :math:`d = \\bar r` and equals
    :math:`g \\bar r / R`: g is tight up to the factor :math:`R/\\bar r`.

    Returns:
        g [1/m].

    Raises:
        ScenarioError: radii not ordered as :math:`0 < r < \\bar r < R`.
    """
    R, r = _check_radii(R, r)
    rb = float(r_bar)
    if not (r < rb < R):
        raise ScenarioError(
            f"r_bar must lie strictly between r = {r} and R = {R} [m], got {r_bar!r}; "
            "it is the smallest distance the bound (22) covers"
        )
    return 4.0 * R * (R * R - r * r) * (R * R - rb * rb) / (rb * rb - r * r) ** 3


def _tree(pts: np.ndarray):
    # an unbalanced, non-compact tree builds faster; measured faster overall here
    from scipy.spatial import cKDTree  # imported on first use (start-up of `fleet check`)

    return cKDTree(pts, balanced_tree=False, compact_nodes=False)


@lru_cache(maxsize=32)
def _triu(p: int) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(p, 1)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def _points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2:
        raise ScenarioError(f"points must have shape (P, m), got shape {pts.shape}")
    return pts


def _keep(i, j, owner, allowed) -> np.ndarray | None:
    """Mask of the pairs to keep (different owners, allowed), ``None`` to keep all."""
    if owner is not None:
        oi, oj = owner[i], owner[j]
        keep = oi != oj
        if allowed is not None:
            keep &= allowed[oi, oj]
        return keep
    return None if allowed is None else allowed[i, j]


def _owner_and_mask(p: int, owner, allowed):
    if owner is not None:
        owner = np.asarray(owner)
        if owner.shape != (p,) or owner.dtype.kind not in "iu" or (p and owner.min() < 0):
            raise ScenarioError(
                f"owner must be {p} non-negative integer agent indices (one per point), "
                f"got shape {owner.shape} dtype {owner.dtype}"
            )
    if allowed is not None:
        allowed = np.asarray(allowed, dtype=bool)
        n = int(owner.max()) + 1 if owner is not None and p else p
        if allowed.ndim != 2 or allowed.shape[0] != allowed.shape[1] or allowed.shape[0] < n:
            raise ScenarioError(
                f"allowed must be a square boolean mask over at least {n} agents, "
                f"got shape {allowed.shape}"
            )
    return owner, allowed


def close_pairs(
    points: np.ndarray,
    R: float,
    *,
    owner: np.ndarray | None = None,
    allowed: np.ndarray | None = None,
    method: str = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """All pairs of points closer than R, as index arrays.

    Args:
        points: positions [m], shape (P, m).
        R: sensing radius [m]; a pair is kept when :math:`\\|p_I - p_J\\| < R`.
        owner: agent index of every point, shape (P,); pairs of one owner are
            dropped. ``None``: every point is its own agent (owner = arange(P)).
        allowed: boolean (N, N) mask over owners; pairs whose owners are not
            allowed are dropped (e.g. ``graph.pair_mask()`` for neighbours only).
        method: ``"brute"`` (vectorised over all P(P-1)/2 pairs), ``"kdtree"``
            (``scipy.spatial.cKDTree.query_pairs``, O(P log P)) or ``"auto"``
            (k-d tree from :data:`KDTREE_MIN_POINTS` points on).

    Returns:
        (I, J), integer arrays of equal length with I < J, sorted by (I, J)
        for ``"brute"``; unordered for ``"kdtree"``.
    """
    i, j, _, _ = _close(_points(points), float(R), owner, allowed, method)
    return i, j


def _close(pts, R, owner, allowed, method):
    """Pairs within R with their differences p_I - p_J (K, m) and squared distances (K,)."""
    p = pts.shape[0]
    if not (R > 0.0):
        raise ScenarioError(f"sensing radius R must be positive [m], got {R}")
    if method == "auto":
        method = "kdtree" if p >= KDTREE_MIN_POINTS else "brute"
    owner, allowed = _owner_and_mask(p, owner, allowed)
    if method == "brute":
        i, j = _triu(p)
    elif method == "kdtree":
        # query slightly beyond R, then apply the same strict test as brute force
        found = _tree(pts).query_pairs(R * (1.0 + 1e-9), output_type="ndarray")
        i, j = found[:, 0].astype(np.intp), found[:, 1].astype(np.intp)
    else:
        raise ScenarioError(f"unknown pair search method {method!r}; valid: {', '.join(METHODS)}")
    diff = pts[i] - pts[j]
    d2 = (diff * diff).sum(axis=1)
    close = d2 < R * R
    keep = _keep(i, j, owner, allowed)
    if keep is not None:
        close &= keep
    return i[close], j[close], diff[close], d2[close]


def _scatter(p: int, i: np.ndarray, j: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Rows F (p, m) with F[i] += f and F[j] -= f for every pair."""
    if len(i) <= 16:  # ufunc.at has the lowest overhead for a few pairs
        out = np.zeros((p, f.shape[1]))
        np.add.at(out, i, f)
        np.subtract.at(out, j, f)
        return out
    cols = [np.bincount(i, f[:, k], p) - np.bincount(j, f[:, k], p) for k in range(f.shape[1])]
    return np.stack(cols, axis=1)


def avoidance_forces(
    points: np.ndarray,
    R: float,
    r: float,
    *,
    owner: np.ndarray | None = None,
    allowed: np.ndarray | None = None,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Sum of avoidance gradients on every point.

    .. math::  F_p = \\sum_{q \\text{ paired with } p} \\frac{\\partial V_{pq}}{\\partial x_p}

    These are gradients: the control law (14) *subtracts* them. For a pair,
    :math:`F` contributions are opposite (:math:`\\partial V_{pq}/\\partial x_q
    = -\\partial V_{pq}/\\partial x_p`).

    Args:
        points: positions [m], shape (P, m).
        R: sensing radius [m].
        r: avoidance radius [m].
        owner: see :func:`close_pairs`.
        allowed: see :func:`close_pairs`.
        pairs: precomputed (I, J) index arrays (any superset of the pairs within
            R); ``None`` calls :func:`close_pairs` with ``owner`` and ``allowed``.

    Returns:
        Gradients [1/m], shape (P, m); a pair within r gets the clamped, repulsive coefficient
        (:func:`pair_gradient_coefficient`).
    """
    R, r = _check_radii(R, r)
    pts = _points(points)
    if pairs is None:
        i, j, diff, d2 = _close(pts, R, owner, allowed, "auto")
    else:
        i, j = (np.asarray(k, dtype=np.intp) for k in pairs)
        diff = pts[i] - pts[j]
        d2 = (diff * diff).sum(axis=1)
    if len(i) == 0:
        return np.zeros(pts.shape)
    from .avoidance_kernel import coefficients

    c = coefficients(d2, R * R, r * r)
    return _scatter(pts.shape[0], i, j, c[:, None] * diff)


def avoidance_potential(
    points: np.ndarray,
    R: float,
    r: float,
    *,
    owner: np.ndarray | None = None,
    allowed: np.ndarray | None = None,
) -> float:
    """Total avoidance potential :math:`\\sum_{i<j} V_{ij}` (= the last term of (18)).

    Returns:
        The sum over unordered pairs of :func:`pair_value` (``inf`` if a pair is
        within r).
    """
    R, r = _check_radii(R, r)
    pts = _points(points)
    _, _, _, d2 = _close(pts, R, owner, allowed, "auto")
    return float(pair_value(d2, R, r).sum())


def min_pair_distance(
    points: np.ndarray, *, owner: np.ndarray | None = None
) -> tuple[float, int, int]:
    """Smallest distance between two points of different owners.

    Args:
        points: positions [m], shape (P, m).
        owner: agent index per point, shape (P,); ``None``: all points differ.

    Returns:
        (distance [m], p, q) with p < q the two points; ``(inf, -1, -1)`` when
        no two points have different owners.
    """
    pts = _points(points)
    p = pts.shape[0]
    owner, _ = _owner_and_mask(p, owner, None)
    own = np.arange(p) if owner is None else owner
    if p < 2:
        return math.inf, -1, -1
    if p < KDTREE_MIN_POINTS:
        i, j = _triu(p)
        diff = pts[i] - pts[j]
        d2 = np.einsum("ij,ij->i", diff, diff)
        d2[own[i] == own[j]] = np.inf
        k = int(np.argmin(d2))
        if not np.isfinite(d2[k]):
            return math.inf, -1, -1
        return math.sqrt(d2[k]), int(i[k]), int(j[k])
    # the nearest foreign point is among the (largest group + 1) nearest points
    k = min(p, int(np.bincount(own - own.min()).max()) + 1)
    dist, idx = _tree(pts).query(pts, k=k)
    dist = np.where(own[idx] == own[:, None], np.inf, dist)
    a, b = np.unravel_index(int(np.argmin(dist)), dist.shape)
    if not np.isfinite(dist[a, b]):
        return math.inf, -1, -1
    u, v = sorted((int(a), int(idx[a, b])))
    return float(dist[a, b]), u, v


_vecdot = getattr(np, "vecdot", None)  # numpy >= 2.0: a gufunc, faster than einsum on small arrays


def _sqnorm(x: np.ndarray) -> np.ndarray:
    """Squared norms of the rows of x (K, m)."""
    return _vecdot(x, x) if _vecdot is not None else np.einsum("ij,ij->i", x, x)


class PairSearch:
    r"""Close pairs among P points of fixed owners, found again and again (a simulator's query).

    Below :data:`KDTREE_MIN_POINTS` points every candidate pair (different,
    allowed owners) is kept and handled through its signed incidence matrix
    :math:`D` (one +1 and one -1 per row), so that differences and sums are two
    matrix products: ``diff = D @ points`` and ``forces = Dᵀ @ f``. From that
    size on it keeps a *Verlet list*: the pairs within :math:`R + s` (s the
    skin) found by a k-d tree, reused until some point has moved more than
    s/2 since, which then still contains every pair within R. The cost per
    query is then O(P) plus an O(P log P) rebuild now and then.

    Args:
        owner: agent index of every point, shape (P,).
        R: sensing radius [m].
        allowed: optional (N, N) boolean mask over owners.
        method: ``"auto"``, ``"brute"`` or ``"kdtree"`` (the Verlet list).
        skin: s [m] of the Verlet list (default 0.1 R).

    Attributes:
        candidates: number of pairs in the current list.
        rebuilds: number of k-d tree searches so far.
    """

    def __init__(
        self,
        owner: np.ndarray,
        R: float,
        *,
        allowed: np.ndarray | None = None,
        method: str = "auto",
        skin: float | None = None,
    ):
        owner = np.asarray(owner)
        p = owner.shape[0] if owner.ndim == 1 else -1
        owner, allowed = _owner_and_mask(p, owner, allowed)
        self.R = float(R)
        if not (self.R > 0.0):
            raise ScenarioError(f"sensing radius R must be positive [m], got {R}")
        if method not in METHODS:
            raise ScenarioError(f"unknown pair search method {method!r}; valid: {', '.join(METHODS)}")
        if method == "auto":
            method = "kdtree" if p >= KDTREE_MIN_POINTS else "brute"
        self.method, self.P = method, p
        self._owner, self._allowed = owner, allowed
        self.skin = 0.1 * self.R if skin is None else float(skin)
        self.rebuilds = 0
        self._ref: np.ndarray | None = None
        self.incidence: np.ndarray | None = None  # D (K, P), brute force only
        if method == "brute":
            self._set_pairs(*_triu(p))
            D = np.zeros((len(self._I), p))
            rows = np.arange(len(self._I))
            D[rows, self._I], D[rows, self._J] = 1.0, -1.0
            self.incidence, self._Dt = D, np.ascontiguousarray(D.T)

    def _set_pairs(self, i: np.ndarray, j: np.ndarray) -> None:
        keep = _keep(i, j, self._owner, self._allowed)
        if keep is not None:
            i, j = i[keep], j[keep]
        # C-contiguous int64, always: the law's compiled call is typed once for these (bound_call.entry)
        self._I, self._J = np.ascontiguousarray(i, dtype=np.int64), np.ascontiguousarray(j, dtype=np.int64)
        self.candidates = len(i)

    def _rebuild(self, pts: np.ndarray) -> None:
        found = _tree(pts).query_pairs(self.R + self.skin, output_type="ndarray")
        self._set_pairs(found[:, 0].astype(np.intp), found[:, 1].astype(np.intp))
        self._ref = pts.copy()
        self.rebuilds += 1

    def pairs(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The candidate pairs ``(I, J)`` (K,) each for ``points`` (P, m): every pair within R, maybe more.

        Brute force: every allowed pair, always the same arrays. Verlet list:
        rebuilt first when some point has moved more than half the skin.
        """
        if self.method != "brute":
            ref = self._ref
            if ref is None or ref.shape != points.shape:
                self._rebuild(points)
            else:
                moved = points - ref
                half = 0.5 * self.skin
                if float(np.maximum.reduce(_sqnorm(moved))) > half * half:
                    self._rebuild(points)
        return self._I, self._J

    def find(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Differences ``p_I - p_J`` (K, m) and squared distances (K,) of the candidate pairs.

        The candidates include every pair within R and possibly some beyond it
        (the caller tests ``d2 < R**2``); :meth:`scatter` refers to them.
        """
        if self.method == "brute":
            diff = self.incidence @ points
        else:
            i, j = self.pairs(points)
            diff = points[i] - points[j]
        return diff, _sqnorm(diff)

    def scatter(self, f: np.ndarray) -> np.ndarray:
        """Rows F (P, m) with ``F[I] += f`` and ``F[J] -= f`` over the candidate pairs."""
        if self.method == "brute":
            return self._Dt @ f
        return _scatter(self.P, self._I, self._J, f)
