"""Per velocity coordinate of a robot: where its joint sits in q and what kind of joint it is."""

from __future__ import annotations

import numpy as np


def joint_coordinates(model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per velocity coordinate of a Pinocchio model: its q index, whether it is a continuous joint
    (q holds (cos θ, sin θ) at that index and the next), whether it is prismatic; shapes (nv,).

    Raises:
        ValueError: a joint with more than one degree of freedom (free flyer, spherical, planar).
    """
    qi, cont, prism = [], [], []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nv != 1 or jm.nq not in (1, 2):
            raise ValueError(f"joint '{model.names[j]}' ({jm.shortname()}) has {jm.nv} degrees of freedom: "
                             "[sensing] models one-degree-of-freedom joints only")
        qi.append(jm.idx_q)
        cont.append(jm.nq == 2)
        prism.append("Prismatic" in jm.shortname() or jm.shortname().startswith("JointModelP"))
    return np.array(qi, dtype=int), np.array(cont, dtype=bool), np.array(prism, dtype=bool)
