# Paper 002 (Cunha et al. 2011) on vsim's runner: the two-stage law from random starts in and around the set J.
#
#     vsim sweep scenarios/studies/paper002_pyramid.yaml                   # 100 starts a set, both conditions
#
# Controller two_stage_homography (kinematic law (15)-(17), M (24), adaptive z*), truncated pyramid, camera
# and gains of Sec. 4, goal p* = [0.05 0.06 1], R* = rot(-0.4, [0.77 0.63 -0.1]), z_hat*(t0) = 1.5 (z* = 1),
# kinematic plant. Two conditions: ideal (exact K, noise-free pixels) and noisy (f/sx, f/sy 25% wrong, 3 px
# noise); both take 10 frames/s. Trial i uses the same start in both conditions (and a noise seed of its own).
# Runs last up to 300 s, stop once converged (the condition's tolerances), and take one control step per frame
# (0.1 s: exact for the kinematic plant, whose command the controller holds between frames). Starts, sets and
# the checks of each run: vsim/study/pyramid.py.
name: paper002_pyramid
description: "Paper 002: two_stage_homography from random starts in the set J and in view, ideal and noisy"
seed: 0
trials: 100
bases:
  ideal: ../paper002/cunha2011_sec4_ideal.yaml
  noisy: ../paper002/cunha2011_sec4.yaml
set:
  dynamics.dt: 0.1
  dynamics.control_period_steps: 1
  duration_s: 300
  termination.stop_on_convergence: true
grid:
  set:
    J: {sampler.set: J}
    in_view: {sampler.set: in_view}
sampler: {name: pyramid_starts, distance_m: [1.5, 7.5], margin_px: 5.0}
referee: {name: pyramid_checks}
report:
  rows: [set, base]
