"""What each example-robot-data robot is: a fixed-base arm, a hand, a mobile base, a legged robot...

example-robot-data's loaders say only whether a robot gets a free-flyer root
joint (``free_flyer``); what the robot *is* is not in its URDF. fleet needs a
fixed base (every joint actuated), so ``fleet robots`` marks each name with
its kind, and :mod:`fleet.robot.catalog` refuses the floating ones.

Two corrections to the loaders' flag (example-robot-data 5.0.0):

- ``so100`` and ``so101`` (the SO-ARM100/101 desk arms) are marked
  free-flyer although their URDFs are fixed-base arms clamped to a table;
  fleet loads them fixed (:data:`FIXED_DESPITE_FREE_FLYER`).
- names not in :data:`KINDS` (a newer example-robot-data) get
  "floating base" when the loader says free-flyer, else "unclassified".
"""

from __future__ import annotations

ARM = "fixed-base arm"
DUAL_ARM = "dual-arm torso"
HUMANOID_TORSO = "humanoid torso"
PENDULUM = "pendulum"
HAND = "hand"
MOBILE = "mobile manipulator"
FLOATING = "floating base"
UNCLASSIFIED = "unclassified"

#: Fixed-base robots of example-robot-data by kind (the floating ones are :data:`FLOATING`).
KINDS: dict[str, str] = {
    **dict.fromkeys(
        ("asr_twodof", "bravo7_gripper", "bravo7_no_ee", "finger_edu", "kinova", "panda",
         "panda_collision", "so100", "so101", "talos_arm", "ur3", "ur3_gripper", "ur3_limited", "ur5",
         "ur5_gripper", "ur5_limited", "ur10", "ur10_limited", "xarm7", "z1"),
        ARM,
    ),
    "baxter": DUAL_ARM,
    **dict.fromkeys(("alex_nub_hands", "alex_psyonic_hands", "alex_sake_hands"), HUMANOID_TORSO),
    **dict.fromkeys(("double_pendulum", "double_pendulum_continuous", "double_pendulum_simple"), PENDULUM),
    **dict.fromkeys(("allegro_left_hand", "allegro_right_hand"), HAND),
    **dict.fromkeys(("tiago", "tiago_dual", "tiago_no_hand", "tiago_pro"), MOBILE),
}

#: Marked free-flyer by their example-robot-data loader, but fixed-base arms (their URDFs have no floating joint).
FIXED_DESPITE_FREE_FLYER = frozenset({"so100", "so101"})

#: What a kind means for a fleet scenario (shown by ``fleet robots``), when it is not a plain arm.
NOTES: dict[str, str] = {
    HAND: "a hand alone: its fingers are fixed-base chains, the palm does not move",
    MOBILE: "the wheels are modelled as free joints and the base does not move",
    HUMANOID_TORSO: "a torso with two arms on a fixed pelvis",
    DUAL_ARM: "two arms (and a head) on a fixed torso",
}


def kind_of(name: str, free_flyer: bool) -> str:
    """The kind of example-robot-data robot ``name`` whose loader says ``free_flyer``."""
    if name in KINDS:
        return KINDS[name]
    return FLOATING if free_flyer else UNCLASSIFIED


def is_floating(name: str, free_flyer: bool) -> bool:
    """True when fleet must refuse ``name`` for its floating base."""
    return free_flyer and name not in FIXED_DESPITE_FREE_FLYER
