name: benchmark-pyramid-pbvs
description: "Benchmark base: PBVS (camera-frame t-theta.u error, pose from the sensor or PnP) on the truncated pyramid's 8 corners, camera and kinematic plant of paper 002 Sec. 4 (scripts/benchmark.py sets the start, goal and sensing of each cell)"
seed: 0
target: {type: truncated_pyramid, a1: 0.12, b1: 0.12, a2: 0.14, b2: 0.14, c: 0.04}
camera: {width: 640, height: 480, focal_mm: 8.0, pixel_mm: [0.011, 0.01], principal: [320.0, 240.0]}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: kinematic, dt: 0.01, control_period_steps: 2}
controller:
  type: pbvs
  gains: {law: kinematic, k: 1.0, error: camera}
initial:
  require_all_visible: false
  target_in_camera:
    position: [0.0, 0.0, 1.0]
    rotation: {axis: [0, 0, 1], angle_deg: 90}
goal:
  target_in_camera: {position: [0.0, 0.0, 1.0]}
duration_s: 60
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.5}
termination: {stop_on_feature_loss: false, max_distance: 5.0}
