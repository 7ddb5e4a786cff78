name: paper001-cloud-approximation-kinematic
description: "Paper 001 Sec. V: six-point cloud (43) with delta_x = delta_z = 0.5 read as a marked sphere through the approximation (38)-(41) (mark p1, arrow p2), kinematic law (42); 150 deg about the optical axis plus an offset, goal 0.5 m ahead inside Y_safe"
seed: 0
target: {type: point_cloud, delta_x: 0.5, delta_z: 0.5, scale: 0.1}
camera: {width: 640, height: 480, fovy_deg: 70}
sensing: {mode: analytic}
dynamics: {mode: kinematic, dt: 0.02, control_period_steps: 1}
controller:
  type: nf_sphere
  gains: {law: kinematic, measurement: approximation, K: 2.0, theta: 0.25, lambda_min: 0.04, lambda_max: 0.27, epsilon: 0.02}
initial:
  target_in_camera:
    position: [0.04, -0.03, 0.6]
    rotation: {axis: [0, 0, 1], angle_deg: 150}
goal:
  target_in_camera:
    position: [0.0, 0.0, 0.5]
duration_s: 25
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
