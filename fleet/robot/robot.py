r"""Rigid-body dynamics of one robot, computed by Pinocchio.

The equations of motion are

.. math::  M(q)\,\ddot q + C(q,\dot q)\,\dot q + g(q) = \tau + d

with ``q`` of shape (nq,), velocities, torques and disturbances of shape (nv,).
M(q) includes the joints' armature (reflected rotor inertia) on its diagonal.
Every array returned here is a fresh copy: Pinocchio's ``data`` buffers never
leave this module.

Gravity is -9.81 m/s^2 along the *world* z axis. A robot whose base is placed
with rotation ``world_R_base`` sees gravity ``world_R_base^T g_world`` in its
base frame, which is what its Pinocchio model is given.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..arrays import readonly
from ..errors import RobotError
from . import catalog
from .fast_paths import FastPaths
from .inertia_check import check_mass_matrix, check_urdf_inertials, inertial_warning
from .locking import frame_index, reduced_model
from .placement import IDENTITY, Placement
from .urdf_file import check_dof, read_urdf

GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])  # [m/s^2]

#: Frame names tried, in order, when no tracked frame is given.
END_EFFECTOR_CANDIDATES = (
    "ee",
    "tool0",
    "panda_hand_tcp",
    "panda_hand",
    "j2s6s200_end_effector",
    "ee_link",
    "end_effector",
)


def _movable_joint_names(model: pin.Model) -> tuple[str, ...]:
    """Names of the joints with nv > 0, in velocity order."""
    return tuple(model.names[j] for j in range(1, model.njoints) if model.joints[j].nv > 0)


@contextlib.contextmanager
def _stderr_fd_captured() -> Iterator[list[str]]:
    """Collect what C++ code (urdfdom) prints on file descriptor 2.

    The yielded list receives the captured text on exit. If fd 2 cannot be
    duplicated (closed stderr), nothing is captured.
    """
    out: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        yield out
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode(errors="replace"))


def _build_model(src: catalog.RobotSource) -> pin.Model:
    """Parse ``src.urdf`` into a fixed-base Pinocchio model.

    The file is read once, within the limits of :mod:`fleet.robot.urdf_file`, and its
    inertials are checked (:func:`fleet.robot.inertia_check.check_urdf_inertials`)
    before Pinocchio builds the model from the same XML.

    Raises:
        RobotError: unreadable file, invalid XML, no ``<robot>`` root, a URDF
            over the size limits or with invalid inertials, or one that
            urdfdom/Pinocchio reject (their first error lines are quoted).
    """
    path = src.urdf
    root, xml = read_urdf(path)
    problems = check_urdf_inertials(root, str(path))
    if problems:
        _warn_once(inertial_warning(str(path), problems))
    error: RuntimeError | ValueError | None
    with _stderr_fd_captured() as captured:
        try:
            model = pin.buildModelFromXML(xml)
        except (RuntimeError, ValueError) as exc:
            error = exc
        else:
            error = None
    noise = "".join(captured)
    if error is None:
        if noise:  # warnings of a successful parse are not ours to hide
            sys.stderr.write(noise)
        check_dof(model, path)
        return model
    details = [ln.split(":", 1)[1].strip() for ln in noise.splitlines() if ln.startswith("Error:")]
    first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    reason = "; ".join(details[:3]) or first
    raise RobotError(f"URDF file '{path}' could not be parsed: {reason}") from error


_WARNED: set[str] = set()  # warnings already printed by this process


def _warn_once(message: str) -> None:
    """One line on stderr per distinct warning and process (robots load once per agent)."""
    if message not in _WARNED:
        _WARNED.add(message)
        sys.stderr.write(f"fleet: warning: {message}; loaded anyway\n")


def armature_vector(armature, model: pin.Model, name: str) -> np.ndarray:
    """Validate ``armature`` (one number or nv numbers, finite, >= 0) as shape (nv,)."""
    joints = ", ".join(_movable_joint_names(model))
    try:
        a = np.array(armature, dtype=float)
    except (TypeError, ValueError) as exc:
        raise RobotError(f"armature for robot '{name}' must be numbers, got {armature!r}") from exc
    if a.ndim == 0:
        a = np.full(model.nv, float(a))
    if a.shape != (model.nv,):
        raise RobotError(
            f"armature for robot '{name}' must be one number or {model.nv} numbers "
            f"(one per joint: {joints}), got shape {a.shape}"
        )
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise RobotError(
            f"armature for robot '{name}' must be finite and >= 0 [kg m^2 or kg] "
            f"(joints: {joints}), got {a.tolist()!r}"
        )
    return a


_VISUALS: dict[tuple, pin.GeometryModel] = {}  # (URDF, size, mtime, locked joints) -> visual model


def _visual_key(urdf: Path, locked: tuple[str, ...]) -> tuple | None:
    """Cache key of a robot's visual model: the URDF file as it is now (None when it cannot be read)."""
    try:
        st = Path(urdf).stat()
    except OSError:
        return None
    return (str(urdf), st.st_size, st.st_mtime_ns, tuple(locked))


class Robot(FastPaths):
    """One fixed-base robot: a Pinocchio model, its base placement and helpers.

    Build it with :meth:`load`. Shapes: ``q`` (nq,), ``v``/``w``/``tau`` (nv,).
    """

    def __init__(
        self,
        model: pin.Model,
        source: catalog.RobotSource,
        base: Placement = IDENTITY,
        locked_joints: Sequence[str] = (),
    ):
        if not isinstance(base, Placement):
            raise RobotError(f"base must be a fleet.Placement, got {type(base).__name__}")
        self.name = source.name
        self.source = source
        self._base = base
        self.locked_joints = tuple(locked_joints)
        self._model = model
        self._model.gravity = pin.Motion(base.rotation.T @ GRAVITY_WORLD, np.zeros(3))
        self._data = model.createData()
        self._model0 = model.copy()  # zero-gravity copy: rnea(q, 0, a) = M(q) a
        self._model0.gravity = pin.Motion.Zero()
        self._data0 = self._model0.createData()
        self._zero_v = np.zeros(model.nv)
        self._R = np.array(base.rotation)
        self._p = np.array(base.position)
        self._frame_names = tuple(f.name for f in model.frames)
        self._joint_names = _movable_joint_names(model)
        self._visual = None

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(
        cls,
        name_or_path: str | Path,
        *,
        base: Placement | None = None,
        locked_joints: Sequence[str] = (),
        armature: float | Sequence[float] | None = None,
    ) -> Robot:
        r"""Load a robot by name (``robots/`` or example-robot-data) or URDF path.

        Args:
            name_or_path: e.g. ``"planar_point_mass"``, ``"ur5"``, ``"path/arm.urdf"``.
            base: world placement of the robot base (default: identity).
            locked_joints: joint names fixed at their neutral value (e.g. grippers).
            armature: reflected rotor inertia per joint [kg m^2, or kg for prismatic
                joints], one number for all joints or shape (nv,) after locking;
                it is added to the diagonal of M(q):
                :math:`M(q) = M_{\text{links}}(q) + \operatorname{diag}(a)`.
                Default: the model's own (zero for URDFs).

        Raises:
            RobotError: unknown name (lists known ones), missing or malformed URDF,
                unknown locked joint, no movable joint left, bad armature.
        """
        src = catalog.resolve(name_or_path)
        if src.alias_of is not None:
            _warn_once(f"robot '{src.name}' is an alias of '{src.alias_of}' in example-robot-data: "
                       f"both names load {src.urdf.name}")
        model = _build_model(src)
        if isinstance(locked_joints, str):
            raise RobotError(
                f"locked_joints must be a list of joint names, got the string {locked_joints!r}"
            )
        locked = tuple(dict.fromkeys(locked_joints))
        if locked:
            model = reduced_model(model, locked, src.name)
        if model.nv == 0:
            raise RobotError(
                f"robot '{src.name}' ({src.urdf}) has no movable joint"
                + (f" once {', '.join(locked)} are locked" if locked else "")
            )
        if armature is not None:
            model.armature = armature_vector(armature, model, src.name)
        check_mass_matrix(model, src.name, str(src.urdf))
        return cls(model, src, IDENTITY if base is None else base, locked)

    def with_base(self, base: Placement) -> Robot:
        """The same robot (locked joints, armature) placed elsewhere, with its own buffers."""
        return Robot(self._model.copy(), self.source, base, self.locked_joints)

    # --------------------------------------------------------------- properties
    @property
    def base(self) -> Placement:
        """World placement of the base (read-only; use :meth:`with_base` to move it)."""
        return self._base

    @property
    def model(self) -> pin.Model:
        """The Pinocchio model (gravity set for the base placement). Do not mutate."""
        return self._model

    @property
    def nq(self) -> int:
        """Size of the configuration vector."""
        return self._model.nq

    @property
    def nv(self) -> int:
        """Number of degrees of freedom (size of velocities and torques)."""
        return self._model.nv

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the movable joints, in velocity order."""
        return self._joint_names

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Every frame of the model (links, joints, fixed frames)."""
        return self._frame_names

    @property
    def armature(self) -> np.ndarray:
        """Reflected rotor inertia on the diagonal of M [kg m^2 or kg], shape (nv,), a copy."""
        return readonly(self._model.armature)

    @property
    def effort_limit(self) -> np.ndarray:
        """URDF torque limits [N m or N], shape (nv,); 0 or inf means unlimited."""
        return readonly(self._model.effortLimit)

    @property
    def velocity_limit(self) -> np.ndarray:
        """URDF velocity limits [rad/s or m/s], shape (nv,)."""
        return readonly(self._model.velocityLimit)

    @property
    def lower_position_limit(self) -> np.ndarray:
        """URDF lower joint limits, shape (nq,)."""
        return readonly(self._model.lowerPositionLimit)

    @property
    def upper_position_limit(self) -> np.ndarray:
        """URDF upper joint limits, shape (nq,)."""
        return readonly(self._model.upperPositionLimit)

    @property
    def has_nq_ne_nv(self) -> bool:
        """True when some joint (e.g. URDF ``continuous``) has nq != nv."""
        return self.nq != self.nv

    @property
    def default_frame(self) -> str:
        """The end-effector frame tracked when none is given."""
        for cand in END_EFFECTOR_CANDIDATES:
            if cand in self._frame_names:
                return cand
        return self._frame_names[-1]

    def frame_id(self, frame: str) -> int:
        """Index of a frame by name; the error lists every frame."""
        if not isinstance(frame, str) or not self._model.existFrame(frame):
            raise RobotError(
                f"robot '{self.name}' has no frame {frame!r}; "
                f"frames: {', '.join(self._frame_names)}"
            )
        return frame_index(self._model, frame)  # a link before a joint of the same name

    # -------------------------------------------------------------- validation
    def _vec(self, a, n: int, what: str) -> np.ndarray:
        try:
            arr = np.asarray(a, dtype=float)
        except (TypeError, ValueError) as exc:
            raise RobotError(
                f"{what} for robot '{self.name}' must be {n} numbers, got {a!r}"
            ) from exc
        if arr.shape != (n,):
            raise RobotError(
                f"{what} for robot '{self.name}' must have shape ({n},), got {arr.shape}"
            )
        return arr

    def _q(self, q) -> np.ndarray:
        return self._vec(q, self.nq, "q")

    def _v(self, v, what: str = "v") -> np.ndarray:
        return self._vec(v, self.nv, what)

    # ------------------------------------------------------------ configurations
    def neutral(self) -> np.ndarray:
        """The neutral configuration, shape (nq,)."""
        return np.array(pin.neutral(self._model))

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration sampled uniformly within finite, non-degenerate limits.

        Joints whose limits are infinite or empty (lower >= upper, as in
        ``double_pendulum``) are sampled in [-pi, pi]; continuous joints (nq = 2,
        nv = 1) get an angle uniform in [-pi, pi] stored as (cos, sin). Shape (nq,).
        """
        lo = np.array(self._model.lowerPositionLimit)
        hi = np.array(self._model.upperPositionLimit)
        bad = ~np.isfinite(lo) | ~np.isfinite(hi) | (hi - lo <= 0) | (hi - lo > 1e6)
        for j in range(1, self._model.njoints):  # (cos, sin) limits are not angle limits
            jm = self._model.joints[j]
            if jm.nq == 2 and jm.nv == 1:
                bad[jm.idx_q : jm.idx_q + 2] = True
        lo[bad], hi[bad] = -np.pi, np.pi
        v = rng.uniform(lo, hi)
        # continuous joints: represent the sampled angle as (cos, sin)
        return np.array(pin.normalize(self._model, self._from_angles(v)))

    def _from_angles(self, sample: np.ndarray) -> np.ndarray:
        q = sample.copy()
        for j in range(1, self._model.njoints):
            jm = self._model.joints[j]
            if jm.nq == 2 and jm.nv == 1:
                a = sample[jm.idx_q]
                q[jm.idx_q : jm.idx_q + 2] = (np.cos(a), np.sin(a))
        return q

    def q_from_angles(self, angles) -> np.ndarray:
        """Pinocchio's q (nq,) from one joint value per movable joint (nv,) [rad or m], in
        :attr:`joint_names` order: a continuous joint's angle θ becomes (cos θ, sin θ)."""
        a = self._v(angles, "angles")
        q = np.empty(self.nq)
        for j in range(1, self._model.njoints):
            jm = self._model.joints[j]
            if jm.nv == 0:
                continue
            if jm.nq == 2 and jm.nv == 1:
                q[jm.idx_q : jm.idx_q + 2] = (np.cos(a[jm.idx_v]), np.sin(a[jm.idx_v]))
            else:
                q[jm.idx_q : jm.idx_q + jm.nq] = a[jm.idx_v : jm.idx_v + jm.nv]
        return q

    def angles_from_q(self, q) -> np.ndarray:
        """The inverse of :meth:`q_from_angles`: one value per movable joint (nv,), θ = atan2(sin, cos)."""
        q = self._q(q)
        out = np.empty(self.nv)
        for j in range(1, self._model.njoints):
            jm = self._model.joints[j]
            if jm.nv == 0:
                continue
            if jm.nq == 2 and jm.nv == 1:
                out[jm.idx_v] = np.arctan2(q[jm.idx_q + 1], q[jm.idx_q])
            else:
                out[jm.idx_v : jm.idx_v + jm.nv] = q[jm.idx_q : jm.idx_q + jm.nq]
        return out

    @property
    def locked_joint_values(self) -> dict[str, float]:
        """The locked joints and the value each is held at (its neutral value, 0 for revolute joints)."""
        return dict.fromkeys(self.locked_joints, 0.0)

    def integrate(self, q, v) -> np.ndarray:
        """``q ⊕ v`` on the configuration manifold, shape (nq,)."""
        return np.array(pin.integrate(self._model, self._q(q), self._v(v)))

    def difference(self, q0, q1) -> np.ndarray:
        """Tangent vector ``q1 ⊖ q0``, shape (nv,)."""
        return np.array(pin.difference(self._model, self._q(q0), self._q(q1)))

    # ---------------------------------------------------------------- dynamics
    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia matrix M(q), symmetric positive definite, shape (nv, nv)."""
        return np.array(pin.crba(self._model, self._data, self._q(q)))

    def coriolis_matrix(self, q, v) -> np.ndarray:
        """Coriolis matrix C(q, v) (Christoffel form: Ṁ - 2C skew), shape (nv, nv)."""
        return np.array(pin.computeCoriolisMatrix(self._model, self._data, self._q(q), self._v(v)))

    def gravity(self, q) -> np.ndarray:
        """Generalised gravity g(q) [N m], shape (nv,)."""
        return np.array(pin.computeGeneralizedGravity(self._model, self._data, self._q(q)))

    def nonlinear_effects(self, q, v) -> np.ndarray:
        """C(q, v) v + g(q), shape (nv,)."""
        return np.array(pin.nonLinearEffects(self._model, self._data, self._q(q), self._v(v)))

    def coriolis_vector(self, q, v) -> np.ndarray:
        """C(q, v) v (Coriolis and centrifugal torques without gravity), shape (nv,)."""
        q, v = self._q(q), self._v(v)
        return np.array(pin.nonLinearEffects(self._model0, self._data0, q, v))

    def mass_matrix_jacobian(self, q, w) -> np.ndarray:
        r"""Jacobian :math:`\partial (M(q) w) / \partial q`, shape (nv, nv).

        From Pinocchio's RNEA derivatives of the zero-gravity model at zero
        velocity and acceleration ``w``: there ``rnea(q, 0, w) = M(q) w``.
        Column k is the derivative along the k-th tangent direction of q.
        """
        q, w = self._q(q), self._v(w, "w")
        dq, _, _ = pin.computeRNEADerivatives(self._model0, self._data0, q, self._zero_v, w)
        return np.array(dq)

    def forward_dynamics(self, q, v, tau) -> np.ndarray:
        """q̈ = M(q)^-1 (tau - C(q, v) v - g(q)) by the ABA, shape (nv,)."""
        return np.array(
            pin.aba(self._model, self._data, self._q(q), self._v(v), self._v(tau, "tau"))
        )

    # -------------------------------------------------------------- kinematics
    def frame_position(self, q, frame: str) -> np.ndarray:
        """World position of a frame [m], base placement included, shape (3,)."""
        fid = self.frame_id(frame)
        pin.forwardKinematics(self._model, self._data, self._q(q))
        p = pin.updateFramePlacement(self._model, self._data, fid).translation
        return self._R @ p + self._p

    def frame_jacobian(self, q, frame: str) -> np.ndarray:
        """World-aligned linear Jacobian of a frame's origin, shape (3, nv): ẋ = J q̇."""
        fid = self.frame_id(frame)
        J = pin.computeFrameJacobian(
            self._model, self._data, self._q(q), fid, pin.LOCAL_WORLD_ALIGNED
        )
        return self._R @ J[:3]

    def frame_jacobian_time_variation(self, q, v, frame: str) -> np.ndarray:
        """J̇(q, q̇) of :meth:`frame_jacobian` (world-aligned, linear rows), shape (3, nv): ẍ = J q̈ + J̇ q̇."""
        fid = self.frame_id(frame)
        q, v = self._q(q), self._v(v)
        pin.computeJointJacobiansTimeVariation(self._model, self._data, q, v)
        pin.updateFramePlacements(self._model, self._data)
        Jd = pin.getFrameJacobianTimeVariation(self._model, self._data, fid, pin.LOCAL_WORLD_ALIGNED)
        return self._R @ Jd[:3]

    # ------------------------------------------ unchecked fast paths (simulator)
    # No validation: q (nq,), v/tau (nv,) float64 arrays. Every method returns
    # fresh arrays or writes copies into arrays the caller owns; Pinocchio's data
    # buffers never leave this class. The closures of the hot loops are in
    # fleet.robot.fast_paths (a mixin of this class).
    def _aba(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return pin.aba(self._model, self._data, q, v, tau)  # a new array, not data.ddq

    def tracking_terms(self, q: np.ndarray, v: np.ndarray, fid: int | None):
        """Unchecked: (J, J̇, M, C) at (q, q̇) for the feedforward of a moving target (fleet.controller.target), copies:
        the world-aligned linear Jacobian of frame ``fid`` and its time derivative (3, nv) from one
        ``computeJointJacobiansTimeVariation`` (None, None without a frame), M(q) and C(q, q̇) (nv, nv)."""
        model, data = self._model, self._data
        J = Jd = None
        if fid is not None:
            pin.computeJointJacobiansTimeVariation(model, data, q, v)
            pin.updateFramePlacement(model, data, fid)
            J = self._R @ pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            Jd = self._R @ pin.getFrameJacobianTimeVariation(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        C = np.array(pin.computeCoriolisMatrix(model, data, q, v))
        return J, Jd, np.array(pin.crba(model, data, q)), C

    def _nle(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.array(pin.nonLinearEffects(self._model, self._data, q, v))

    def _gravity(self, q: np.ndarray) -> np.ndarray:
        return np.array(pin.computeGeneralizedGravity(self._model, self._data, q))

    def _mass_terms(self, q: np.ndarray, v: np.ndarray):
        """(M(q), ∂(M(q)v)/∂q, M(q)v) from one RNEA-derivatives call (copies)."""
        dq, _, M = pin.computeRNEADerivatives(self._model0, self._data0, q, self._zero_v, v)
        return np.array(M), np.array(dq), np.array(self._data0.tau)

    def _points(self, q: np.ndarray, fids: Sequence[int]) -> np.ndarray:
        """World positions of several frames, shape (len(fids), 3)."""
        pin.forwardKinematics(self._model, self._data, q)
        out = np.empty((len(fids), 3))
        for k, f in enumerate(fids):
            out[k] = pin.updateFramePlacement(self._model, self._data, f).translation
        return out @ self._R.T + self._p

    def _constant_mass(self) -> bool:
        r"""True when M(q) is constant by the structure of the model (every joint prismatic).

        No joint rotates, so every body keeps its orientation and the Jacobian of
        every body point is constant (its columns are the fixed joint axes): then
        :math:`M = \sum_b J_b^T m_b J_b + \operatorname{diag}(a)` does not depend on q,
        :math:`\partial (M w)/\partial q = 0` and C(q, q̇) = 0.
        """
        prismatic = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}
        joints = [self._model.joints[j] for j in range(1, self._model.njoints)]
        return all(j.shortname() in prismatic for j in joints if j.nv > 0)

    def _gravity_free(self) -> bool:
        r"""True when g(q) ≡ 0 follows from the structure of the model alone.

        That is the case when every joint is prismatic and every joint axis is
        orthogonal to gravity: no joint rotates, so each axis keeps its direction
        :math:`a_k` in the base frame and :math:`g_k = -(\sum_{b \succeq k} m_b)\,
        a_k\cdot g_{\text{base}} = 0` for every configuration (e.g. a point mass
        in a horizontal plane). Orthogonality is tested to 1e-12 relative.
        """
        model = self._model
        gravity = np.array(model.gravity.linear)
        tol = 1e-12 * float(np.linalg.norm(gravity))
        unit = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0), "JointModelPZ": (0.0, 0.0, 1.0)}
        rot = [np.eye(3)] * model.njoints
        for j in range(1, model.njoints):
            joint, kind = model.joints[j], model.joints[j].shortname()
            rot[j] = rot[model.parents[j]] @ model.jointPlacements[j].rotation
            if kind in unit:
                axis = np.array(unit[kind])
            elif kind == "JointModelPrismaticUnaligned":
                axis = np.array(joint.extract().axis)
            elif joint.nv == 0:
                continue
            else:
                return False
            if abs(float(gravity @ (rot[j] @ axis))) > tol:
                return False
        return True

    def _world_zero_gravity(self) -> tuple[pin.Model, pin.Data]:
        """A zero-gravity copy of the model with the base placement built into its root joints.

        Its frame placements and Jacobians are in the world frame, and its joint-space
        dynamics (M, ∂(Mv)/∂q, Cv) are those of the robot: a fixed base placement
        does not change them once gravity is zero.
        """
        if getattr(self, "_model0w", None) is None:
            model = self._model0.copy()
            base = pin.SE3(np.array(self._R), np.array(self._p))
            for j in range(1, model.njoints):
                if model.parents[j] == 0:
                    model.jointPlacements[j] = base * model.jointPlacements[j]
            for k in range(len(model.frames)):
                frame = model.frames[k]
                if frame.parentJoint == 0:
                    frame.placement = base * frame.placement
                    model.frames[k] = frame
            self._model0w, self._data0w = model, model.createData()
        return self._model0w, self._data0w

    def _dynamics_model(self, zero_gravity: bool = False) -> pin.Model:
        """The model (or its zero-gravity copy) for batched calls, which copy it. Do not mutate."""
        return self._model0 if zero_gravity else self._model

    def _shares_dynamics(self, other: Robot, zero_gravity: bool = False) -> bool:
        """Same Pinocchio model (joints, inertias, armature, and gravity in the base frame
        unless ``zero_gravity``)."""
        if self.nq != other.nq or self.nv != other.nv:
            return False
        return self._model0 == other._model0 if zero_gravity else self._model == other._model

    # ------------------------------------------------------------------ visuals
    def visual_model(self) -> pin.GeometryModel:
        """The URDF's visual geometry, loaded once; unusable meshes are spheres (:mod:`fleet.robot.meshes`)."""
        if self._visual is None:
            key = _visual_key(self.source.urdf, self.locked_joints)
            if key in _VISUALS:  # another copy of this robot loaded it: its meshes are read once
                self._visual = _VISUALS[key].copy()
                return self._visual
            from .meshes import drawable_urdf, warn_meshes

            full = pin.buildModelFromUrdf(str(self.source.urdf))
            try:
                text, problems = drawable_urdf(self.source.urdf)  # checked, absolute mesh paths
            except (OSError, ET.ParseError) as exc:
                raise RobotError(f"the visuals of '{self.source.urdf}' cannot be read: {exc}") from None

            def build(urdf_text: str) -> pin.GeometryModel:
                from .mesh_files import quiet_stdout  # (the mesh loader's own prints)

                with warnings.catch_warnings(), quiet_stdout():  # pin warns about its own package-dir overload
                    warnings.simplefilter("ignore", UserWarning)
                    return pin.buildGeomFromUrdfString(
                        full, urdf_text, pin.GeometryType.VISUAL, None, list(self.source.package_dirs)
                    )

            try:
                vis = build(text)
            except (ValueError, RuntimeError):  # a mesh file that exists but is not a mesh
                text, problems = drawable_urdf(self.source.urdf, check_loading=True)
                vis = build(text)
            warn_meshes(self.name, problems)
            if self.locked_joints:
                _, vis = reduced_model(full, self.locked_joints, self.name, vis)
            if key is not None:
                if len(_VISUALS) >= 16:
                    _VISUALS.pop(next(iter(_VISUALS)))
                _VISUALS[key] = vis.copy()
            self._visual = vis
        return self._visual

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, source={self.source.origin})"
