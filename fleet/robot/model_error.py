r"""Model error: the plant's robot built from the controller's nominal one and a scenario's ``[agents.plant]``.

The controller keeps the nominal :class:`~fleet.robot.robot.Robot`; the plant gets a
robot whose inertias differ, in any combination of:

- another URDF (``robot``) with the same movable joints, in the same order;
- link masses scaled (``mass_scale``: one factor for every link, or a table
  link → factor). A link's spatial inertia is scaled as a whole (mass and
  rotational inertia by the same factor, centre of mass kept), which is what a
  denser or lighter material does;
- a payload rigidly attached at a frame (``payload``): mass m [kg], centre of
  mass c [m] in the frame's axes, rotational inertia I_c [kg m²] about c in the
  frame's axes; it is added to the spatial inertia of the frame's parent joint,

  .. math::  \mathcal I_{\text{joint}} \leftarrow \mathcal I_{\text{joint}}
             + {}^{\text{joint}}X_{\text{frame}}\,\mathcal I(m, c, I_c);

- another armature (``armature``, reflected rotor inertia on the diagonal of M);
- joint friction (``friction``: viscous and Coulomb, :class:`fleet.plant.plant.Friction`).

All of it acts on the plant only; the observers then estimate the lumped
disturbance d + (model error) (:mod:`fleet.plant.plant`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import RobotError
from ..plant.plant import Friction
from .locking import frame_index
from .robot import Robot, armature_vector

#: Ranges of a payload (``add_payload``): far beyond any arm's, small enough that M(q), g(q) and their
#: products with the state stay finite in double precision (1e308 kg made them inf and the run NaN).
MAX_PAYLOAD_MASS = 1e9  # [kg]
MAX_PAYLOAD_COM = 1e3  # [m]
MAX_PAYLOAD_INERTIA = 1e9  # [kg m^2]
MAX_FRICTION = 1e9  # [N·m·s/rad], [N·m]: friction coefficients (1e308 made the first step non-finite)
MIN_MASS_SCALE, MAX_MASS_SCALE = 1e-9, 1e9  # factor of ``mass_scale`` (a link 10⁹ times heavier is another robot)


def _vector(value, n: int, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise RobotError(f"{what} must be one number or {n} numbers (one per joint), got {np.asarray(value).tolist()}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or np.any(arr > MAX_FRICTION):
        raise RobotError(f"{what} must be finite, >= 0 and <= {MAX_FRICTION:g}, got {arr.tolist()}")
    return arr


def _joint_types(robot: Robot) -> list[str]:
    """The Pinocchio joint type of each movable joint (``JointModelRZ``, ``JointModelPX``, ...), in order."""
    model = robot.model
    return [model.joints[j].shortname() for j in range(1, model.njoints)]


def _check_same_joints(nominal: Robot, plant: Robot) -> None:
    if plant.joint_names != nominal.joint_names or plant.nq != nominal.nq or plant.nv != nominal.nv:
        raise RobotError(
            f"the plant robot '{plant.name}' must have the nominal robot's movable joints in the same order: "
            f"nominal {list(nominal.joint_names)} (nq={nominal.nq}, nv={nominal.nv}), "
            f"plant {list(plant.joint_names)} (nq={plant.nq}, nv={plant.nv})"
        )
    kinds_n, kinds_p = _joint_types(nominal), _joint_types(plant)
    differ = [f"'{name}' ({a} vs {b})" for name, a, b in zip(nominal.joint_names, kinds_n, kinds_p, strict=False)
              if a != b]
    if differ:
        raise RobotError(
            f"the plant robot '{plant.name}' must have the nominal robot's joint types: joints of another type "
            f"(nominal vs plant): {', '.join(differ)}; a joint of the same name but another type (prismatic for "
            "revolute, another axis) is another robot"
        )


def scale_masses(model: pin.Model, scale, robot_name: str) -> None:
    """Scale the spatial inertia of links in place: one factor for all, or {link name: factor}."""
    bodies = {model.frames[k].name: model.frames[k].parentJoint for k in range(len(model.frames))
              if model.frames[k].type == pin.FrameType.BODY}
    if isinstance(scale, dict):
        items = list(scale.items())
    else:
        items = [(name, scale) for name in bodies]
    for name, factor in items:
        if name not in bodies:
            raise RobotError(f"robot '{robot_name}' has no link '{name}' to scale; links: {', '.join(bodies)}")
        if not (np.isfinite(factor) and MIN_MASS_SCALE <= factor <= MAX_MASS_SCALE):
            which = f"of link '{name}'" if isinstance(scale, dict) else "(every link)"
            raise RobotError(f"mass_scale {which} must be a number in [{MIN_MASS_SCALE:g}, "
                             f"{MAX_MASS_SCALE:g}], got {factor!r}")
    done: set[int] = set()
    for name, factor in items:
        j = bodies[name]
        if j in done or j == 0:  # links fused into one joint body are scaled once; the world is fixed
            continue
        done.add(j)
        model.inertias[j] = pin.Inertia(float(factor) * model.inertias[j].mass, model.inertias[j].lever,
                                        float(factor) * model.inertias[j].inertia)


def add_payload(model: pin.Model, frame: str, mass: float, com, inertia, robot_name: str) -> None:
    """Attach a rigid payload at ``frame`` (module docstring) to the model, in place."""
    if not model.existFrame(frame):
        names = ", ".join(f.name for f in model.frames)
        raise RobotError(f"robot '{robot_name}' has no frame '{frame}' to carry the payload; frames: {names}")
    c = np.asarray(com, dtype=float)
    Ic = np.asarray(inertia, dtype=float)
    if Ic.shape == (3,):
        Ic = np.diag(Ic)
    if c.shape != (3,) or Ic.shape != (3, 3):
        raise RobotError("payload com must be 3 numbers and inertia 3 numbers (diagonal) or a 3x3 matrix")
    if not (mass > 0 and np.all(np.isfinite(c)) and np.all(np.isfinite(Ic))):
        raise RobotError(f"payload mass must be > 0 and com, inertia finite, got mass {mass!r}")
    if not (mass <= MAX_PAYLOAD_MASS and np.max(np.abs(c)) <= MAX_PAYLOAD_COM
            and np.max(np.abs(Ic)) <= MAX_PAYLOAD_INERTIA):
        raise RobotError(
            f"payload mass {mass!r} kg, com {c.tolist()} m, inertia {Ic.tolist()} kg m^2 out of range: valid are "
            f"0 < mass <= {MAX_PAYLOAD_MASS:g} kg, |com| <= {MAX_PAYLOAD_COM:g} m, |inertia| <= "
            f"{MAX_PAYLOAD_INERTIA:g} kg m^2 (the dynamics overflow long before)"
        )
    if not np.allclose(Ic, Ic.T) or np.linalg.eigvalsh(0.5 * (Ic + Ic.T))[0] < 0:
        raise RobotError(f"payload inertia must be symmetric positive semi-definite, got {Ic.tolist()}")
    f = model.frames[frame_index(model, frame)]
    j = f.parentJoint
    if j == 0:
        raise RobotError(f"frame '{frame}' of robot '{robot_name}' is fixed to the base: a payload there does nothing")
    model.inertias[j] = model.inertias[j] + f.placement.act(pin.Inertia(float(mass), c, Ic))


def plant_robot(nominal: Robot, cfg, armature=None) -> tuple[Robot, Friction | None]:
    """The plant's robot and friction for an agent whose nominal robot is ``nominal``.

    Args:
        nominal: the controller's robot (base, locked joints and armature as in the scenario).
        cfg: the agent's ``plant`` table (:class:`fleet.io.schema.PlantCfg`), or None.
        armature: the nominal armature setting (used unless the plant gives its own).

    Returns:
        ``(robot, friction)``: ``nominal`` itself and None when ``cfg`` is None.

    Raises:
        RobotError: joints that differ from the nominal robot's, unknown frames or links, bad values.
    """
    if cfg is None:
        return nominal, None
    if cfg.robot is not None:  # another URDF: loaded like the nominal one (base, locked joints, armature)
        arm = cfg.armature if cfg.armature is not None else armature
        base = Robot.load(cfg.robot, base=nominal.base, locked_joints=nominal.locked_joints, armature=arm)
        _check_same_joints(nominal, base)
        model, source = base.model.copy(), base.source
    else:
        model, source = nominal.model.copy(), nominal.source
        if cfg.armature is not None:
            model.armature = armature_vector(cfg.armature, model, nominal.name)
    if cfg.mass_scale is not None:
        scale_masses(model, cfg.mass_scale, nominal.name)
    if cfg.payload is not None:
        p = cfg.payload
        add_payload(model, p.frame, p.mass, p.com, p.inertia, nominal.name)
    robot = Robot(model, source, nominal.base, nominal.locked_joints)
    friction = None
    if cfg.friction is not None:
        fr = cfg.friction
        friction = Friction(_vector(fr.viscous, robot.nv, "friction.viscous"),
                            _vector(fr.coulomb, robot.nv, "friction.coulomb"), float(fr.smoothing))
    return robot, friction
