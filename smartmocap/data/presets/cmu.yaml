# CMU motion-capture database skeleton as converted to BVH by cgspeed (B. Hahne), the cmu-mocap
# BVH set: Y-up, units of the CMU ASF files (1/0.45 inch = 0.05644 m), 120 fps (resampled to 30);
# Hips has 6 channels (Xposition Yposition Zposition Zrotation Yrotation Xrotation), every other
# joint 3 (Zrotation Yrotation Xrotation). The character faces +Z with its left on +X; in the
# zero pose every joint frame is parallel to the world (a T-pose, legs 20 deg apart).
#
# Spine: the conversion keeps the ASF bones lowerback (LowerBack -> Spine), upperback
# (Spine -> Spine1), lowerneck (Neck -> Neck1), upperneck (Neck1 -> Head) and head (Head -> end);
# LowerBack sits on Hips and Neck and the two Shoulder joints on Spine1 (zero offsets: the thorax
# bone is dropped), so the CMU torso is ~25 % shorter than SMPL's, with its shoulders below its
# neck joints. Rotations map by anatomy: LowerBack (lumbar) -> spine1, Spine (lower thoracic)
# -> spine2, Spine1 (upper thoracic) -> spine3, Neck1 (Neck and Neck1 together) -> neck,
# Head -> head. Positions of the torso joints are blends along the CMU spine at SMPL's relative
# heights (SMPL's pelvis-to-shoulder height scaled onto CMU's) with low weights: consistent
# targets keep the analytic initialization, and so the rest-offset corrections, from folding the
# spine (mapping spine3 onto Spine1 and neck onto Neck1 directly, with spine2 left free, folded
# it: local spine2 ~130 deg). LHipJoint/RHipJoint, Neck, fingers and thumbs lend no orientation.
#
# joints: SMPL joint -> BVH joint (position target and orientation source), or
#   {bvh: NAME | {NAME: w, ...}, weight: position weight, orient: NAME | null}.
# end_correction: root — head, wrists and toes (orientations positions do not observe) take the
# root's rest-offset correction, since every CMU joint frame is parallel in the zero pose.
name: cmu
up_axis: Y
units_to_m: 0.056444
end_correction: root
joints:
  pelvis: {bvh: Hips, weight: 0.1, orient: Hips}
  left_hip: LeftUpLeg
  right_hip: RightUpLeg
  left_knee: LeftLeg
  right_knee: RightLeg
  left_ankle: LeftFoot
  right_ankle: RightFoot
  left_foot: LeftToeBase
  right_foot: RightToeBase
  spine1: {bvh: {Hips: 0.6, Spine: 0.4}, weight: 0.2, orient: LowerBack}
  spine2: {bvh: {Spine: 0.75, Spine1: 0.25}, weight: 0.2, orient: Spine}
  spine3: {bvh: {Spine: 0.35, Spine1: 0.65}, weight: 0.2, orient: Spine1}
  neck: {bvh: {Neck1: 0.75, Head: 0.25}, weight: 0.2, orient: Neck1}
  head: {bvh: Head, weight: 0.3, orient: Head}
  left_collar: {bvh: {LeftShoulder: 0.55, LeftArm: 0.45}, weight: 0.3, orient: LeftShoulder}
  right_collar: {bvh: {RightShoulder: 0.55, RightArm: 0.45}, weight: 0.3, orient: RightShoulder}
  left_shoulder: LeftArm
  right_shoulder: RightArm
  left_elbow: LeftForeArm
  right_elbow: RightForeArm
  left_wrist: LeftHand
  right_wrist: RightHand
unmapped: []
