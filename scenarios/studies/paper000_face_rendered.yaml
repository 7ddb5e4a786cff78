# Paper 000 Sec. 3 as paper000_face.yaml, on the rendered pipeline: each trial renders the MuJoCo image, detects
# the tags and takes the pose by PnP on every corner of the tags found (no true pose; one tag's four corners are
# enough); a law with no tag found has no pose and commands zero for that frame, and the run goes on.
# One simulation per trial (a GL context each, in the worker processes).
#
#     vsim sweep scenarios/studies/paper000_face_rendered.yaml   # 20 pairs x 6 rows
#
# Every row runs the same pairs (trial i: pair i of default_rng([seed, i]), vsim.study.face), from rest. The camera, target, plant and
# gains of each row are those of its bundled scenario (only the start and goal, the duration and
# termination.stop_on_feature_loss are replaced, so that a law may run on through a self-occlusion or a FOV
# exit and its outcome can be classed); (9) and (10) use the reprojected features, as the paper's simulations
# do. Every row's twist commands are capped at 0.5 m/s (|v| + rho |w|: controller.max_speed); the referee
# (face_guard) stops a run once the camera is still for 2 s or a feature is 5 cm from the image plane, and classes
# each run (vsim/study/face.py).
name: paper000_face_rendered
description: "Paper 000 Sec. 3, rendered camera: random initial/goal pairs inside V', the NF (kinematic, damped), (9), (10), IBVS and PBVS"
seed: 0
trials: 20
bases:
  NF kinematic (8): ../paper000/fig2a_nf.yaml
  NF damped: ../paper000/fig2a_nf_damped.yaml
  (9) image: ../paper000/fig2b_image_potential.yaml
  (10) obstacle: ../paper000/fig2c_obstacle_potential.yaml
  IBVS: ../classical/ibvs_rot90.yaml
  PBVS: ../classical/pbvs_face.yaml
set:
  duration_s: 30
  termination.stop_on_feature_loss: false
  controller.max_speed: 0.5
  sensing.mode: rendered
  sensing.provide_pose: false
sampler:
  name: face_pairs
  goal_box: {q1: [0.15, 0.5], reach: 0.5}     # q1 in [0.15, 0.5] m, |q2..q5| <= 0.5 x half-width, q6 free
  initial_box: {q1: [0.05, 1.2], reach: 0.8}
referee: {name: face_guard}
report:
  rows: [base]
  counts: [success, converged, stalled, at_twin, left_fov, self_occluded, hit_camera]
  tally: [other]
  median: [time_to_converge_s]
