name: quickstart
description: IBVS on a four-point face, 60 deg about the optical axis plus a lateral offset, damped second-order camera body
seed: 0
target: {type: polyhedron_face, feature_radius: 0.1}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic}
dynamics: {mode: second_order, mass: 1.0, inertia: [0.01, 0.01, 0.01], linear_damping: 2.0, angular_damping: 0.02, dt: 0.001, control_period_steps: 10}
controller: {type: ibvs, gains: {k: 1.0}}
initial:
  target_in_camera:
    position: [0.1, -0.05, 1.2]
    rotation: {axis: [0, 0, 1], angle_deg: 60}
goal:
  target_in_camera:
    position: [0.0, 0.0, 0.8]
duration_s: 10
success: {position_tol: 0.001, rotation_tol_deg: 0.1, hold_s: 0.2}
