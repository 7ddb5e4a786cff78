name: classical-ibvs-rot90
description: "Classical IBVS, 90 deg about the optical axis: four-point face (rho 0.1 m) 0.7 m ahead, turned 90 deg from the goal; IBVS with the current interaction matrix and true depths, k 1, kinematic camera body (10 ms period). It converges, but the camera first backs away along the optical axis (the image-straight feature paths shorten the square) before it comes back: a measurable retreat. The IBVS row of scripts/study_face.py uses these settings"
seed: 0
target: {type: polyhedron_face, feature_radius: 0.1, num_points: 4}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: kinematic, dt: 0.01, control_period_steps: 1}
controller:
  type: ibvs
  gains: {k: 1.0, interaction: current, depth: "true"}
initial:
  target_in_camera:
    position: [0.0, 0.0, 0.7]
    rotation: {axis: [0, 0, 1], angle_deg: 90}
goal:
  target_in_camera: {position: [0.0, 0.0, 0.7]}
duration_s: 20
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
