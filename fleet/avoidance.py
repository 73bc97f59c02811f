r"""Avoidance functions (paper eq. (2)), their gradients and the pairs they act on.

For two points at distance :math:`d = \|x_i - x_j\|` [m], a sensing radius R
and an avoidance radius r with :math:`R > r > 0`,

.. math::  V_{ij} = \Big(\min\Big\{0, \frac{d^2 - R^2}{d^2 - r^2}\Big\}\Big)^2 \quad (d > r),
           \qquad
           \frac{\partial V_{ij}}{\partial x_i} = c(d^2)\,(x_i - x_j),\quad
           c = \frac{4 (R^2 - r^2)(d^2 - R^2)}{(d^2 - r^2)^3} \quad (r < d < R),

and :math:`c = 0` for :math:`d \ge R`. :math:`V_{ij} \to +\infty` as
:math:`d \to r^+` (eq. (20)) and :math:`c < 0` inside the sensing ring, so the
control term :math:`-\partial V_{ij}/\partial x_i` pushes i away from j.

A *point* is any tracked position (a point mass, an arm's tool or elbow); each
point has an ``owner`` agent and points of the same owner never avoid each
other. Arrays: ``points`` of shape (P, m), ``owner`` (P,) integer agent
indices, ``allowed`` (N, N) boolean mask over owners.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree

from .errors import ScenarioError

#: ``close_pairs(method="auto")`` switches from brute force to a k-d tree at this
#: many points. Measured on the development machine (2 cores, numpy 2.4, scipy
#: 1.17) with ``timeit`` on uniform clouds of ~1 neighbour within R per point,
#: m = 2 and m = 3 alike: brute 4.7 / 7.8 / 11.5 / 16.5 / 52 us at P = 4 / 16 /
#: 24 / 32 / 64 against k-d tree 10.8 / 11.4 / 12.5 / 13.2 / 18.6 us. The
#: curves cross between 24 and 32 points; brute force is O(P^2) and loses fast.
KDTREE_MIN_POINTS = 28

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
    """Avoidance function :math:`V_{ij}` of eq. (2) from squared distances.

    Args:
        d2: squared distances :math:`d^2` [m^2], any shape.
        R: sensing radius [m].
        r: avoidance radius [m], ``0 < r < R``.

    Returns:
        V of the shape of ``d2`` [dimensionless]: 0 for ``d >= R``,
        ``+inf`` for ``d <= r`` (inside the avoidance region).
    """
    R, r = _check_radii(R, r)
    d2 = np.asarray(d2, dtype=float)
    R2, r2 = R * R, r * r
    with np.errstate(divide="ignore", invalid="ignore"):
        f = (d2 - R2) / (d2 - r2)
    v = np.where(d2 >= R2, 0.0, f * f)
    return np.where(d2 <= r2, np.inf, v)


def _coefficient(d2: np.ndarray, R2: float, r2: float) -> np.ndarray:
    q = d2 - r2
    if q.size and q.min() > 0.0:  # no collided pair: c > 0 beyond R, clip it to 0
        return np.minimum(4.0 * (R2 - r2) * (d2 - R2) / (q * q * q), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = 4.0 * (R2 - r2) * (d2 - R2) / (q * q * q)
    c = np.where(d2 >= R2, 0.0, c)
    return np.where(q <= 0.0, np.nan, c)


def pair_gradient_coefficient(d2: np.ndarray, R: float, r: float) -> np.ndarray:
    """Scalar c with :math:`\\partial V_{ij}/\\partial x_i = c\\,(x_i - x_j)`.

    .. math::  c = \\frac{4 (R^2 - r^2)(d^2 - R^2)}{(d^2 - r^2)^3} \\le 0 \\quad (r < d < R)

    Args:
        d2: squared distances [m^2], any shape.
        R: sensing radius [m].
        r: avoidance radius [m].

    Returns:
        c [1/m^2] of the shape of ``d2``: 0 for ``d >= R``, and NaN for ``d <= r``
        where the gradient does not exist (the pair has collided). NaN, rather
        than an exception, lets a simulator detect the non-finite torque and stop
        with the time and agents named.
    """
    R, r = _check_radii(R, r)
    return _coefficient(np.asarray(d2, dtype=float), R * R, r * r)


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
        found = cKDTree(pts).query_pairs(R * (1.0 + 1e-9), output_type="ndarray")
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
        Gradients [1/m], shape (P, m); rows of points in a pair within r are NaN.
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
    c = _coefficient(d2, R * R, r * r)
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
    dist, idx = cKDTree(pts).query(pts, k=k)
    dist = np.where(own[idx] == own[:, None], np.inf, dist)
    a, b = np.unravel_index(int(np.argmin(dist)), dist.shape)
    if not np.isfinite(dist[a, b]):
        return math.inf, -1, -1
    u, v = sorted((int(a), int(idx[a, b])))
    return float(dist[a, b]), u, v
