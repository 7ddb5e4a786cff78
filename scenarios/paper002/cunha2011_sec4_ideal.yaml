name: paper002-cunha2011-sec4-ideal
description: >-
  Paper 002 Sec. 4 without its errors: the same start, goal, gains, camera and 10 frames/s as
  cunha2011_sec4.yaml, but exact intrinsics (focal_error 0) and noise-free pixels. The law then
  converges to the goal itself: success is 1 mm and 0.1 deg held for 1 s (reached at ~68 s).
  Through the rendered camera (cunha2011_sec4_rendered.yaml's 1920x1440 sensor with focal_error 0 and
  noise_px 0; this 640x480 one sees no tag at t0) it meets them too, from 71.0 s (0.044 mm and 0.038
  deg at 100 s; 2026-12-25).
  As in cunha2011_sec4.yaml, 6 of the 8 points are seen at t0 (x2_0 2.4 px beyond the image's edge,
  x2_1 hidden by the body until ~19 s): hence initial.require_all_visible false.
seed: 0
target: {type: truncated_pyramid, a1: 0.12, b1: 0.12, a2: 0.14, b2: 0.14, c: 0.04}
camera: {width: 640, height: 480, focal_mm: 8.0, pixel_mm: [0.011, 0.01], principal: [320.0, 240.0]}
estimate: {focal_error: 0.0}
sensing: {mode: analytic, rate_hz: 10, noise_px: 0.0, latency_frames: 0}
dynamics: {mode: kinematic, dt: 0.01, control_period_steps: 2}
controller:
  type: two_stage_homography
  gains:
    k1: 0.5
    k2: 1.0
    k3: 0.1
    k4: 0.1
    kz: 1.0
    lambda1: 0.8
    lambda2: 0.78
    lambda3: 0.75
    gamma: 0.1
    z_star_initial: 1.5
initial:
  require_all_visible: false  # x2_0 starts 2.4 px beyond the image's edge, x2_1 hidden by the body
  target_in_camera:
    position: [-2.5552444686215217, -1.83716567369365, 6.7108530004002365]
    rotation: {quat_wxyz: [0.21412535305356747, -0.21569692238675406, 0.3823718169583368, -0.8725920951100508]}
goal:
  target_in_camera:
    position: [0.05, 0.06, 1.0]
    rotation: {quat_wxyz: [0.9800665778412417, -0.15299068454568165, -0.12517419644646682, 0.019868920070867747]}
duration_s: 100
success: {position_tol: 0.001, rotation_tol_deg: 0.1, hold_s: 1.0}
termination: {stop_on_feature_loss: false, stop_on_convergence: false}
