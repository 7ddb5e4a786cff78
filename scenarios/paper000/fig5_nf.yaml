name: paper000-fig5-nf
description: "Paper 000 Fig. 4 (the NF side of Fig. 5): the navigation function (7) with the kinematic law (8), k 2, kinematic camera body (10 ms), pose from the ideal sensor, from the start and goal of fig5_image_potential.yaml: the face 2 cm from the cone apex, very close to the camera (depth 0.28 m, filling most of the image), to a goal 0.3 m from the apex on the other side of the FOV. Where (9) drives the face through the apex and out of the FOV, the NF stays in V' and converges in about 3 s with every feature in view"
seed: 0
target: {type: polyhedron_face, feature_radius: 0.1, num_points: 4}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: kinematic, dt: 0.01, control_period_steps: 1}
controller:
  type: nf_polyhedron
  gains: {law: kinematic, k: 2.0}
initial:
  target_in_camera:
    position: [0.007856, 0.0, 0.279705]
    rotation: {quat_wxyz: [0.89639934, -0.23375451, -0.08210068, -0.36754121]}
goal:
  target_in_camera:
    position: [-0.117841, 0.0, 0.5372]
    rotation: {quat_wxyz: [0.99417686, 0.0, -0.10776068, 0.0]}
duration_s: 20
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
termination: {stop_on_feature_loss: false}
