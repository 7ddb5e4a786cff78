name: mvtb-ibvs-4points
description: >-
  The Machine Vision Toolbox's 4-point IBVS example on vsim's damped camera body:
  CentralCamera.Default (f 8 mm, 10 um pixels, 1000x1000), mkgrid(2, side=0.5, pose=SE3.Tz(3)),
  camera start SE3(1, 1, -3) * SE3.Rz(0.6), goal 200 px around the principal point (1 m in front).
  The toolbox's lambda 0.08 per step is k 0.8/s at its 0.1 s step. scripts/bench.py times this case
  against the toolbox.
seed: 0
target: {type: polyhedron_face, feature_radius: 0.35355339059327373, half_x: 0.3, half_y: 0.3, depth: 0.1}
camera: {width: 1000, height: 1000, fx: 800, fy: 800, cx: 500, cy: 500}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: second_order, dt: 0.001, control_period_steps: 10}
controller: {type: ibvs, gains: {k: 0.8, interaction: current, depth: "true"}}
initial:
  target_in_camera:
    position: [-1.3899780883047, -0.2606931372742, 6.0]
    rotation: {axis: [0, 0, 1], angle_deg: -34.37746770784939}
goal:
  target_in_camera:
    position: [0.0, 0.0, 1.0]
duration_s: 20
success: {position_tol: 0.001, rotation_tol_deg: 0.1, hold_s: 0.2}
