name: paper000-fig2a-nf-damped
description: "Paper 000 Fig. 2a, second order: Appendix A's damped law u = -k D_q phi_bar - D qdot as a camera body wrench (k 4, b 2, b_angular 1.2) on the damped MuJoCo rigid body (1 kg, 0.01 kg m^2), the wrench held for a 2 ms control period, from the start and goal of fig2a_nf.yaml (study pair 13): it converges with every feature in view. Why 2 ms: the NF's stiffness in camera rotation grows as the goal nears the cone apex (q1* small), up to 276 rad/s for the study's goals (q1* >= 0.15 m); the loop linearized at the goal, with the wrench held one period, is unstable at 5 ms for 19 of the 200 study goals and at 4 ms for 8, stable for all at 3 ms (scripts/study_face.py --held-wrench); 2 ms leaves a factor 1.5. Starts nearer the apex than the study's q1 >= 0.05 m (e.g. fig5_nf.yaml's 0.02 m) need a shorter period still. The NF damped row of scripts/study_face.py uses these settings"
seed: 0
target: {type: polyhedron_face, feature_radius: 0.1, num_points: 4}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic, provide_pose: true}
dynamics: {mode: second_order, mass: 1.0, inertia: [0.01, 0.01, 0.01], linear_damping: 2.0, angular_damping: 0.02, dt: 0.001, control_period_steps: 2}
controller:
  type: nf_polyhedron
  gains: {law: damped, k: 4.0, b: 2.0, b_angular: 1.2}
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
