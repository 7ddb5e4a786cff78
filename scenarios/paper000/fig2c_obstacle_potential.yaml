name: paper000-fig2c-obstacle-potential
description: "Paper 000 Fig. 2c: the determinant-obstacle potential (10) as a gradient law in the same chart and plant as the NF (k 20, kinematic, 10 ms, reprojected features), its twist capped at 0.5 m/s (|v| + rho |w|: controller.max_speed, as in the study; without it the first explicit 10 ms step of (10)'s steep gradient jumps past the camera: diverged at 0.01 s). From study pair 199 (seed 0) it stays in view and unoccluded but stops in a local minimum near the goal's flipped-tilt twin (the face tilted the other way about the line of sight), about 57 deg from the goal; fig2c_nf.yaml converges from the same start. The (10) row of scripts/study_face.py uses these settings. No one pair of the study's 200 shows all three of Fig. 2's outcomes (python scripts/study_face.py --search fig2 --candidates 200 finds none): from this pair (9) does not self-occlude (it stalls 57 deg from the goal, every feature in view), so Figs. 2a and 2b take pair 13 (fig2a_nf.yaml, fig2b_image_potential.yaml)."
seed: 0
target: {type: polyhedron_face, feature_radius: 0.1, num_points: 4}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: kinematic, dt: 0.01, control_period_steps: 1}
controller:
  type: image_potential_obstacle
  gains: {law: kinematic, metric: chart, features: reprojected, depth: pose, k: 20.0}
  max_speed: 0.5
initial:
  target_in_camera:
    position: [0.437892, -0.196183, 1.300864]
    rotation: {quat_wxyz: [0.53917343, -0.05215008, 0.11358165, 0.83286949]}
goal:
  target_in_camera:
    position: [-0.038082, -0.02405, 0.623432]
    rotation: {quat_wxyz: [0.14987206, 0.13163697, -0.23849191, 0.95043763]}
duration_s: 18
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
termination: {stop_on_feature_loss: false}
