name: sweep-face-ibvs
description: IBVS from random starts to random goals on a four-point face (for vsim sweep)
seed: 0
target: {type: polyhedron_face}
camera: {width: 640, height: 480, fovy_deg: 45}
sensing: {mode: analytic}
dynamics: {mode: second_order}
controller: {type: ibvs, gains: {k: 1.0}}
initial:
  random: {distance: [0.8, 1.4], lateral_fraction: 0.4, tilt_deg: 25, roll_deg: [-90, 90], margin_px: 30}
goal:
  random: {distance: [0.7, 1.0], lateral_fraction: 0.2, tilt_deg: 10, roll_deg: [-10, 10], margin_px: 60}
duration_s: 10
success: {position_tol: 0.002, rotation_tol_deg: 0.2, hold_s: 0.2}
