"""Joints and frames by name, whatever links share the name: locking joints, finding frames.

Pinocchio's ``buildReducedModel`` looks the locked joints' frames up by name
and fails ("Several frames match the filter") when a link is named like a
joint, as the SO-100's ``gripper`` link and ``gripper`` joint are. Here each
name is resolved as a joint (``model.getJointId``); a locked joint whose name a
frame of another type also carries is renamed ``<name>_joint`` for the
reduction, so its frame (now a fixed joint) keeps a name of its own.
"""

from __future__ import annotations

from collections.abc import Sequence

import pinocchio as pin

from ..errors import RobotError


def frame_index(model: pin.Model, name: str) -> int:
    """Index of frame ``name``; when a link and a joint share the name (SO-100 ``gripper``), the link's.

    Pinocchio's ``getFrameId(name)`` raises on such a name. Raises KeyError when no frame has it.
    """
    matches = [k for k, f in enumerate(model.frames) if f.name == name]
    if not matches:
        raise KeyError(name)
    bodies = [k for k in matches if model.frames[k].type == pin.FrameType.BODY]
    return (bodies or matches)[0]


def joint_ids(model: pin.Model, names: Sequence[str], robot: str) -> list[int]:
    """Joint indices of ``names`` (joints, never links); the error lists the joints."""
    ids = []
    for n in names:
        if not isinstance(n, str) or not model.existJointName(n):
            known = ", ".join(model.names[j] for j in range(1, model.njoints))
            raise RobotError(f"robot '{robot}' has no joint {n!r} to lock; joints: {known}")
        ids.append(model.getJointId(n))
    return ids


def _rename_clashing(model: pin.Model, ids: Sequence[int]) -> None:
    """Rename, in place, each locked joint whose name a non-joint frame shares (joint and its frame)."""
    for j in ids:
        name = model.names[j]
        if not any(f.name == name and f.type != pin.FrameType.JOINT for f in model.frames):
            continue
        new = f"{name}_joint"
        model.names[j] = new
        for k in range(len(model.frames)):
            frame = model.frames[k]
            if frame.name == name and frame.type == pin.FrameType.JOINT:
                frame.name = new
                model.frames[k] = frame


def reduced_model(model: pin.Model, names: Sequence[str], robot: str, geometry=None):
    """``model`` with the joints ``names`` fixed at their neutral value (and ``geometry`` reduced with it).

    Returns:
        The reduced ``pin.Model``, or ``(model, geometry)`` when ``geometry`` is given.

    Raises:
        RobotError: a name that is no joint of ``model`` (the message lists the joints).
    """
    ids = joint_ids(model, names, robot)
    model = model.copy()
    _rename_clashing(model, ids)
    q = pin.neutral(model)
    if geometry is None:
        return pin.buildReducedModel(model, ids, q)
    return pin.buildReducedModel(model, geometry, ids, q)
