# The scenario of the Gymnasium env vsim/ServoSphere-v0: the env loads this file
# (vsim/envs/scenarios.py). Views stay inside the reference controller's safe set: the centre within
# 0.21 rad of the optical axis (the starts reach 0.204), projected radius 0.04..0.18 (the goals, 0.56 m and
# farther, reach 0.179), which fits this 45 deg camera (paper 001 Fig. 2: lambda_max <= sin(22.5 deg - theta) = 0.182).
name: env_sphere
description: "Gymnasium env: marked sphere, random views inside nf_sphere's safe set, wrench-driven camera body"
seed: 0
camera: {width: 640, height: 480, fovy_deg: 45.0}
sensing: {mode: analytic}
dynamics: {mode: second_order, mass: 1.0, inertia: [0.01, 0.01, 0.01], linear_damping: 2.0, angular_damping: 0.02, dt: 0.025, control_period_steps: 2, velocity_loop_gain: 20.0}
duration_s: 10.0
success: {position_tol: 0.01, rotation_tol_deg: 1.0, hold_s: 0.25}
termination: {stop_on_feature_loss: true, stop_on_convergence: true, max_distance: 5.0}
target: {type: marked_sphere, radius: 0.1, arrow_angle_deg: 34.4}
controller: {type: nf_sphere, gains: {K: 1.0, theta: 0.21, lambda_max: 0.18}}
initial:
  random: {distance: [0.6, 1.2], lateral_fraction: 0.3, tilt_deg: 25.0, roll_deg: [-90.0, 90.0], margin_px: 40.0}
goal:
  random: {distance: [0.56, 0.8], lateral_fraction: 0.2, tilt_deg: 10.0, roll_deg: [-20.0, 20.0], margin_px: 60.0}
