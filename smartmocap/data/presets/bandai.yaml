# Bandai-Namco-Research-Motiondataset skeleton -> SMPL body joints.
# The files are Y-up, centimetres, 30 fps; every joint has 6 channels
# (Xposition Yposition Zposition Zrotation Xrotation Yrotation). The character faces +Z with its
# left on +X (as SMPL's body frame); the root orientation carries the change to our Z-up world.
#
# joints: SMPL joint -> BVH joint (position target and orientation source), or
#   {bvh: NAME | {NAME: w, ...}, weight: position weight, orient: NAME | null}.
# Bandai's torso joints sit at other heights than SMPL's (its Hips is at the hip-joint level,
# ~8 cm below SMPL's pelvis; Spine lies between SMPL's spine1 and spine2; Neck is the base of
# the neck), so they get low position weights and mainly lend their orientation.
name: bandai
up_axis: Y
units_to_m: 0.01
joints:
  pelvis: {bvh: Hips, weight: 0.1, orient: Hips}
  left_hip: UpperLeg_L
  right_hip: UpperLeg_R
  left_knee: LowerLeg_L
  right_knee: LowerLeg_R
  left_ankle: Foot_L
  right_ankle: Foot_R
  left_foot: Toes_L
  right_foot: Toes_R
  spine2: {bvh: Spine, weight: 0.3, orient: Spine}
  spine3: {bvh: Chest, weight: 0.3, orient: Chest}
  neck: {bvh: Neck, weight: 0.3, orient: Neck}
  head: {bvh: Head, weight: 0.3, orient: Head}
  left_collar: {bvh: Shoulder_L, weight: 0.5, orient: Shoulder_L}
  right_collar: {bvh: Shoulder_R, weight: 0.5, orient: Shoulder_R}
  left_shoulder: UpperArm_L
  right_shoulder: UpperArm_R
  left_elbow: LowerArm_L
  right_elbow: LowerArm_R
  left_wrist: Hand_L
  right_wrist: Hand_R
# No counterpart (zero-rotation prior): spine1. Not used: joint_Root (a ground-level carrier).
# Bandai's Foot and Toes joints sit higher than SMPL's ankle and foot joints (11.7 and 4.2 cm above
# the floor when the actor stands, against the stand-in's 6.7 and 2.6 cm), so the line between
# them slopes 40 deg where the stand-in's does 17.5: matching the toes' positions pitches the
# body's planted feet 22 deg toes-down, heels 2.7 cm up. `flat_feet: true` calibrates the feet on
# their planted frames instead (data/retarget.py; docs/DECISIONS.md "Flat feet"). It is off here
# because the shipped priors and regressor were trained on this import; it becomes the default
# with the weights retrained on it.
flat_feet: false
unmapped: [spine1]
