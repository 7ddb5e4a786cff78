# Paper 002 (Cunha et al. 2011) Sec. 4 itself: the bundled scenarios (control period 0.02 s, the full 100 s),
# analytic sensing, on the kinematic plant (both conditions) and through the second-order plant's velocity
# loop (noisy). One trial each, seed 0. The columns show p_e(t0), theta_e(t0), the final errors, the stage
# switch time, the minimum depth, the camera's height above the feature plane and whether all 8 points stayed
# in the image (vsim/study/pyramid.py).
#
#     vsim sweep scenarios/studies/paper002_sec4.yaml
name: paper002_sec4
description: "Paper 002 Sec. 4: the bundled scenarios on the kinematic and the second-order plant"
seed: 0
trials: 1
referee: {name: pyramid_checks}
parts:
  - name: kinematic
    bases: {ideal: ../paper002/cunha2011_sec4_ideal.yaml, noisy: ../paper002/cunha2011_sec4.yaml}
  - name: second_order
    bases: {noisy: ../paper002/cunha2011_sec4.yaml}
    set: {dynamics.mode: second_order}
report:
  rows: [base, part]
  counts: [converged, above_plane, all_in_image_after_t0, occluded, upper_lost]
  median: [final_position_error_m, final_rotation_error_deg, switch_time_s, min_origin_depth_m, min_height_m, theta_e0_deg]
