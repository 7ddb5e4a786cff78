# Paper 000 (Cowan, Lopes, Koditschek) Sec. 3 on vsim's runner: random initial/goal pairs inside V', six controllers.
#
#     vsim sweep scenarios/studies/paper000_face.yaml            # 200 pairs x 6 rows
#     vsim sweep scenarios/studies/paper000_face.yaml --trials 20 --out runs/face20
#
# Every row runs the same pairs (trial i: pair i of default_rng([seed, i]), vsim.study.face), from rest, with
# the analytic sensor handing each controller the true pose (the paper's c^-1). The camera, target, plant and
# gains of each row are those of its bundled scenario (only the start and goal, the duration and
# termination.stop_on_feature_loss are replaced, so that a law may run on through a self-occlusion or a FOV
# exit and its outcome can be classed); (9) and (10) use the reprojected features, as the paper's simulations
# do. Every row's twist commands are capped at 0.5 m/s (|v| + rho |w|: controller.max_speed); the referee
# (face_guard) stops a run once the camera is still for 2 s or a feature is 5 cm from the image plane, and classes
# each run (vsim/study/face.py).
name: paper000_face
description: "Paper 000 Sec. 3: random initial/goal pairs inside V', the NF (kinematic, damped), (9), (10), IBVS and PBVS"
seed: 0
trials: 200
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
