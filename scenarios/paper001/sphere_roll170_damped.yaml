name: paper001-sphere-roll170-damped
description: "Paper 001: exact marked sphere (rho 0.1 m), 170 deg about the optical axis, damped NF law (eq. 24 + damping) driving the MuJoCo camera body (1 kg, 0.01 kg m^2) by a wrench updated every 1 ms (K 8, B 2, B_angular 1.5; the hold must stay short: near, stiff goals go unstable under a long one); goal 0.5 m ahead (lambda* = 0.2) inside Y_safe (theta 0.25 rad, lambda 0.04-0.27)"
seed: 0
target: {type: marked_sphere, radius: 0.1, arrow_angle_deg: 34.4}
camera: {width: 640, height: 480, fovy_deg: 70}
sensing: {mode: analytic}
dynamics: {mode: second_order, mass: 1.0, inertia: [0.01, 0.01, 0.01], linear_damping: 2.0, angular_damping: 0.02, dt: 0.001, control_period_steps: 1}
controller:
  type: nf_sphere
  gains: {law: damped, K: 8.0, B: 2.0, B_angular: 1.5, theta: 0.25, lambda_min: 0.04, lambda_max: 0.27, epsilon: 0.02}
initial:
  target_in_camera:
    position: [0.04, -0.03, 0.6]
    rotation: {axis: [0, 0, 1], angle_deg: 170}
goal:
  target_in_camera:
    position: [0.0, 0.0, 0.5]
duration_s: 25
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
