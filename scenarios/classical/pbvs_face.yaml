name: classical-pbvs-face
description: "Classical PBVS on the four-point face (rho 0.1 m): pose from the ideal sensor (PnP without noise gives the same), t-theta.u error of the camera in the goal camera frame, k 1, kinematic camera body (10 ms period); start 1.0 m away, off-axis, tilted 25 deg and turned 60 deg about the optical axis, goal 0.6 m ahead. The camera goes on a straight line to the goal; nothing keeps the features in view in general. The PBVS row of scripts/study_face.py uses these settings"
seed: 0
target: {type: polyhedron_face, feature_radius: 0.1, num_points: 4}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: kinematic, dt: 0.01, control_period_steps: 1}
controller:
  type: pbvs
  gains: {law: kinematic, k: 1.0, error: camera}
initial:
  target_in_camera:
    position: [0.12, -0.06, 1.0]
    rotation: {rpy_deg: [25, 0, 60]}
goal:
  target_in_camera: {position: [0.0, 0.0, 0.6]}
duration_s: 20
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
