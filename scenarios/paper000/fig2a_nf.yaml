name: paper000-fig2a-nf
description: "Paper 000 Fig. 2a: the navigation function (7) with the kinematic law (8), qdot = -k D_q phi_bar, k 2, on a kinematic camera body (10 ms period), pose from the ideal sensor (c^-1). Start and goal are pair 13 of scripts/study_face.py (seed 0), both inside V' (face of four features on a 0.1 m circle, 640x480 camera, 45 deg vertical FOV, apex offset rho / sin 22.5 deg); from this start eq. (9) self-occludes (fig2b_image_potential.yaml) while the NF converges with every feature in view. The NF kinematic row of the study uses these settings, with the study's speed cap (controller.max_speed 0.5). No one pair of the study's 200 shows all three of Fig. 2's outcomes (python scripts/study_face.py --search fig2 --candidates 200 finds none): from this pair (10) does not stop in a local minimum but drives a feature into the image plane (diverged at 2.8 s), so Fig. 2c takes pair 199 (fig2c_*.yaml)."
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
    position: [0.102967, 0.046899, 1.122409]
    rotation: {quat_wxyz: [0.19878808, -0.5493761, -0.30867316, -0.75059315]}
goal:
  target_in_camera:
    position: [-0.068255, -0.00909, 0.607032]
    rotation: {quat_wxyz: [0.94150735, 0.04360383, -0.14240429, 0.30229727]}
duration_s: 20
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
termination: {stop_on_feature_loss: false}
