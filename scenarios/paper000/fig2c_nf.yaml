name: paper000-fig2c-nf
description: "Paper 000 Fig. 2c's start and goal (study pair 199, seed 0) with the navigation function (7) and the kinematic law (8), k 2, kinematic camera body (10 ms): where eq. (10) (fig2c_obstacle_potential.yaml) stops in a local minimum, the NF converges with every feature in view. No one pair of the study's 200 shows all three of Fig. 2's outcomes (python scripts/study_face.py --search fig2 --candidates 200 finds none): from this pair (9) does not self-occlude (it stalls 57 deg from the goal, every feature in view), so Figs. 2a and 2b take pair 13 (fig2a_nf.yaml, fig2b_image_potential.yaml)."
seed: 0
target: {type: polyhedron_face, feature_radius: 0.1, num_points: 4}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: kinematic, dt: 0.01, control_period_steps: 1}
controller:
  type: nf_polyhedron
  gains: {law: kinematic, k: 2.0}
initial:
  target_in_camera:
    position: [0.437892, -0.196183, 1.300864]
    rotation: {quat_wxyz: [0.53917343, -0.05215008, 0.11358165, 0.83286949]}
goal:
  target_in_camera:
    position: [-0.038082, -0.02405, 0.623432]
    rotation: {quat_wxyz: [0.14987206, 0.13163697, -0.23849191, 0.95043763]}
duration_s: 20
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
termination: {stop_on_feature_loss: false}
