name: paper000-fig5-image-potential
description: "Paper 000 Fig. 5: the image potential (9) as the gradient law qdot = -k D_q phi_hat in the NF's chart and plant (k 20, kinematic, 10 ms, reprojected features), from a start very close to the camera: the face 2 cm from the cone apex (chart q = (0.02 m, 23.1 deg, 0, 28.6 deg, 0, 45 deg), depth 0.28 m, filling most of the image), to a goal 0.3 m from the apex on the other side of the FOV (q = (0.3 m, -23.1 deg, 0, 0, 0, 0)). Inside V' every rotation keeps the features in view; (9) leaves the FOV by leaving the admissible cone: near the apex the chart is polar, its radial gradient drives the face centre straight through the apex (q1 -> 0) toward the goal side and nearer the camera, and a feature leaves the image after 0.05 s; it ends outside V', 1.4 cm nearer the camera than the apex, 0.30 m and 64 deg from the goal, where the capped command alternates sign every step for the rest of the 30 s (and of 300 s): the explicit 10 ms step chatters across a slope of (9), not in a minimum of it; at dt 2 ms the run leaves the FOV the same way (margin -14.7 px) and V', then comes back and converges at 65.8 s (--set dynamics.dt=0.002 --set duration_s=90). Its twist is capped at 0.5 m/s (|v| + rho |w|: controller.max_speed, as in the study; a time reparametrization of the flow); without it the first explicit 10 ms step already jumps past the camera. fig5_nf.yaml converges from the same start. The paper's Fig. 5 also shows (9) self-occluding; from this start the face never turns away from the pinhole (self_occluded false): the FOV exit is reproduced; the stall only at this 10 ms step; the self-occlusion not."
seed: 0
target: {type: polyhedron_face, feature_radius: 0.1, num_points: 4}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: kinematic, dt: 0.01, control_period_steps: 1}
controller:
  type: image_potential
  gains: {law: kinematic, metric: chart, features: reprojected, depth: pose, k: 20.0}
  max_speed: 0.5
initial:
  target_in_camera:
    position: [0.007856, 0.0, 0.279705]
    rotation: {quat_wxyz: [0.89639934, -0.23375451, -0.08210068, -0.36754121]}
goal:
  target_in_camera:
    position: [-0.117841, 0.0, 0.5372]
    rotation: {quat_wxyz: [0.99417686, 0.0, -0.10776068, 0.0]}
duration_s: 30
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
termination: {stop_on_feature_loss: false}
