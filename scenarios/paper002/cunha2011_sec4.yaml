name: paper002-cunha2011-sec4
description: >-
  Paper 002 (Cunha, Silvestre, Hespanha, Aguiar 2011) Sec. 4: the two-stage law (15)-(17) with M (24)
  on the homography reconstruction of the truncated pyramid's upper face, from the paper's start
  (camera at ^I p(t0) = [-4.5 4.5 -3.8] m with attitude rot(2.71, [0.22 -0.39 0.89]), i.e.
  p_e(t0) = [-2.61 -1.90 5.71] m, theta_e(t0) = 159.5 deg, vsim.math.two_stage.paper_sec4_poses)
  to p* = [0.05 0.06 1] m, R* = rot(-0.4, [0.77 0.63 -0.1]); z_hat*(t0) = 1.5 m (z* = 1 m).
  The controller's f/sx and f/sy are 25% wrong, pixels carry 3 px Gaussian noise, 10 frames/s,
  kinematic camera as in the paper (dynamics.mode=second_order runs it through the plant's
  velocity loop). The noise floor at the goal is about 6 mm and 2.4 deg (seed 0, last 30 s: means
  5.7 mm and 2.4 deg, peaks 19 mm and 2.8 deg), so success is 2.5 cm and 5 deg held for 5 s.
  sensing.mode=rendered on this 640x480 sensor sees nothing at t0 (the printed tags are 10 px
  across, 1.7 px a cell: the camera never moves); cunha2011_sec4_rendered.yaml runs it through the
  rendered camera on a sensor three times finer. At t0 vsim sees 6 of the 8 points: x2_0 is 2.4 px above the image's edge (the paper's
  "close to the borders of the FOV") and x2_1 is hidden by the solid frustum (vsim's X2 lies
  behind the upper face, the paper's points are not occluded) until the camera has climbed
  above the side faces (~22 s): hence initial.require_all_visible false.
seed: 0
target: {type: truncated_pyramid, a1: 0.12, b1: 0.12, a2: 0.14, b2: 0.14, c: 0.04}
camera: {width: 640, height: 480, focal_mm: 8.0, pixel_mm: [0.011, 0.01], principal: [320.0, 240.0]}
estimate: {focal_error: 0.25}
sensing: {mode: analytic, rate_hz: 10, noise_px: 3.0, latency_frames: 0}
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
success: {position_tol: 0.025, rotation_tol_deg: 5.0, hold_s: 5.0}
termination: {stop_on_feature_loss: false, stop_on_convergence: false}
