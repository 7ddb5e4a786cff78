name: benchmark-cloud-ibvs
description: "Benchmark base: IBVS (current interaction matrix, depths from the pose) on paper 001's six-point cloud (43), camera and kinematic plant of scenarios/paper001 (scripts/benchmark.py sets the start, goal and sensing of each cell)"
seed: 0
target: {type: point_cloud, delta_x: 0.5, delta_z: 0.5, scale: 0.1}
camera: {width: 640, height: 480, fovy_deg: 70}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: kinematic, dt: 0.02, control_period_steps: 1}
controller:
  type: ibvs
  gains: {k: 1.0, interaction: current, depth: "true"}
initial:
  target_in_camera:
    position: [0.0, 0.0, 0.5]
    rotation: {axis: [0, 0, 1], angle_deg: 90}
goal:
  target_in_camera: {position: [0.0, 0.0, 0.5]}
duration_s: 25
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.5}
termination: {stop_on_feature_loss: false, max_distance: 5.0}
