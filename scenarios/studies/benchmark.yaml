# The standard visual-servoing benchmark (issue 9) as a study: every controller that fits a target, on rotations
# about the optical axis, translations along it, a far tilted start with a close goal, a general motion and a very
# close start, each under ideal and degraded sensing. A condition (a cell) is the controller's base scenario with
# the overrides below, exactly what `vsim run BASE --set KEY=VALUE ...` loads (`python scripts/benchmark.py --show
# CELL` prints that command); its id is target/controller/test/sensing, e.g. face/ibvs/roll_090/degraded.
#
#     vsim sweep scenarios/studies/benchmark.yaml --out runs/benchmark/cells
#     vsim sweep scenarios/studies/benchmark.yaml --only 'face/ibvs/*'
#
# Overrides apply in this order: `set` (every cell), the target's `set` (its duration, its goal), the test (its
# start, and its own goal where it has one), the sensing profile, and last the controller's own retuning for a
# profile (`levels`: gains tuned for the base's sensing would make the sampled loop unstable at the degraded
# profile's 10 frames/s, a frame held 0.1 s against a stiff law: see the frame-hold notes in nf_polyhedron.py and
# nf_sphere.py). Poses are the target frame in the camera frame (x right, y down, z forward), angles in degrees.
# The cells of one controller and profile differ only in start and goal: they run as one simulation.
name: benchmark
description: "the standard test set: every controller on rotations, axial moves, a tilted start, a general move and a close start, ideal and degraded sensing"
seed: 0
trials: 1
referee: {name: benchmark}
report:
  rows: [part, base, sensing]
  tally: [outcome]
  median: [time_to_converge_s]

definitions:
  sensing: &sensing
    ideal:  # exact projection at every control step, exact intrinsics; pose-based laws get the sensor's pose if their base asks for it
      sensing.rate_hz: null
      sensing.noise_px: 0.0
      sensing.latency_frames: 0
      estimate.focal_error: 0.0
      success: {position_tol: 0.005, rotation_tol_deg: 1.0, hold_s: 0.5}
    degraded:  # 3 px Gaussian pixel noise, f/sx and f/sy 25% wrong in the controller, 10 frames/s; poses from PnP on those pixels
      sensing.rate_hz: 10
      sensing.noise_px: 3.0
      sensing.latency_frames: 0
      sensing.provide_pose: false
      estimate.focal_error: 0.25
      success: {position_tol: 0.025, rotation_tol_deg: 5.0, hold_s: 1.0}
  families:  # the `family` column of each test, in table order
    roll: rotation about the optical axis
    axial: pure translation along the optical axis
    tilt: a far start turned about the camera's y axis, a close goal (naive PBVS leaves the image)
    general: large rotation combined with a translation
    close: start very close to the camera
set:  # every cell: a run goes on after a feature leaves the image, so that the excursion and a recovery are measured
  termination.stop_on_feature_loss: false
  termination.max_distance: 5.0
parts:
  - name: face  # four coplanar points of paper 000's polyhedron face (fovy 45 deg)
    bases:
      nf_kinematic: {scenario: ../paper000/fig2a_nf.yaml, levels: {degraded: {controller.gains.k: 1.0}}}
      nf_damped: {scenario: ../paper000/fig2a_nf_damped.yaml, levels: {degraded: {controller.gains.k: 2.0, controller.gains.b: 2.0, controller.gains.b_angular: 5.0}}}
      image_potential: {scenario: ../paper000/fig2b_image_potential.yaml, levels: {degraded: {controller.gains.k: 5.0}}}
      image_potential_obstacle: ../paper000/fig2c_obstacle_potential.yaml
      ibvs: ../classical/ibvs_rot90.yaml
      pbvs: ../classical/pbvs_face.yaml
    set:
      duration_s: 30
      goal.target_in_camera: {position: [0.0, 0.0, 0.7]}
      controller.max_speed: null  # the laws as they are (the Fig. 2b, 2c and 5 scenarios cap (9) and (10) at 0.5 m/s)
    grid:
      test: &face_tests
        roll_030: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.7], rotation: {axis: [0, 0, 1], angle_deg: 30}}}, columns: {family: roll}}
        roll_060: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.7], rotation: {axis: [0, 0, 1], angle_deg: 60}}}, columns: {family: roll}}
        roll_090: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.7], rotation: {axis: [0, 0, 1], angle_deg: 90}}}, columns: {family: roll}}
        roll_120: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.7], rotation: {axis: [0, 0, 1], angle_deg: 120}}}, columns: {family: roll}}
        roll_150: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.7], rotation: {axis: [0, 0, 1], angle_deg: 150}}}, columns: {family: roll}}
        roll_170: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.7], rotation: {axis: [0, 0, 1], angle_deg: 170}}}, columns: {family: roll}}
        roll_180: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.7], rotation: {axis: [0, 0, 1], angle_deg: 180}}}, columns: {family: roll}}
        approach: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.4]}}, columns: {family: axial}}
        retreat: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.35]}}, columns: {family: axial}}
        tilt_y: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.5], rotation: {axis: [0, 1, 0], angle_deg: 75}}, goal.target_in_camera: {position: [0.0, 0.0, 0.3]}}, columns: {family: tilt}}
        general: {set: {initial.target_in_camera: {position: [0.12, -0.08, 1.1], rotation: {rpy_deg: [25, -20, 135]}}}, columns: {family: general}}
        close: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.27], rotation: {axis: [0, 0, 1], angle_deg: 45}}}, columns: {family: close}}
      sensing: *sensing
  - name: pyramid  # eight corners of paper 002's truncated pyramid (8 mm lens, 640 x 480)
    bases:
      two_stage: ../paper002/cunha2011_sec4_ideal.yaml
      ibvs: ../benchmark/pyramid_ibvs.yaml
      pbvs: ../benchmark/pyramid_pbvs.yaml
    set:
      duration_s: 60
      initial.require_all_visible: false
      goal.target_in_camera: {position: [0.0, 0.0, 1.0]}
    grid:
      test: &pyramid_tests
        roll_030: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.0], rotation: {axis: [0, 0, 1], angle_deg: 30}}}, columns: {family: roll}}
        roll_060: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.0], rotation: {axis: [0, 0, 1], angle_deg: 60}}}, columns: {family: roll}}
        roll_090: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.0], rotation: {axis: [0, 0, 1], angle_deg: 90}}}, columns: {family: roll}}
        roll_120: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.0], rotation: {axis: [0, 0, 1], angle_deg: 120}}}, columns: {family: roll}}
        roll_150: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.0], rotation: {axis: [0, 0, 1], angle_deg: 150}}}, columns: {family: roll}}
        roll_170: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.0], rotation: {axis: [0, 0, 1], angle_deg: 170}}}, columns: {family: roll}}
        roll_180: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.0], rotation: {axis: [0, 0, 1], angle_deg: 180}}}, columns: {family: roll}}
        approach: {set: {initial.target_in_camera: {position: [0.0, 0.0, 2.0]}}, columns: {family: axial}}
        retreat: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.7]}}, columns: {family: axial}}
        tilt_y: {set: {initial.target_in_camera: {position: [0.0, 0.0, 2.2], rotation: {axis: [0, 1, 0], angle_deg: 50}}, goal.target_in_camera: {position: [0.0, 0.0, 0.55]}}, columns: {family: tilt}}
        general: {set: {initial.target_in_camera: {position: [0.15, -0.1, 1.6], rotation: {rpy_deg: [20, -15, 135]}}}, columns: {family: general}}
        close: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.5], rotation: {axis: [0, 0, 1], angle_deg: 5}}}, columns: {family: close}}
      sensing: *sensing
  - name: sphere  # paper 001's marked sphere, radius 0.1 m (fovy 70 deg)
    bases:
      nf_kinematic: ../paper001/sphere_roll170_kinematic.yaml
      nf_damped: {scenario: ../paper001/sphere_roll170_damped.yaml, levels: {degraded: {controller.gains.K: 1.0, controller.gains.B: 5.0, controller.gains.B_angular: 1.5}}}
    set:
      duration_s: 25
      goal.target_in_camera: {position: [0.0, 0.0, 0.5]}
    grid:
      test: &sphere_tests
        roll_030: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.5], rotation: {axis: [0, 0, 1], angle_deg: 30}}}, columns: {family: roll}}
        roll_060: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.5], rotation: {axis: [0, 0, 1], angle_deg: 60}}}, columns: {family: roll}}
        roll_090: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.5], rotation: {axis: [0, 0, 1], angle_deg: 90}}}, columns: {family: roll}}
        roll_120: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.5], rotation: {axis: [0, 0, 1], angle_deg: 120}}}, columns: {family: roll}}
        roll_150: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.5], rotation: {axis: [0, 0, 1], angle_deg: 150}}}, columns: {family: roll}}
        roll_170: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.5], rotation: {axis: [0, 0, 1], angle_deg: 170}}}, columns: {family: roll}}
        roll_180: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.5], rotation: {axis: [0, 0, 1], angle_deg: 180}}}, columns: {family: roll}}
        approach: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.0]}}, columns: {family: axial}}
        retreat: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.4]}}, columns: {family: axial}}
        tilt_y: {set: {initial.target_in_camera: {position: [0.0, 0.0, 1.2], rotation: {axis: [0, 1, 0], angle_deg: 60}}, goal.target_in_camera: {position: [0.0, 0.0, 0.45]}}, columns: {family: tilt}}
        general: {set: {initial.target_in_camera: {position: [0.06, -0.04, 0.8], rotation: {rpy_deg: [20, -15, 135]}}}, columns: {family: general}}
        close: {set: {initial.target_in_camera: {position: [0.0, 0.0, 0.38], rotation: {axis: [0, 0, 1], angle_deg: 45}}}, columns: {family: close}}
      sensing: *sensing
  - name: cloud  # paper 001's six-point cloud (43), delta_x = delta_z = 0.5, scale 0.1 m (fovy 70 deg)
    bases:
      nf_approximation: ../paper001/cloud_approximation_kinematic.yaml
      nf_pnp: ../paper001/cloud_pnp_kinematic.yaml
      ibvs: ../benchmark/cloud_ibvs.yaml
      pbvs: ../benchmark/cloud_pbvs.yaml
    set:
      duration_s: 25
      goal.target_in_camera: {position: [0.0, 0.0, 0.5]}
    grid:
      test: *sphere_tests
      sensing: *sensing
