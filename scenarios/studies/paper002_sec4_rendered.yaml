# Paper 002 Sec. 4, noisy condition (K 25% wrong, pixel noise, 10 frames/s), on the rendered MuJoCo image: the
# printed tags found by OpenCV's ArUco detector, on the same lens with a 3x finer sensor (1920x1440: at the
# paper's start, 6.7 m away, the tags are 10 px on 640x480; scenarios/paper002/cunha2011_sec4_rendered.yaml).
#
#     vsim sweep scenarios/studies/paper002_sec4_rendered.yaml
name: paper002_sec4_rendered
description: "Paper 002 Sec. 4, rendered camera, kinematic plant"
seed: 0
trials: 1
referee: {name: pyramid_checks}
bases: {noisy: ../paper002/cunha2011_sec4_rendered.yaml}
report:
  rows: [base]
  counts: [converged, above_plane, all_in_image_after_t0, occluded, upper_lost]
  median: [final_position_error_m, final_rotation_error_deg, switch_time_s, min_origin_depth_m, min_height_m, theta_e0_deg]
