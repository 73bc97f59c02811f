r"""The plant integrated by MuJoCo: the fleet's robots compiled from their URDFs, one model per agent.

``simulation.engine = "mujoco"`` (optional extra ``fleet[mujoco]``). The same robots as the
Pinocchio plant (:mod:`fleet.plant.plant`), integrated by another engine the controller did not
model. Each agent's URDF is compiled by MuJoCo after

- dropping every ``<visual>`` and ``<collision>`` (no contacts: the fleet's avoidance is the
  controller's business) and adding
  ``<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false"/></mujoco>``
  (keep every link and its inertia as written: M(q) and C q̇ + g then equal Pinocchio's to ~1e-15);
- turning the agent's ``locked_joints`` into fixed joints (at 0, Pinocchio's neutral value);
- disabling constraints (joint limits, friction loss: Pinocchio enforces neither) and zeroing the
  URDF ``<dynamics>`` damping (Pinocchio ignores it too);
- setting the armature ``dof_armature`` to the plant robot's (its own or the scenario's) and the
  gravity to g expressed in the base's axes, ``R_baseᵀ g_world`` (the base position does not enter
  the dynamics of a fixed-base arm);
- giving every moving body the spatial inertia of its joint in the plant robot's Pinocchio model
  (:func:`_copy_inertias`), so that a payload or scaled link masses (``[agents.plant]``) are MuJoCo's too;
- viscous friction F_v (``agents[i].plant.friction.viscous``) as MuJoCo's joint damping
  ``dof_damping``, which it integrates itself.

The disturbances d_i(t) act as generalised forces, ``qfrc_applied = τ + d(t)``, held over each
MuJoCo step (evaluated at its start). Not expressible here and refused by ``fleet check``
(:func:`unsupported_keys`): Coulomb friction (MuJoCo's ``frictionloss`` is a constraint, not
F_c tanh(q̇/v_s)). Another URDF as the plant (``plant.robot``) is compiled as given. Every compiled
model's M(q) is checked against the plant robot's at a random configuration (:data:`MASS_TOLERANCE`).

MuJoCo integrates its own dynamics, so the controller is always sampled: at every control tick
(``simulation.control_rate``, or every MuJoCo step when it is 0) the loop measures ``qpos``/``qvel``,
the controller returns τ, and MuJoCo steps with τ held (zero-order hold). ``integrator = "rk4"``
is MuJoCo's RK4, ``"semi_implicit_euler"`` its semi-implicit Euler, both at ``simulation.dt``.

MuJoCo reports problems through ``mju_warning``, whose default handler writes ``MUJOCO_LOG.TXT``
into the working directory. Every MuJoCo call here runs inside :func:`mujoco_warnings`, which
installs a handler for its duration (printing ``mujoco: warning: ...`` on stderr, keeping the
messages in :attr:`MuJoCoPlant.warnings`, passing them on to an enclosing handler) and restores
the previous one, so a run leaves no file behind and changes no global state; a diverging step
(MuJoCo's "bad QACC", after which it resets the state) raises :class:`~fleet.errors.SimulationError`.
"""

from __future__ import annotations

import contextlib
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..errors import FleetError, SimulationError
from ..robot.robot import GRAVITY_WORLD, Robot
from .disturbance_bank import DisturbanceBank
from .spec import PlantSpec

if TYPE_CHECKING:
    from ..controller.layout import Layout

COMPILER = {"discardvisual": "true", "fusestatic": "false", "balanceinertia": "false"}
INTEGRATORS = {"rk4": "mjINT_RK4", "semi_implicit_euler": "mjINT_EULER"}
#: Largest relative gap between MuJoCo's and Pinocchio's M(q) accepted when a model is compiled.
MASS_TOLERANCE = 1e-8


def import_mujoco():
    """``mujoco``, or a FleetError saying how to install it (exit code 2)."""
    try:
        import mujoco
    except ImportError as exc:
        raise FleetError("simulation.engine = 'mujoco' needs the optional extra: pip install 'fleet[mujoco]' "
                         f"(importing mujoco failed: {exc}); or use engine = 'pinocchio'") from None
    return mujoco


@contextlib.contextmanager
def mujoco_warnings(seen: list[str] | None = None) -> Iterator[list[str]]:
    """MuJoCo's warnings while the block runs: appended to ``seen`` (a new list by default, yielded),
    passed on to the handler that was set before, or printed on stderr when there was none; never
    written to MUJOCO_LOG.TXT. The previous handler is restored at the end."""
    mujoco = import_mujoco()
    out: list[str] = [] if seen is None else seen
    previous = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        out.append(message)
        if previous is not None:
            previous(message)
        else:
            print(f"mujoco: warning: {message}", file=sys.stderr)

    mujoco.set_mju_user_warning(handler)
    try:
        yield out
    finally:
        mujoco.set_mju_user_warning(previous)


def unsupported_keys(plant_cfg) -> list[tuple[str, str]]:
    """(key under ``agents[i].plant``, why) for the model-error settings MuJoCo cannot take."""
    if plant_cfg is None:
        return []
    out = []
    fr = plant_cfg.friction
    if fr is not None and np.any(np.asarray(fr.coulomb, dtype=float) != 0.0):
        out.append(("friction.coulomb", "MuJoCo's friction loss is a constraint, not the smooth "
                                        "F_c tanh(q̇/v_s) of the Pinocchio plant (viscous friction carries over)"))
    return out


def urdf_for_mujoco(text: str, locked_joints: Sequence[str] = ()) -> str:
    """The URDF text MuJoCo compiles: no visuals or collisions, locked joints fixed, the compiler options."""
    root = ET.fromstring(text)
    for link in root.iter("link"):
        for child in list(link):
            if child.tag in ("visual", "collision"):
                link.remove(child)
    locked = set(locked_joints)
    for joint in root.iter("joint"):
        if joint.get("name") in locked:
            joint.set("type", "fixed")
            for child in list(joint):
                if child.tag in ("limit", "dynamics", "mimic", "safety_controller", "calibration"):
                    joint.remove(child)
    for old in root.findall("mujoco"):
        root.remove(old)
    mj = ET.Element("mujoco")
    ET.SubElement(mj, "compiler", COMPILER)
    root.insert(0, mj)
    return ET.tostring(root, encoding="unicode")


def compile_robot(robot: Robot, dt: float, integrator: str = "rk4", viscous=None):
    """A MuJoCo ``MjModel`` of a fleet robot (its URDF, locked joints, armature, base orientation).

    Args:
        robot: the *plant* robot; its joints must come out of MuJoCo in Pinocchio's order.
        dt: MuJoCo's timestep [s]. integrator: ``"rk4"`` or ``"semi_implicit_euler"``.
        viscous: viscous friction per joint [N m s/rad], (nv,), or None.

    Raises:
        FleetError: the URDF does not compile, the joints differ from Pinocchio's, or M(q) differs.
    """
    mujoco = import_mujoco()
    text = urdf_for_mujoco(robot.source.urdf.read_text(), robot.locked_joints)
    try:
        model = mujoco.MjModel.from_xml_string(text)
    except ValueError as exc:
        raise FleetError(f"MuJoCo cannot compile robot '{robot.name}' ({robot.source.urdf}): {exc}") from None
    names = tuple(model.joint(j).name for j in range(model.njnt))
    if names != robot.joint_names or model.nv != robot.nv:
        raise FleetError(f"MuJoCo's joints of robot '{robot.name}' are {list(names)}, Pinocchio's "
                         f"{list(robot.joint_names)}: the engines disagree on the joint order")
    model.opt.timestep = float(dt)
    model.opt.integrator = getattr(mujoco.mjtIntegrator, INTEGRATORS[integrator])
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    model.opt.gravity[:] = np.asarray(robot.base.rotation).T @ GRAVITY_WORLD
    model.dof_armature[:] = robot.armature
    model.dof_damping[:] = 0.0 if viscous is None else viscous
    model.dof_frictionloss[:] = 0.0
    _copy_inertias(mujoco, model, robot)
    _check_mass(mujoco, model, robot)
    return model


def _copy_inertias(mujoco, model, robot: Robot) -> None:
    r"""Give MuJoCo the plant robot's inertias: each moving body the spatial inertia of its Pinocchio joint.

    Pinocchio's ``model.inertias[j]`` is everything joint j carries (its link, the links fixed to it,
    a payload, scaled masses: :mod:`fleet.robot.model_error`), about the joint frame, which is the
    frame of the MuJoCo body the joint moves. The body gets that mass, centre of mass and principal
    inertia (``body_iquat`` from the eigenvectors); bodies fixed to a moving one are made massless,
    since their inertia is already in it. So M(q) is the plant robot's whatever its model error.
    """
    pm = robot.model
    moving = set()
    for j in range(model.njnt):
        b = int(model.jnt_bodyid[j])
        moving.add(b)
        inertia = pm.inertias[pm.getJointId(model.joint(j).name)]
        w, V = np.linalg.eigh(np.asarray(inertia.inertia))
        if np.linalg.det(V) < 0:
            V[:, 0] *= -1.0
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(V).reshape(-1))
        model.body_mass[b] = inertia.mass
        model.body_ipos[b] = inertia.lever
        model.body_inertia[b] = np.maximum(w, 0.0)
        model.body_iquat[b] = quat
        model.body_sameframe[b] = 0  # the compiler's "inertial frame = body frame" shortcut no longer holds
    for b in range(1, model.nbody):
        p = int(model.body_parentid[b])
        while b not in moving and p != 0 and p not in moving:
            p = int(model.body_parentid[p])
        if b not in moving and p in moving:  # fixed to a moving body: carried in that body's inertia
            model.body_mass[b] = 0.0
            model.body_inertia[b] = 0.0


def _check_mass(mujoco, model, robot: Robot) -> None:
    """Refuse a compiled model whose M(q) differs from the plant robot's at a seeded random configuration."""
    q = robot.random_configuration(np.random.default_rng(0))
    data = mujoco.MjData(model)
    data.qpos[:] = robot.angles_from_q(q)
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    ref = robot.mass_matrix(q)
    gap = float(np.abs(M - ref).max() / max(np.abs(ref).max(), 1e-300))
    if not gap <= MASS_TOLERANCE:
        raise FleetError(f"MuJoCo's mass matrix of robot '{robot.name}' differs from Pinocchio's by {gap:.3g} "
                         "(relative): the URDF holds something one engine reads and the other does not")


class MuJoCoPlant:
    """The fleet's plant integrated by MuJoCo (see the module docstring).

    Args:
        spec: the plant (:class:`~fleet.plant.spec.PlantSpec`): each agent's true robot (at its base),
            d_i(t) (nv_i,) and friction (:class:`~fleet.plant.plant.Friction`, viscous only) or None.
        layout: the fleet's :class:`~fleet.controller.layout.Layout` (as :class:`~fleet.plant.plant.Plant`).
        dt: MuJoCo's timestep [s]; integrator: ``"rk4"`` or ``"semi_implicit_euler"``.

    State, in Pinocchio's coordinates: :meth:`state` (per agent q (nq_i,), q̇ (nv_i,)), :meth:`reset`.
    One :meth:`step` advances every agent by dt with τ + d(t) held.
    """

    def __init__(self, spec: PlantSpec, layout: Layout, dt: float, integrator: str = "rk4"):
        self.mujoco = mujoco = import_mujoco()
        self.spec, self.layout = spec, layout
        self.robots = tuple(spec.robots)
        friction = spec.friction
        self.dt = float(dt)
        self.bank = DisturbanceBank(list(spec.disturbances))
        self._ends = [sl.stop for sl in layout.v_slices][:-1]
        visc = [None if f is None else np.asarray(f.viscous, dtype=float) for f in friction]
        for i, f in enumerate(friction):
            if f is not None and np.any(np.asarray(f.coulomb) != 0.0):
                raise FleetError(f"agent {i}: MuJoCo's plant takes viscous friction only (plant.friction.coulomb)")
        #: MuJoCo's warnings of this plant's calls (also on stderr, :func:`mujoco_warnings`)
        self.warnings: list[str] = []
        with mujoco_warnings(self.warnings):
            self.models = [compile_robot(rb, dt, integrator, v) for rb, v in zip(self.robots, visc, strict=True)]
            self.datas = [mujoco.MjData(m) for m in self.models]
        self.D = [np.zeros(rb.nv) for rb in self.robots]
        self.tau = [np.zeros(rb.nv) for rb in self.robots]
        self._bad = int(mujoco.mjtWarning.mjWARN_BADQACC)

    def reset(self, qs: Sequence[np.ndarray], vs: Sequence[np.ndarray]) -> None:
        """Set every agent's state from Pinocchio's q (nq_i,) and q̇ (nv_i,)."""
        with mujoco_warnings(self.warnings):
            for rb, m, d, q, v in zip(self.robots, self.models, self.datas, qs, vs, strict=True):
                self.mujoco.mj_resetData(m, d)
                d.qpos[:] = rb.angles_from_q(q)
                d.qvel[:] = v
                self.mujoco.mj_forward(m, d)

    def state(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """(q per agent in Pinocchio's coordinates, q̇ per agent): fresh arrays."""
        qs = [rb.q_from_angles(d.qpos) for rb, d in zip(self.robots, self.datas, strict=True)]
        return qs, [d.qvel.copy() for d in self.datas]

    def disturbance(self, t: float) -> list[np.ndarray]:
        """d_i(t) per agent (nv_i,) into :attr:`D`."""
        self.D = np.split(np.asarray(self.bank(t), dtype=float).reshape(-1), self._ends)
        return self.D

    def acceleration(self, t: float, taus: Sequence[np.ndarray]) -> list[np.ndarray]:
        """q̈ per agent at the current state under τ + d(t) (MuJoCo's forward dynamics, no step)."""
        out = []
        with mujoco_warnings(self.warnings):
            for m, d, tau, dist in zip(self.models, self.datas, taus, self.disturbance(t), strict=True):
                d.qfrc_applied[:] = tau + dist
                self.mujoco.mj_forward(m, d)
                out.append(d.qacc.copy())
        return out

    def step(self, t: float, taus: Sequence[np.ndarray]) -> None:
        """Advance every agent from t to t + dt [s] with τ_i + d_i(t) held.

        Raises:
            SimulationError: MuJoCo found a non-finite or huge acceleration (it would reset the state).
        """
        with mujoco_warnings(self.warnings):
            for i, (m, d, tau, dist) in enumerate(zip(self.models, self.datas, taus, self.disturbance(t),
                                                      strict=True)):
                self.tau[i] = np.array(tau, dtype=float)
                d.qfrc_applied[:] = tau + dist
                self.mujoco.mj_step(m, d)
                if d.warning[self._bad].number:
                    raise SimulationError(f"the run diverged at t = {t:.6g} s: MuJoCo found a non-finite or huge "
                                          f"acceleration of agent {i} (try a smaller simulation.dt or smaller "
                                          "gains)", time=t)
