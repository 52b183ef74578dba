# The project's default fitting schedule (smartmocap fit). Energies are normalized means
# (smartmocap/fitting/energies.py: per observation, frame, window), so the weights do not depend on
# the number of frames; E_2D and the camera smoothness are summed over the cameras (views: sum),
# so more views weigh more against the priors. They differ from the authors' numbers
# (configs/fit/authors.yaml) by the factors listed in EnergyWeights. Chosen on development scenes
# of the built-in walk and of training clips, never on benchmark scenes. Issue 19
# (docs/DECISIONS.md): joint acceleration in m/s^2 instead of the velocity penalty, foot-contact
# energies on the ground the world is levelled on, and no anchored first frame (the anchor held
# frame 0's root at its initial value: a 12-15 deg pop between frames 0 and 1).
chunk_length: 25
chunk_overlap: 10
stitch_len: -1
robust: gm
sigma_px: 50.0
motion_energy: rec_pos
motion_stride: 5
# static cameras placed by multi-view geometry stay where it put them (docs/DECISIONS.md): on
# development scenes (training clips) this halved the static camera error of 7-camera rigs
init:
  mvg_hold: poses
chunks:
  phases:
    - name: a
      free: [cameras]
      anchor_first_root: false
      iters: 100
      lr_cameras: 0.02
      weights: &w_cams {w_2d: 1.0, w_motion: 0.0, w_pose: 0.0, w_betas: 0.0, w_joint_smooth: 0.0,
                        w_cam_orient_smooth: 100.0, w_cam_pos_smooth: 1000.0, w_ground: 0.0, w_cam_ground: 10000.0}
    - name: b
      free: [cameras, root]
      anchor_first_root: false
      iters: 100
      lr_cameras: 0.01
      lr_body: 0.01
      weights: &w_all {w_2d: 1.0, w_motion: 300.0, w_pose: 5.0, w_betas: 1.0, w_joint_smooth: 0.0, w_joint_accel: 0.03,
                       w_cam_orient_smooth: 100.0, w_cam_pos_smooth: 1000.0, w_ground: 10000.0, w_cam_ground: 10000.0,
                       w_contact_height: 10000.0, w_contact_slide: 100000.0}
    - name: c
      free: [cameras, root, pose, betas]
      anchor_first_root: false
      iters: 200
      lr_cameras: 0.005
      lr_body: 0.01
      weights: *w_all
stitched:
  phases:
    - name: c
      free: [cameras, root, pose, betas]
      anchor_first_root: false
      iters: 150
      lr_cameras: 0.005
      lr_body: 0.005
      weights: *w_all
final:
  phases:
    - name: c
      free: [cameras, root, pose, betas]
      anchor_first_root: false
      iters: 200
      lr_cameras: 0.002
      lr_body: 0.003
      weights: *w_all
    # L-BFGS to finish (the design's Adam then L-BFGS): with the acceleration prior coupling the
    # frames, Adam converges slowly on the low-frequency modes (a mono walk's depth); measured on a
    # dev scene (a training clip, one static camera), W-MPJPE 7.4 -> 5.7 cm with accel 0.1.
    - name: l
      free: [cameras, root, pose, betas]
      anchor_first_root: false
      optimizer: lbfgs
      iters: 10
      lbfgs_inner: 20
      weights: *w_all
# the final stage's last step: the body fitted to its own joints, each joint's trajectory smoothed by
# the noise and motion measured on it (fitting/smoothing.py), with the contact and ground terms;
# the cameras stay where the final stage put them. The pose-VAE latent is held where the smoothing
# put it and each joint turns by its own small rotation after the decoded pose (pose_res, held near
# zero by w_pose_res): through the latent the fit stopped 1-2 mm short of its target at the feet,
# frame to frame, which is foot skate and jerk (docs/DECISIONS.md "The smooth stage reaches its target")
smooth:
  phases:
    - name: s
      free: [root, pose_res]
      anchor_first_root: false
      optimizer: lbfgs
      iters: 15
      lbfgs_inner: 20
      weights: {w_2d: 0.0, w_motion: 0.0, w_pose: 0.0, w_betas: 0.0, w_joint_smooth: 0.0,
                w_joint_target: 1000000.0, w_rot_accel: 0.0001, w_cam_orient_smooth: 0.0, w_cam_pos_smooth: 0.0,
                w_ground: 10000.0, w_cam_ground: 0.0, w_contact_height: 10000.0, w_contact_slide: 100000.0,
                w_pose_res: 1000.0}
