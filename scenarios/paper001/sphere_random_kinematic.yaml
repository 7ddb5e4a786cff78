name: paper001-sphere-random-kinematic
description: "Paper 001 Sec. V sweep (vsim sweep): exact marked sphere, kinematic law (42), random start 0.4-1.0 m away (any roll about the optical axis, tilt up to 25 deg) to a random goal 0.45-0.7 m away; these ranges keep every draw inside Y_safe (26) (theta 0.25 rad, lambda 0.04-0.27, epsilon 0.02), see tests/test_sphere_scenarios.py"
seed: 0
target: {type: marked_sphere, radius: 0.1, arrow_angle_deg: 34.4}
camera: {width: 640, height: 480, fovy_deg: 70}
sensing: {mode: analytic}
dynamics: {mode: kinematic, dt: 0.02, control_period_steps: 1}
controller:
  type: nf_sphere
  gains: {law: kinematic, K: 2.0, theta: 0.25, lambda_min: 0.04, lambda_max: 0.27, epsilon: 0.02}
initial:
  random: {distance: [0.4, 1.0], lateral_fraction: 0.2, tilt_deg: 25, roll_deg: [-180, 180], margin_px: 20}
goal:
  random: {distance: [0.45, 0.7], lateral_fraction: 0.1, tilt_deg: 10, roll_deg: [-20, 20], margin_px: 20}
duration_s: 25
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
