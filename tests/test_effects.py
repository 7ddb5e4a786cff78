"""vsim.sensing.effects: the camera's image from the ideal render (distortion, tone, noise) against OpenCV's
lens model and closed forms, and motion blur through the rendered sensor."""
import warnings

import cv2
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x
from vsim.camera import widest_distorted_radius
from vsim.sensing.effects import Distortion, ImageEffects, finish
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.scene import Scene
from vsim.sim.worlds import Worlds
from vsim.targets import PolyhedronFace

CAMERA = Camera(320, 240, 300.0, 310.0, 158.0, 121.0)
K1, K2 = -0.25, 0.08


def distort(pixels: np.ndarray, k1: float = K1, k2: float = K2) -> np.ndarray:
    """OpenCV's lens model (cv2.projectPoints) applied to ideal pixels (N, 2)."""
    normalized = cv2.undistortPoints(pixels.reshape(-1, 1, 2), CAMERA.K, None).reshape(-1, 2)
    rays = np.c_[normalized, np.ones(len(normalized))]
    image, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), CAMERA.K, np.array([k1, k2, 0.0, 0.0, 0.0]))
    return image.reshape(-1, 2)


def test_undistort_inverts_opencvs_lens_model():
    ideal = np.random.default_rng(0).uniform([10, 10], [310, 230], (50, 2))
    recovered = Distortion(CAMERA, K1, K2).undistort(distort(ideal))
    np.testing.assert_allclose(recovered, ideal, atol=1e-6)
    assert np.isnan(Distortion(CAMERA, K1, K2).undistort(np.full((2, 2), np.nan))).all()


@pytest.mark.parametrize("k1, k2", [(-0.9, 0.4), (-1.0, 0.5), (-0.8, 0.3)])
def test_undistort_converges_for_strong_barrel_lenses_over_the_whole_image(k1, k2):
    """Every pixel of a 640x480, 45 deg image undistorted and distorted again by OpenCV's model comes back
    (50 fixed-point iterations left 2.7-5.2 px in the corners for these lenses, which do not fold)."""
    camera = Camera.from_fovy(640, 480, np.radians(45.0))
    u, v = np.meshgrid(np.arange(0.0, 640.0, 4.0), np.arange(0.0, 480.0, 4.0))
    pixels = np.stack([u.ravel(), v.ravel()], axis=-1)
    lens = Distortion(camera, k1, k2)
    np.testing.assert_allclose(lens.distort(lens.undistort(pixels)), pixels, rtol=0, atol=1e-6)


def test_distort_is_the_radial_model_and_undistort_its_inverse():
    """r_d = r (1 + k1 r^2 + k2 r^4) in normalised coordinates, along the same direction from the principal point."""
    lens = Distortion(CAMERA, K1, K2)
    ideal = np.random.default_rng(1).uniform([10, 10], [310, 230], (50, 2))
    normalised = (ideal - [CAMERA.cx, CAMERA.cy]) / [CAMERA.fx, CAMERA.fy]
    r2 = (normalised**2).sum(axis=-1, keepdims=True)
    expected = normalised * (1.0 + K1 * r2 + K2 * r2**2) * [CAMERA.fx, CAMERA.fy] + [CAMERA.cx, CAMERA.cy]
    np.testing.assert_allclose(lens.distort(ideal), expected, atol=1e-9)
    np.testing.assert_allclose(lens.undistort(lens.distort(ideal)), ideal, atol=1e-6)
    with_missing = ideal[:3].copy()
    with_missing[1] = np.nan
    assert np.isnan(lens.distort(with_missing)[1]).all() and np.isfinite(lens.distort(with_missing)[[0, 2]]).all()


def test_the_distorted_image_shows_a_point_where_the_lens_puts_it():
    """A bright dot at an ideal pixel appears, in the distorted image, at OpenCV's distorted pixel: the last one
    lies beyond the sensor's pinhole image, up and left of its corner, where the barrel lens still sees it (the
    ideal image is rendered on the lens's canvas, which reaches that far)."""
    lens = Distortion(CAMERA, K1, K2)
    ideal = np.array([[60.0, 50.0], [270.0, 200.0], [150.0, 190.0], [-6.0, -5.0]])
    seen = distort(ideal)
    assert np.all((seen[-1] > 5.0) & (seen[-1] < CAMERA.size - 5.0))
    corner = np.array([CAMERA.cx - lens.canvas.cx, CAMERA.cy - lens.canvas.cy])  # the canvas's (0, 0), ideal pixels
    assert np.all(corner < -12.0) and lens.canvas.fx == CAMERA.fx and lens.canvas.fy == CAMERA.fy
    image = np.zeros((lens.canvas.height * 8, lens.canvas.width * 8), np.uint8)
    for u, v in ideal - corner:  # drawn 8x finer, with a 2 px radius (sub-pixel centre)
        cv2.circle(image, (int(round((u + 0.4375) * 8 * 16)), int(round((v + 0.4375) * 8 * 16))), 2 * 8 * 16, 255, -1, cv2.LINE_AA, shift=4)
    ideal_image = cv2.resize(image, (lens.canvas.width, lens.canvas.height), interpolation=cv2.INTER_AREA)
    distorted = lens.apply(ideal_image).astype(float)
    assert distorted.shape == (CAMERA.height, CAMERA.width)
    for expected in seen:
        u0, v0 = np.round(expected).astype(int)
        patch = distorted[v0 - 5 : v0 + 6, u0 - 5 : u0 + 6]
        rows, cols = np.mgrid[v0 - 5 : v0 + 6, u0 - 5 : u0 + 6]
        centroid = np.array([(cols * patch).sum(), (rows * patch).sum()]) / patch.sum()
        np.testing.assert_allclose(centroid, expected, atol=0.15)


def test_exposure_and_gamma_are_one_lookup_table():
    effects = ImageEffects(exposure=1.5, gamma=2.2)
    table = effects.tone_table()
    levels = np.arange(256)
    np.testing.assert_array_equal(table, np.round(255 * np.clip(1.5 * levels / 255, 0, 1) ** (1 / 2.2)))
    assert ImageEffects().tone_table() is None
    image = np.random.default_rng(1).integers(0, 256, (8, 8, 3), dtype=np.uint8)
    np.testing.assert_array_equal(finish(image, effects, None, None), table[image])


def test_noise_is_seeded_by_world_and_frame_and_has_its_standard_deviation():
    effects = ImageEffects(noise=4.0)
    flat = np.full((200, 200, 3), 128, np.uint8)
    first = finish(flat, effects, None, np.random.default_rng((7, 0)))
    again = finish(flat, effects, None, np.random.default_rng((7, 0)))
    other = finish(flat, effects, None, np.random.default_rng((7, 1)))
    assert np.array_equal(first, again) and not np.array_equal(first, other)
    assert first.astype(float).std() == pytest.approx(4.0, rel=0.03)


def measured_images(effects: ImageEffects, twist: np.ndarray) -> np.ndarray:
    """The rendered sensor's image of the face from one world moving with ``twist`` (camera frame)."""
    scene = Scene(PolyhedronFace(), CAMERA)
    worlds = Worlds(scene, 1)
    worlds.reset(Pose.stack([Pose(rot_x(0.1), [0.0, 0.0, 0.8])]))
    truth = worlds.truth(worlds.all)
    truth = truth._replace(twist=np.asarray(twist, dtype=float)[None])
    with RenderedSensor(worlds, CAMERA, effects=effects) as sensor:
        return sensor.image(truth, 0)


def test_motion_blur_averages_the_views_along_the_twist():
    still = measured_images(ImageEffects(), np.zeros(6))
    assert np.array_equal(measured_images(ImageEffects(exposure_time_s=0.02), np.zeros(6)), still)
    blurred = measured_images(ImageEffects(exposure_time_s=0.02, blur_samples=5), [0.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    changed = np.abs(blurred.astype(int) - still.astype(int)).max(axis=-1) > 40
    grey_levels = np.unique(cv2.cvtColor(blurred, cv2.COLOR_RGB2GRAY))
    assert changed.sum() > 200 and len(grey_levels) > len(np.unique(cv2.cvtColor(still, cv2.COLOR_RGB2GRAY)))


def test_a_barrel_lens_sees_tags_beyond_the_pinhole_image():
    """The face down and right, 0.5 m away, before a wide camera (fx 200 on 320x240) with k1 -0.3, k2 0.08: three
    of its tags reach beyond the sensor's pinhole image, but the lens bends all four into its picture, and the
    rendered sensor finds every feature where it projects (the sensor's own pinhole render, its border pixels
    repeated outward, showed one tag only)."""
    camera = Camera(320, 240, 200.0, 200.0, 160.0, 120.0)
    face, pose = PolyhedronFace(), Pose.stack([Pose(np.eye(3), [0.36, 0.27, 0.5])])
    corners = camera.project(pose.apply(face.tag_corners.reshape(-1, 3))).reshape(-1, 4, 2)
    assert np.count_nonzero((corners > camera.size).any(axis=(1, 2))) == 3
    worlds = Worlds(Scene(face, camera), 1)
    worlds.reset(pose)
    with RenderedSensor(worlds, camera, effects=ImageEffects(distortion=(-0.3, 0.08))) as sensor:
        measured = sensor.measure(worlds.truth(worlds.all))
    errors = np.linalg.norm(measured.pixels - camera.project(pose.apply(face.points)), axis=-1)
    assert np.all(errors < 3.0), errors  # 0.4-2.3 px measured


def test_a_lens_of_coefficients_too_small_to_divide_by_never_folds():
    """Old: np.roots divided by 5 k2 = 5e-310 (an overflow warning, then 'Array must not contain infs or NaNs' as the
    scenario's error); the slope's roots are found in the form that holds as k2 goes to 0."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert widest_distorted_radius(1e-310, 0.0) == widest_distorted_radius(0.0, 1e-310) == float("inf")
        assert widest_distorted_radius(-1e-310, 0.0) == float("inf")  # it turns back some 1e154 out: never in an image
        assert widest_distorted_radius(0.0, -1e-310) > 1e70
        assert widest_distorted_radius(-0.35, 0.0) == pytest.approx(2.0 / 3.0 / np.sqrt(1.05))  # r = 1/sqrt(1.05), r (1 - 0.35 r^2)


@pytest.mark.parametrize("k1, k2", [(-0.35, 0.0), (-0.5, 0.0), (-0.8, 0.2), (-0.2, -0.3)])
def test_the_widest_distorted_radius_is_where_the_sampled_lens_map_first_turns_back(k1, k2):
    r = np.linspace(0.0, 3.0, 300_001)
    distorted = r * (1.0 + k1 * r**2 + k2 * r**4)
    first_turn = np.flatnonzero(np.diff(distorted) < 0)[0]
    assert widest_distorted_radius(k1, k2) == pytest.approx(distorted[first_turn], abs=1e-6)


@pytest.mark.parametrize("k1, k2", [(0.3, 0.0), (-1.0, 1.0), (0.0, 0.0)])
def test_a_lens_map_that_never_turns_back_has_no_widest_radius(k1, k2):
    assert widest_distorted_radius(k1, k2) == float("inf")


@pytest.mark.parametrize("lens, seen", [("[0, 0]", [False, True, True, False]), ("[-0.25, 0.05]", [True, True, True, True])])
def test_the_truths_view_is_what_the_lens_shows(lens, seen):
    """A barrel lens brings features beyond the pinhole image into view: the true state says so (it judged the
    pinhole image: features_lost while the camera found every tag), and the rendered sensor finds what it says."""
    from vsim.run.runner import Simulation
    from vsim.run.scenario import load_scenario

    scenario = load_scenario("scenarios/quickstart.yaml", ["sensing.mode=rendered", "duration_s=0.1", f"sensing.distortion={lens}"])
    simulation = Simulation(scenario)
    try:
        simulation.worlds.reset(Pose.stack([Pose(np.eye(3), [0.52, 0.30, 1.0])]))
        simulation.sensor.reset()
        truth = simulation.worlds.truth(simulation.worlds.all)
        measured = simulation.sensor.measure(truth)
    finally:
        simulation.close()
    assert truth.view.visible[0].tolist() == seen and measured.visible[0].tolist() == seen


def test_a_start_the_lens_pushes_out_of_the_image_is_refused(tmp_path, capsys):
    from vsim.cli import main

    argv = ["run", "scenarios/quickstart.yaml", "--set", "sensing.mode=rendered", "--set", "sensing.distortion=[0.3, 0]",
            "--set", "initial.target_in_camera.position=[0.44, 0.0, 1.0]", "--set", "initial.target_in_camera.rotation.angle_deg=0",
            "--metrics", str(tmp_path / "m.json")]
    assert main(argv) == 2 and "features p0, p3 outside the image" in capsys.readouterr().err
    assert not (tmp_path / "m.json").exists()


def test_directions_beyond_where_the_lens_turns_back_are_not_in_view():
    """r (1 + k1 r^2) with k1 = -0.25 turns back at r = 1/sqrt(0.75) and comes back inside the image further out: a
    point 63 deg off the axis mapped to u = 248-384 and was 'in view' (never rendered)."""
    from vsim.camera import lens_turning_radius

    camera = Camera(640, 480, 579.4, 579.4, 320.0, 240.0, lens=(-0.25, 0.0))
    assert lens_turning_radius(-0.25, 0.0) == pytest.approx(1.0 / np.sqrt(0.75))
    ideal = camera.normalized_to_pixel(np.array([[0.5, 0.0], [1.1, 0.0], [2.0, 0.0]]))
    assert camera.in_image(ideal).tolist() == [True, False, False]
    assert np.isnan(camera.distort(ideal)[2]).all() and np.isfinite(camera.distort(ideal)[:2]).all()


def test_a_direction_beyond_the_lens_field_is_minus_infinity_from_the_border_not_nan():
    """Its margin was NaN, so a run's min FOV margin read NaN and its excursion 0 while the feature was out of view."""
    camera = Camera(640, 480, 579.4, 579.4, 320.0, 240.0, lens=(-0.25, 0.0))
    ideal = camera.normalized_to_pixel(np.array([[0.5, 0.0], [2.0, 0.0]]))
    margins = camera.border_margin(np.vstack([ideal, [[np.nan, np.nan]]]))
    assert np.isfinite(margins[0]) and margins[1] == -np.inf and np.isnan(margins[2])


def test_the_controllers_camera_is_a_pinhole_whatever_the_lens():
    """The rendered sensor hands the controller undistorted pixels: its estimate camera has no lens."""
    from vsim.run.runner import Simulation
    from vsim.run.scenario import load_scenario

    scenario = load_scenario("scenarios/quickstart.yaml", ["sensing.mode=rendered", "sensing.distortion=[-0.2, 0.05]"])
    simulation = Simulation(scenario)
    try:
        assert simulation.camera.lens == (-0.2, 0.05) and simulation.estimate.camera.lens == (0.0, 0.0)
    finally:
        simulation.close()
