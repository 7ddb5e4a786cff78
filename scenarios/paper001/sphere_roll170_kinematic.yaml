name: paper001-sphere-roll170-kinematic
description: "Paper 001: exact marked sphere (rho 0.1 m), 170 deg about the optical axis, kinematic NF law (42) with K 2, the camera body following the commanded twist exactly (SE(3) exponential, 20 ms control period); goal 0.5 m ahead (lambda* = 0.2) inside Y_safe (theta 0.25 rad, lambda 0.04-0.27)"
seed: 0
target: {type: marked_sphere, radius: 0.1, arrow_angle_deg: 34.4}
camera: {width: 640, height: 480, fovy_deg: 70}
sensing: {mode: analytic}
dynamics: {mode: kinematic, dt: 0.02, control_period_steps: 1}
controller:
  type: nf_sphere
  gains: {law: kinematic, K: 2.0, theta: 0.25, lambda_min: 0.04, lambda_max: 0.27, epsilon: 0.02}
initial:
  target_in_camera:
    position: [0.04, -0.03, 0.6]
    rotation: {axis: [0, 0, 1], angle_deg: 170}
goal:
  target_in_camera:
    position: [0.0, 0.0, 0.5]
duration_s: 25
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
