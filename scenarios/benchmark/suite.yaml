# The standard visual-servoing test set of scripts/benchmark.py (issue 9).
#
# A cell is (target, controller, test, sensing): the controller's base scenario (paths under
# scenarios/) with the overrides below applied as `vsim run --set KEY=VALUE`, in this order:
# `common`, the target's `overrides`, the test's start and the target's goal, the sensing profile.
# `python scripts/benchmark.py --show CELL` prints the equivalent `vsim run` command of a cell, e.g.
#     python scripts/benchmark.py --show face/ibvs/roll_090/degraded
# Poses are the target frame in the camera frame (x right, y down, z forward), angles in degrees.
# A controller is `name: base.yaml`, or `name: {base: base.yaml, degraded: {KEY: VALUE}}` where the gains
# tuned for the base's sensing would make the sampled loop unstable at the degraded profile's 10 frames/s
# (a frame held 0.1 s against a stiff law: see the frame-hold notes in nf_polyhedron.py and nf_sphere.py);
# those overrides come last, and the tables say which cells use them.
# A test gives its start (and may give its own goal, else the target's); every start is the goal moved or turned; a start from which the target cannot be
# seen (fewer features in view than the scenario requires) is reported as "not in view", not run.

description: "the benchmark's test set (not a scenario): bases, starts, goals and sensing profiles of scripts/benchmark.py"

common:  # every cell: a run goes on after a feature leaves the image, so that the excursion and a recovery are measured
  termination.stop_on_feature_loss: false
  termination.max_distance: 5.0
  seed: 0

sensing:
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

families:  # table order and titles
  roll: rotation about the optical axis
  axial: pure translation along the optical axis
  tilt: "a far start turned about the camera's y axis, a close goal (naive PBVS leaves the image)"
  general: large rotation combined with a translation
  close: start very close to the camera

roll_deg: [30, 60, 90, 120, 150, 170, 180]  # family 'roll': the goal turned about the optical axis, tests roll_030 ...

targets:
  face:
    description: four coplanar points of paper 000's polyhedron face (fovy 45 deg)
    controllers:
      nf_kinematic: {base: paper000/fig2a_nf.yaml, degraded: {controller.gains.k: 1.0}}
      nf_damped: {base: paper000/fig2a_nf_damped.yaml, degraded: {controller.gains.k: 2.0, controller.gains.b: 2.0, controller.gains.b_angular: 5.0}}
      image_potential: {base: paper000/fig2b_image_potential.yaml, degraded: {controller.gains.k: 5.0}}
      image_potential_obstacle: paper000/fig2c_obstacle_potential.yaml
      ibvs: classical/ibvs_rot90.yaml
      pbvs: classical/pbvs_face.yaml
    overrides: {duration_s: 30}
    goal: {position: [0.0, 0.0, 0.7]}
    tests:
      approach: {family: axial, start: {position: [0.0, 0.0, 1.4]}}
      retreat: {family: axial, start: {position: [0.0, 0.0, 0.35]}}
      tilt_y: {family: tilt, start: {position: [0.0, 0.0, 1.5], rotation: {axis: [0, 1, 0], angle_deg: 75}}, goal: {position: [0.0, 0.0, 0.3]}}
      general: {family: general, start: {position: [0.12, -0.08, 1.1], rotation: {rpy_deg: [25, -20, 135]}}}
      close: {family: close, start: {position: [0.0, 0.0, 0.27], rotation: {axis: [0, 0, 1], angle_deg: 45}}}
  pyramid:
    description: eight corners of paper 002's truncated pyramid (8 mm lens, 640 x 480)
    controllers:
      two_stage: paper002/cunha2011_sec4_ideal.yaml
      ibvs: benchmark/pyramid_ibvs.yaml
      pbvs: benchmark/pyramid_pbvs.yaml
    overrides: {duration_s: 60, initial.require_all_visible: false}
    goal: {position: [0.0, 0.0, 1.0]}
    tests:
      approach: {family: axial, start: {position: [0.0, 0.0, 2.0]}}
      retreat: {family: axial, start: {position: [0.0, 0.0, 0.7]}}
      tilt_y: {family: tilt, start: {position: [0.0, 0.0, 2.2], rotation: {axis: [0, 1, 0], angle_deg: 50}}, goal: {position: [0.0, 0.0, 0.55]}}
      general: {family: general, start: {position: [0.15, -0.1, 1.6], rotation: {rpy_deg: [20, -15, 135]}}}
      close: {family: close, start: {position: [0.0, 0.0, 0.5], rotation: {axis: [0, 0, 1], angle_deg: 5}}}
  sphere:
    description: paper 001's marked sphere, radius 0.1 m (fovy 70 deg)
    controllers:
      nf_kinematic: paper001/sphere_roll170_kinematic.yaml
      nf_damped: {base: paper001/sphere_roll170_damped.yaml, degraded: {controller.gains.K: 1.0, controller.gains.B: 5.0, controller.gains.B_angular: 1.5}}
    overrides: {duration_s: 25}
    goal: {position: [0.0, 0.0, 0.5]}
    tests: &sphere_tests
      approach: {family: axial, start: {position: [0.0, 0.0, 1.0]}}
      retreat: {family: axial, start: {position: [0.0, 0.0, 0.4]}}
      tilt_y: {family: tilt, start: {position: [0.0, 0.0, 1.2], rotation: {axis: [0, 1, 0], angle_deg: 60}}, goal: {position: [0.0, 0.0, 0.45]}}
      general: {family: general, start: {position: [0.06, -0.04, 0.8], rotation: {rpy_deg: [20, -15, 135]}}}
      close: {family: close, start: {position: [0.0, 0.0, 0.38], rotation: {axis: [0, 0, 1], angle_deg: 45}}}
  cloud:
    description: paper 001's six-point cloud (43), delta_x = delta_z = 0.5, scale 0.1 m (fovy 70 deg)
    controllers:
      nf_approximation: paper001/cloud_approximation_kinematic.yaml
      nf_pnp: paper001/cloud_pnp_kinematic.yaml
      ibvs: benchmark/cloud_ibvs.yaml
      pbvs: benchmark/cloud_pbvs.yaml
    overrides: {duration_s: 25}
    goal: {position: [0.0, 0.0, 0.5]}
    tests: *sphere_tests
