# Paper 001 (Cowan & Chang) Sec. V on vsim's runner: random trials of the nf_sphere controller inside Y_safe.
#
#     vsim sweep scenarios/studies/paper001_sphere.yaml                    # 50 trials a kinematic row, 30 a damped one
#     vsim sweep scenarios/studies/paper001_sphere.yaml --trials 3         # one trial of each kind per row
#
# Rows: {exact marked sphere, point cloud read through (38)-(41), point cloud read through its PnP pose} x
# {kinematic law (42) on the kinematic plant, damped law on the damped MuJoCo camera body} x {rho true, x 0.5,
# x 2}. Gains and plants are those of the bundled sphere_roll170_{kinematic,damped}.yaml. Each trial runs 25 s,
# stopping once converged (at its own tolerance: the referee stops it, so the scenario does not). Starts and
# goals: vsim/study/sphere.py (40% uniform in the model space Z, 30% near the boundary of Y_safe, 30% the goal
# turned 135-180 deg about the optical axis; every tenth cloud is the paper's planar one, the others draw their
# own geometry: the target given below for the clouds is replaced by each trial's).
#
# The damped law's stiffness in depth scales as lambda^4 / (rho_est rho) (J's v columns carry lambda^2 / rho), so
# one (K, B) must serve goals ~600 times apart in stiffness: the far ones (lambda* ~ 0.05) need K / B large to
# converge within 25 s, the near ones a short wrench hold (a zero-order hold of T acts as a negative damping of
# about k T / 2). K 8, B 2 at a 1 ms control period does both; K 4, B 4 at 2 ms missed the 25 s on a far goal
# with rho x2, K 8, B 2 at 2 ms left Y_safe on a near goal with rho x0.5.
name: paper001_sphere
description: "Paper 001 Sec. V: nf_sphere from random starts inside Y_safe; sphere and cloud, kinematic and damped, rho estimate x1, x0.5, x2"
seed: 0
sampler: {name: sphere_safe_set}
referee: {name: sphere_safe_set, position_tol_fraction: 0.01}   # success: 1% of the goal distance, 1 deg, held 0.2 s
set:
  termination.stop_on_convergence: false
grid:
  target:
    sphere: {target: {type: marked_sphere, radius: 0.1, arrow_angle_deg: 34.4}}
    cloud_approximation: {target: {type: point_cloud}, controller.gains.measurement: approximation}
    cloud_pnp: {target: {type: point_cloud}, controller.gains.measurement: pnp}
  estimate.rho_scale: [1.0, 0.5, 2.0]
parts:
  - name: kinematic
    bases: {nf_kinematic: ../paper001/sphere_roll170_kinematic.yaml}
    trials: 50
  - name: damped
    bases: {nf_damped: ../paper001/sphere_roll170_damped.yaml}
    trials: 30
report:
  rows: [target, part, estimate.rho_scale]
