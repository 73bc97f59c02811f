r"""Refusing robots whose inertias are not physically valid.

Two checks, both naming the link at fault:

1. Every ``<inertial>`` of the URDF, read from the XML before Pinocchio sees it
   (urdfdom silently drops an inertial it cannot parse, so ``mass="nan"``
   would become a massless link). Refused: an ``<origin xyz rpy>`` that is not
   3 finite numbers, a mass m [kg] or an entry of

   .. math::  I = \begin{bmatrix} i_{xx} & i_{xy} & i_{xz} \\ i_{xy} & i_{yy} & i_{yz} \\
              i_{xz} & i_{yz} & i_{zz} \end{bmatrix} \quad [\mathrm{kg\,m^2}]

   that is not a finite number, m < 0, or a negative moment about an axis
   (:math:`i_{xx}, i_{yy}, i_{zz} < 0`; e.g. :math:`i_{xx} = \int \rho\,(y^2 + z^2)\,dV \ge 0`).
   Warned about, once per link (published descriptions such as TIAGo's,
   Allegro's and Alex's have these, and they simulate as long as M(q) is
   positive definite): I not positive semi-definite, principal moments
   :math:`\lambda_1 \le \lambda_2 \le \lambda_3` breaking the triangle inequality
   :math:`\lambda_1 + \lambda_2 \ge \lambda_3`, or m = 0 with I != 0 (no mass
   distribution has any of these). Tolerance: :data:`REL_TOL` of the largest moment.

2. The joint-space inertia M(q), shape (nv, nv), of the model as loaded
   (locked joints removed, armature added) must be positive definite at the
   neutral configuration and :data:`SAMPLES` configurations drawn from a
   generator seeded with :data:`SEED`:
   :math:`\lambda_{\min}(M(q)) > \text{PD\_TOL}\cdot\max(\lambda_{\max}(M(q)), 1)`.
   A joint that moves no mass (all-zero masses after it) makes M singular; the
   message names the joint with the largest share of the offending eigenvector
   and the link it moves.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from ..errors import RobotError

REL_TOL = 1e-6  # relative tolerance of the inertia-tensor checks (URDFs round to ~6 digits)
PD_TOL = 1e-12  # M(q) counts as singular when lambda_min <= PD_TOL * max(lambda_max, 1)
SAMPLES = 16  # random configurations at which M(q) is checked, besides the neutral one
SEED = 0  # seed of those configurations: the same robot is always checked at the same q

_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _number(text: str | None, what: str, where: str) -> float:
    try:
        value = float(text) if text is not None else math.nan
    except ValueError:
        raise RobotError(f"{where}: {what} = {text!r} is not a number") from None
    if not math.isfinite(value):
        raise RobotError(f"{where}: {what} = {text!r} must be a finite number")
    return value


def _vector3(text: str, what: str, where: str) -> None:
    parts = text.split()
    if len(parts) != 3:
        raise RobotError(f"{where}: {what} = {text!r} must be 3 numbers")
    for p in parts:
        _number(p, what, where)


def check_urdf_inertials(root: ET.Element, path: str) -> list[tuple[str, str]]:
    """Check every link's ``<inertial>`` in a parsed URDF (see the module docstring).

    Args:
        root: the ``<robot>`` element.
        path: the URDF file, for messages.

    Returns:
        (link name, problem) for every link whose inertia no mass distribution
        has (such a robot is loaded anyway; see the module docstring).

    Raises:
        RobotError: naming the file, the link, the bad value and what is valid.
    """
    warnings: list[tuple[str, str]] = []
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        where = f"URDF file '{path}': link '{link.get('name')}'"
        origin = inertial.find("origin")
        if origin is not None:
            for key in ("xyz", "rpy"):
                _vector3(origin.get(key, "0 0 0"), f"<inertial><origin {key}>", where)
        mass_el = inertial.find("mass")
        mass = 0.0
        if mass_el is not None:
            mass = _number(mass_el.get("value"), "<mass value>", where)
            if mass < 0:
                raise RobotError(f"{where}: <mass value> = {mass:g} kg is negative; a mass must be >= 0 kg")
        inertia_el = inertial.find("inertia")
        if inertia_el is None:
            continue
        i = {k: _number(inertia_el.get(k, "0"), f"<inertia {k}>", where) for k in _INERTIA_KEYS}
        for k in ("ixx", "iyy", "izz"):
            if i[k] < 0:
                raise RobotError(
                    f"{where}: <inertia {k}> = {i[k]:g} kg m^2 is negative; a moment of inertia about an axis is >= 0"
                )
        problem = inertia_tensor_problem(mass, i)
        if problem:
            warnings.append((str(link.get("name")), problem))
    return warnings


def inertia_tensor_problem(mass: float, i: dict[str, float]) -> str | None:
    """Why no mass distribution has this inertia (``None`` when one may).

    Args:
        mass: [kg], finite, >= 0.
        i: the six URDF entries ``ixx, ixy, ixz, iyy, iyz, izz`` [kg m^2], finite.

    Returns:
        ``None``, or a description: not positive semi-definite, the triangle
        inequality broken, or a massless link with a non-zero inertia.
    """
    tensor = np.array(
        [[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]]
    )
    lam = np.linalg.eigvalsh(tensor)  # ascending
    tol = REL_TOL * float(np.abs(lam).max())
    shown = ", ".join(f"{k}={i[k]:g}" for k in _INERTIA_KEYS)
    moments = f"principal moments {lam[0]:.4g}, {lam[1]:.4g}, {lam[2]:.4g} kg m^2"
    if lam[0] < -tol:
        return f"<inertia {shown}> is not positive semi-definite ({moments})"
    if lam[0] + lam[1] < lam[2] - tol:
        return f"<inertia {shown}> breaks the triangle inequality λ1 + λ2 >= λ3 ({moments})"
    if mass == 0 and lam[2] > 0:
        return f"mass 0 kg with a non-zero <inertia {shown}>"
    return None


def check_mass_matrix(model: pin.Model, name: str, path: str) -> None:
    """Refuse a model whose M(q) is not positive definite at the sampled configurations.

    Args:
        model: the Pinocchio model as it will be simulated (locked joints, armature).
        name: the robot's name, ``path`` its URDF file, for messages.

    Raises:
        RobotError: naming the configuration, the smallest eigenvalue, and the
            joint and link with no inertia.
    """
    data = model.createData()
    rng = np.random.default_rng(SEED)
    lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    bad = ~np.isfinite(lo) | ~np.isfinite(hi) | (hi - lo <= 0) | (hi - lo > 1e6)
    lo, hi = np.where(bad, -np.pi, lo), np.where(bad, np.pi, hi)
    configs = [pin.neutral(model)] + [pin.normalize(model, rng.uniform(lo, hi)) for _ in range(SAMPLES)]
    for q in configs:
        M = np.array(pin.crba(model, data, q))
        M = np.triu(M) + np.triu(M, 1).T  # symmetric whether crba fills one triangle or both
        if not np.all(np.isfinite(M)):
            raise RobotError(f"robot '{name}' ({path}): M(q) is not finite at q = {_fmt(q)}")
        lam, vec = np.linalg.eigh(M)
        if lam[0] > PD_TOL * max(float(lam[-1]), 1.0):
            continue
        joint, link = _culprit(model, vec[:, 0])
        raise RobotError(
            f"robot '{name}' ({path}): the joint-space inertia M(q) is not positive definite at "
            f"q = {_fmt(q)} (smallest eigenvalue {lam[0]:.3g}); joint '{joint}' moves no inertia: "
            f"give link '{link}' (or a link after it) a positive <mass> and <inertia>, or lock the joint"
        )


def _culprit(model: pin.Model, v: np.ndarray) -> tuple[str, str]:
    """The joint with the largest entry of the null direction ``v`` (nv,) and the link it moves."""
    k = int(np.argmax(np.abs(v)))
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.idx_v <= k < jm.idx_v + jm.nv:
            bodies = [f.name for f in model.frames if f.parentJoint == j and f.type == pin.FrameType.BODY]
            return model.names[j], (bodies[0] if bodies else model.names[j])
    return "?", "?"  # pragma: no cover - every velocity index belongs to a joint


def _fmt(q: np.ndarray) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in np.asarray(q)) + "]"


def inertial_warning(path: str, problems: list[tuple[str, str]]) -> str:
    """One line for every link :func:`check_urdf_inertials` warned about."""
    (link, first), rest = problems[0], problems[1:]
    also = f" (also links {', '.join(repr(n) for n, _ in rest)})" if rest else ""
    return f"URDF file '{path}': link '{link}': {first}{also}; no mass distribution has such an inertia"
