# CMU motion-capture database skeleton as converted to BVH by cgspeed (B. Hahne):
# Y-up, units of the CMU ASF files (1/0.45 inch = 0.05644 m), 120 fps (resampled to 30);
# Hips has 6 channels (Xposition Yposition Zposition Zrotation Yrotation Xrotation), every other
# joint 3 (Zrotation Yrotation Xrotation). LHipJoint/RHipJoint, Neck, fingers and thumbs have no
# SMPL counterpart.
#
# joints: SMPL joint -> BVH joint (position target and orientation source), or
#   {bvh: NAME | {NAME: w, ...}, weight: position weight, orient: NAME | null}.
name: cmu
up_axis: Y
units_to_m: 0.056444
joints:
  pelvis: {bvh: Hips, weight: 0.5, orient: Hips}
  left_hip: LeftUpLeg
  right_hip: RightUpLeg
  left_knee: LeftLeg
  right_knee: RightLeg
  left_ankle: LeftFoot
  right_ankle: RightFoot
  left_foot: LeftToeBase
  right_foot: RightToeBase
  spine1: {bvh: Spine, weight: 0.3, orient: Spine}
  spine3: {bvh: Spine1, weight: 0.3, orient: Spine1}
  neck: {bvh: Neck1, weight: 0.3, orient: Neck1}
  head: {bvh: Head, weight: 0.3, orient: Head}
  left_collar: {bvh: LeftShoulder, weight: 0.5, orient: LeftShoulder}
  right_collar: {bvh: RightShoulder, weight: 0.5, orient: RightShoulder}
  left_shoulder: LeftArm
  right_shoulder: RightArm
  left_elbow: LeftForeArm
  right_elbow: RightForeArm
  left_wrist: LeftHand
  right_wrist: RightHand
unmapped: [spine2]
