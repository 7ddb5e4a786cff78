name: paper000-fig2b-image-potential
description: "Paper 000 Fig. 2b: the image potential (9), sum ||y_i - y_i*||^2, as the gradient law qdot = -k D_q phi_hat in the same chart and plant as the NF (k 20, kinematic, 10 ms), its twist capped at 0.5 m/s (|v| + rho |w|: controller.max_speed, as in the study), features reprojected from the pose so the run goes on through occlusion (as in the paper). From the start and goal of fig2a_nf.yaml (study pair 13) the face turns away from the pinhole (T . r3 <= 0: self-occlusion, features hidden from 2.2 s to 6.0 s), then turns back and creeps toward the goal: at the 30 s limit it is 3.7 mm and 10.1 deg off, not converged; run on (--set duration_s=300) it converges at 70.0 s, where the paper's (9) never reaches the goal. The (9) row of scripts/study_face.py uses these settings. No one pair of the study's 200 shows all three of Fig. 2's outcomes (python scripts/study_face.py --search fig2 --candidates 200 finds none): from this pair (10) does not stop in a local minimum but drives a feature into the image plane (diverged at 2.8 s), so Fig. 2c takes pair 199 (fig2c_*.yaml)."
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
    position: [0.102967, 0.046899, 1.122409]
    rotation: {quat_wxyz: [0.19878808, -0.5493761, -0.30867316, -0.75059315]}
goal:
  target_in_camera:
    position: [-0.068255, -0.00909, 0.607032]
    rotation: {quat_wxyz: [0.94150735, 0.04360383, -0.14240429, 0.30229727]}
duration_s: 30
success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.2}
termination: {stop_on_feature_loss: false}
