name: classical-ibvs-rot180
description: "Classical IBVS failure (Chaumette 1998): four-point face (rho 0.1 m) 0.7 m ahead, turned 180 deg about the optical axis from the goal; IBVS with the current interaction matrix and true depths, k 1, kinematic camera body (10 ms period). Each feature's error points through the image centre, so L^+ e is a pure translation along -z: the camera retreats along the optical axis without turning and never converges (here until the target is 20 m away, termination.max_distance: termination 'too_far', at 0.69 s; the continuous law reaches infinity in the finite time ln 2 / k = 0.69 s)"
seed: 0
target: {type: polyhedron_face, feature_radius: 0.1, num_points: 4}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: kinematic, dt: 0.01, control_period_steps: 1}
controller:
  type: ibvs
  gains: {k: 1.0, interaction: current, depth: "true"}
initial:
  target_in_camera:
    position: [0.0, 0.0, 0.7]
    rotation: {axis: [0, 0, 1], angle_deg: 180}
goal:
  target_in_camera: {position: [0.0, 0.0, 0.7]}
duration_s: 20
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
