name: paper002-cunha2011-sec4-rendered
description: >-
  Paper 002 Sec. 4 (scenarios/paper002/cunha2011_sec4.yaml: the paper's start and goal, f/sx and f/sy 25%
  wrong, 10 frames/s) through the rendered camera: the printed tags (0.096 m) are found by OpenCV's ArUco
  detector and each vertex is read through its tag's homography. At the paper's start, 6.7 m away, the upper
  face is 26 px across on a 640x480 sensor and its tags 10 px: too few for any fiducial detector (a 4x4 tag's
  cells are 1.7 px). The same lens (8 mm) on a sensor three times finer (1920x1440, 3.67 x 3.33 um pixels,
  the same field of view) sees them from the start; the 3 px noise of the analytic study is 9 px here, the
  same angle. At the goal two of X2's tags (outside the frustum's foot) leave the image; the two others pick
  the homography's decomposition.
seed: 0
target: {type: truncated_pyramid, a1: 0.12, b1: 0.12, a2: 0.14, b2: 0.14, c: 0.04}
camera: {width: 1920, height: 1440, focal_mm: 8.0, pixel_mm: [0.0036666666666666666, 0.0033333333333333335], principal: [960.0, 720.0]}
estimate: {focal_error: 0.25}
sensing: {mode: rendered, rate_hz: 10, noise_px: 9.0, latency_frames: 0}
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
  require_all_visible: false  # x2_0 starts 8.2 px beyond the image's edge (this 1920x1440 sensor), x2_1 hidden by the body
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
