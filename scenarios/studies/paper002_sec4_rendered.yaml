# Paper 002 Sec. 4 as paper002_sec4.yaml, on the rendered MuJoCo image and the marker detector (12 mm markers,
# 1.3 px in radius at t0), kinematic plant, both conditions.
#
#     vsim sweep scenarios/studies/paper002_sec4_rendered.yaml
name: paper002_sec4_rendered
description: "Paper 002 Sec. 4, rendered camera, kinematic plant"
seed: 0
trials: 1
referee: {name: pyramid_checks}
bases: {ideal: ../paper002/cunha2011_sec4_ideal.yaml, noisy: ../paper002/cunha2011_sec4.yaml}
set: {sensing.mode: rendered}
report:
  rows: [base]
  counts: [converged, above_plane, all_in_image_after_t0, occluded, upper_lost]
  median: [final_position_error_m, final_rotation_error_deg, switch_time_s, min_origin_depth_m, min_height_m, theta_e0_deg]
