# Paper 001 Sec. V as paper001_sphere.yaml, exact-sphere rows only, measured from the rendered MuJoCo eye image
# (marker detection and the outline fit of vsim.vision.sphere_fit) instead of the exact c(H), a frame every
# control step as in the analytic rows (a longer hold of y destabilises the damped law at near, stiff goals: at
# a 5 ms hold a quarter of the rho x0.5 trials left Y_safe). One simulation per trial.
#
#     vsim sweep scenarios/studies/paper001_sphere_rendered.yaml          # 10 trials a kinematic row, 5 a damped one
name: paper001_sphere_rendered
description: "Paper 001 Sec. V, rendered camera: nf_sphere on the marked sphere from random starts inside Y_safe"
seed: 0
sampler: {name: sphere_safe_set}
referee: {name: sphere_safe_set, position_tol_fraction: 0.01}
set:
  termination.stop_on_convergence: false
  sensing.mode: rendered
grid:
  target:
    sphere: {target: {type: marked_sphere, radius: 0.1, arrow_angle_deg: 34.4}}
  estimate.rho_scale: [1.0, 0.5, 2.0]
parts:
  - name: kinematic
    bases: {nf_kinematic: ../paper001/sphere_roll170_kinematic.yaml}
    trials: 10
  - name: damped
    bases: {nf_damped: ../paper001/sphere_roll170_damped.yaml}
    trials: 5
report:
  rows: [target, part, estimate.rho_scale]
