"""SMPL's kinematic tree: the facts every body model in this project honours.

The body's own frame is Y-up, facing +Z, with the body's left on +X; zero pose is a T-pose.
Only the first ``NUM_BODY_JOINTS = 22`` joints (no hands) are used for fitting and priors.
"""

from __future__ import annotations

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
)
PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
)
NUM_JOINTS = 24
NUM_BODY_JOINTS = 22  # pelvis + 21 body joints; the pose prior models joints 1..21
NUM_POSE_JOINTS = 21  # body_pose has 21 * 3 axis-angle values
BODY_PARENTS: tuple[int, ...] = PARENTS[:NUM_BODY_JOINTS]
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}

# Mirror pairs (left, right), used for flips and symmetry checks.
LEFT_RIGHT_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (JOINT_INDEX[n], JOINT_INDEX["right_" + n[5:]]) for n in JOINT_NAMES if n.startswith("left_")
)
FOOT_JOINTS: tuple[int, ...] = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"],
                                JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])

# SMPL vertex ids of the surface points detectors see (facts used across the field).
SMPL_VERTEX_IDS: dict[str, int] = {
    "nose": 332, "right_eye": 6260, "left_eye": 2800, "right_ear": 4071, "left_ear": 583,
    "left_big_toe": 3216, "left_small_toe": 3226, "left_heel": 3387,
    "right_big_toe": 6617, "right_small_toe": 6624, "right_heel": 6787,
}
