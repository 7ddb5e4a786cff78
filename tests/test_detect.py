"""The colour marker detector, on drawn images and on rendered frames (fixed poses, few of them)."""
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, rot_y, rot_z
from vsim.sensing.analytic import AnalyticSensor
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.scene import Scene
from vsim.sim.worlds import Worlds
from vsim.targets import MARKER_COLOURS, MarkedSphere, PointCloud, PolyhedronFace, TruncatedPyramid
from vsim.vision.detect import DetectorSettings, MarkerDetector, bow, hue_interval, hue_lookup

CAMERA = Camera.from_fovy(640, 480, np.deg2rad(45.0))
#: Eight colours that stay apart under the scene's lighting (see test_palette_*).
SAFE_COLOURS = np.array(
    [[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [255, 0, 255], [0, 255, 255], [255, 64, 0], [64, 0, 255]],
    dtype=np.uint8,
)


@dataclass(frozen=True)
class SafePyramid(TruncatedPyramid):
    """The truncated pyramid drawn with SAFE_COLOURS (independent of MARKER_COLOURS)."""

    @property
    def colours(self) -> np.ndarray:
        return SAFE_COLOURS


def draw_disc(image, centre, radius, colour, antialiased=False):
    shift = 8
    point = tuple(int(round(c * (1 << shift))) for c in centre)
    cv2.circle(image, point, int(round(radius * (1 << shift))), tuple(int(c) for c in colour), -1,
               cv2.LINE_AA if antialiased else cv2.LINE_8, shift)


def grey_image(width=320, height=240, level=40):
    return np.full((height, width, 3), level, dtype=np.uint8)


# -- colours -----------------------------------------------------------------------------------
def test_hue_interval_of_corner_colours_is_a_point_and_of_mixed_colours_widens_with_light():
    centre, half = hue_interval(np.array([255, 0, 0]), (1.4, 2.7))
    assert half == 0.0 and min(centre, 360 - centre) < 1.0
    centre, half = hue_interval(np.array([255, 64, 0]), (1.4, 2.7))
    assert 15.0 < centre < 45.0 and half > 5.0  # (255, 64, 0) x gain: green channel 93..169


def test_colours_that_light_makes_alike_are_never_told_apart():
    """(255, 128, 0) lit by 2x is (255, 255, 0): orange and yellow must both be 'indistinguishable'."""
    colours = np.array([[255, 0, 0], [255, 255, 0], [255, 128, 0]], dtype=np.uint8)
    _, distinguishable = hue_lookup(colours, DetectorSettings())
    assert distinguishable.tolist() == [True, False, False]
    image = grey_image()
    draw_disc(image, (100, 100), 8, (255, 255, 0))
    detection = MarkerDetector(colours).detect(image)
    assert detection.status == ("not_seen", "indistinguishable", "indistinguishable")
    assert not detection.visible.any() and np.isnan(detection.pixels).all()


def test_safe_palette_is_distinguishable():
    assert hue_lookup(SAFE_COLOURS, DetectorSettings())[1].all()


def test_palette_is_distinguishable_under_scene_lighting():
    assert hue_lookup(MARKER_COLOURS, DetectorSettings())[1].all()


# -- drawn images ------------------------------------------------------------------------------
def test_centroids_and_labels_of_drawn_discs():
    rng = np.random.default_rng(3)
    image = grey_image(640, 480)
    centres = np.column_stack([np.linspace(60, 580, 8) + rng.uniform(-0.5, 0.5, 8), rng.uniform(60, 420, 8)])
    for centre, colour in zip(centres, SAFE_COLOURS):
        draw_disc(image, centre, 9.0, colour)
    detection = MarkerDetector(SAFE_COLOURS).detect(image)
    assert detection.visible.all(), detection.status
    assert np.abs(detection.pixels - centres).max() < 0.15


def test_antialiased_discs_are_weighted_by_coverage():
    image = grey_image(320, 240, level=200)  # light grey body behind the markers
    centre = (150.3, 101.7)
    draw_disc(image, centre, 6.0, (0, 0, 255), antialiased=True)
    detection = MarkerDetector(SAFE_COLOURS[:3]).detect(image)
    assert detection.status[2] == "found"
    assert np.abs(detection.pixels[2] - centre).max() < 0.05


def test_missing_features_are_reported_not_invented():
    image = grey_image(320, 240)
    draw_disc(image, (3.0, 120.0), 8, SAFE_COLOURS[0])  # cut by the left border
    draw_disc(image, (100.0, 60.0), 1.5, SAFE_COLOURS[1])  # too small
    draw_disc(image, (150.0, 120.0), 6, SAFE_COLOURS[2])  # two blobs of one colour
    draw_disc(image, (250.0, 120.0), 6, SAFE_COLOURS[2])
    draw_disc(image, (200.0, 200.0), 6, SAFE_COLOURS[4])  # found
    detector = MarkerDetector(SAFE_COLOURS[:5], DetectorSettings(stride=1))
    detection = detector.detect(image)
    assert detection.status == ("border", "too_small", "ambiguous", "not_seen", "found")
    assert detection.visible.tolist() == [False, False, False, False, True]
    assert np.isnan(detection.pixels[:4]).all() and np.isfinite(detection.pixels[4]).all()


def test_a_marker_partly_behind_another_is_occluded_and_the_front_one_found():
    image = grey_image(320, 240)
    draw_disc(image, (150.0, 120.0), 10, SAFE_COLOURS[1])  # behind
    draw_disc(image, (163.0, 120.0), 8, SAFE_COLOURS[0])  # in front, bites into it
    detection = MarkerDetector(SAFE_COLOURS[:2]).detect(image)
    assert detection.status == ("found", "occluded")
    assert np.abs(detection.pixels[0] - (163.0, 120.0)).max() < 0.15


def test_small_touching_markers_the_smaller_blob_is_the_one_behind():
    """Markers a few pixels across: the common edge bows less than a pixel step, so the bow
    alone picks at random (bow_px 0); the area decides, as the front marker is whole."""
    settings, bow_only = DetectorSettings(stride=1, min_area=4), DetectorSettings(stride=1, min_area=4, bow_px=0.0)
    right = wrong = 0
    for dx in np.linspace(0.0, 0.9, 10):
        for dy in np.linspace(0.0, 0.9, 4):
            image = grey_image(80, 60)
            draw_disc(image, (30.0 + dx, 30.0 + dy), 3.0, SAFE_COLOURS[1])  # behind
            draw_disc(image, (34.5 + dx, 30.0 + dy), 3.0, SAFE_COLOURS[0])  # in front
            assert MarkerDetector(SAFE_COLOURS[:2], settings).detect(image).status == ("found", "occluded")
            by_bow = MarkerDetector(SAFE_COLOURS[:2], bow_only).detect(image).status
            right, wrong = right + (by_bow == ("found", "occluded")), wrong + (by_bow != ("found", "occluded"))
    assert wrong > 0  # the bow of a 3 px marker's edge is no evidence


def test_a_single_coloured_sample_in_the_coarse_pass_is_classified():
    """One chroma sample: OpenCV must not read the 1x1 sample image as a scalar."""
    image = grey_image(320, 240)
    image[120, 160] = SAFE_COLOURS[2]  # on the stride-2 grid, alone
    detection = MarkerDetector(SAFE_COLOURS[:3], DetectorSettings(stride=2, min_area=1, fragment_area=1)).detect(image)
    assert detection.status == ("not_seen", "not_seen", "found")
    assert np.allclose(detection.pixels[2], (160.0, 120.0))


def test_bow_sign_says_which_side_the_common_edge_bulges_into():
    angles = np.linspace(-0.6, 0.6, 9)
    arc = np.column_stack([10 * np.cos(angles), 10 * np.sin(angles)])  # part of a circle about 0
    assert bow(arc, (-5.0, 0.0)) < -0.3  # the arc bulges away from a blob centred inside it
    assert bow(arc, (20.0, 0.0)) > 0.3  # and into a blob beyond it


def test_empty_and_black_images_give_all_missing():
    detector = MarkerDetector(SAFE_COLOURS)
    for image in (np.zeros((240, 320, 3), np.uint8), grey_image()):
        detection = detector.detect(image)
        assert not detection.visible.any() and set(detection.status) == {"not_seen"}


def test_detector_rejects_non_rgb_input():
    with pytest.raises(ValueError, match="uint8 RGB"):
        MarkerDetector(SAFE_COLOURS).detect(np.zeros((10, 10), np.uint8))


# -- rendered frames ---------------------------------------------------------------------------
POSES = [
    Pose(np.eye(3), [0.0, 0.0, 0.8]),
    Pose(rot_x(0.35) @ rot_y(-0.25) @ rot_z(1.0), [0.06, -0.04, 0.9]),
    Pose(rot_y(0.45) @ rot_z(-2.0), [-0.08, 0.05, 1.1]),
]


def worlds_at(target, poses) -> Worlds:
    """A world per pose of a scene of ``target``, at rest."""
    worlds = Worlds(Scene(target, CAMERA), len(poses))
    worlds.reset(Pose.stack(poses))
    return worlds


@pytest.mark.parametrize(
    "target", [PolyhedronFace(), SafePyramid(), PointCloud(), MarkedSphere()], ids=lambda t: t.kind
)
def test_rendered_features_are_found_where_the_analytic_sensor_puts_them(target):
    worlds = worlds_at(target, POSES)
    state = worlds.truth(worlds.all)
    truth = AnalyticSensor(CAMERA, target).measure(state.target_in_camera, state.view, state.time, state.worlds)
    with RenderedSensor(worlds, CAMERA) as sensor:
        measured = sensor.measure(state)
    status = measured.extras["status"]
    radius_px = CAMERA.fx * target.marker_radius / state.view.depth
    must_find = truth.visible & (radius_px >= 4.0) & (status != "occluded")
    assert measured.visible[must_find].all(), status
    assert not (measured.visible & ~truth.visible).any()
    error = np.linalg.norm(measured.pixels - truth.pixels, axis=-1)[measured.visible]
    assert error.max() < 1.0, error
    # no false correspondence: each detection is nearest to its own feature
    distances = np.linalg.norm(measured.pixels[:, :, None] - truth.pixels[:, None], axis=-1)  # (n, detected, true)
    nearest = np.argmin(np.where(np.isnan(distances), np.inf, distances), axis=-1)
    features = np.broadcast_to(np.arange(target.num_features), nearest.shape)
    assert np.array_equal(nearest[measured.visible], features[measured.visible])


def test_no_target_in_view_gives_all_features_missing():
    worlds = worlds_at(PointCloud(), [Pose(rot_y(np.pi), [0.0, 0.0, -1.0])])  # the target behind the camera
    truth = worlds.truth(worlds.all)._replace(time=np.array([1.5]))
    with RenderedSensor(worlds, CAMERA) as sensor:
        measurement = sensor.measure(truth)
    assert measurement.time.tolist() == [1.5] and measurement.worlds.tolist() == [0]
    assert not measurement.visible.any() and np.isnan(measurement.pixels).all()
    assert set(measurement.extras["status"].ravel()) == {"not_seen"}


def test_rendered_sensor_measures_each_world_at_its_own_state_with_its_own_tracker():
    """Rows in any order and any subset of the worlds: each is the measurement of that world alone."""
    worlds = worlds_at(PolyhedronFace(), POSES)
    with RenderedSensor(worlds, CAMERA) as together, RenderedSensor(worlds, CAMERA) as alone:
        for order in ([0, 1, 2], [2, 0], [1, 2, 0]):
            rows = together.measure(worlds.truth(np.array(order)))
            assert rows.worlds.tolist() == order
            for row, world in enumerate(order):
                single = alone.measure(worlds.truth(np.array([world])))
                assert np.array_equal(rows.pixels[row], single.pixels[0], equal_nan=True)
                assert np.array_equal(rows.extras["area"][row], single.extras["area"][0])
        assert together.tracking(0).markers.searches == 1  # each world's markers tracked from its own last image
        together.reset([0])  # world 0 starts again with a search; world 1 keeps tracking
        together.measure(worlds.truth(np.array([0, 1])))
        assert (together.tracking(0).markers.frames, together.tracking(0).markers.searches) == (1, 1)
        assert (together.tracking(1).markers.frames, together.tracking(1).markers.searches) == (3, 1)
    assert not np.allclose(rows.pixels[0], rows.pixels[1], equal_nan=True)


def test_rendered_sensor_provides_the_pose_only_when_asked():
    worlds = worlds_at(PolyhedronFace(), POSES[1:])
    truth = worlds.truth(worlds.all)
    with RenderedSensor(worlds, CAMERA) as plain, RenderedSensor(worlds, CAMERA, provide_pose=True) as ideal:
        assert plain.measure(truth).target_in_camera is None
        pose = ideal.measure(truth).target_in_camera
    assert np.allclose(pose.matrix(), Pose.stack(POSES[1:]).matrix(), atol=1e-9)


def test_sample_keeps_every_stride_th_pixel_of_rgb_rgba_and_row_reversed_images():
    from vsim.vision.detect import sample

    rng = np.random.default_rng(4)
    rgba = rng.integers(0, 256, size=(37, 53, 4), dtype=np.uint8)
    rgb = np.ascontiguousarray(rgba[..., :3])
    for stride in (1, 2, 3, 4):
        expected = rgb[: 37 // stride * stride : stride, : 53 // stride * stride : stride]
        for image in (rgb, rgba, rgba[::-1][::-1], np.ascontiguousarray(rgba[::-1])[::-1], rgba[:, :, :3]):
            assert np.array_equal(sample(image, stride), expected)


@pytest.mark.parametrize("target", [PolyhedronFace(), TruncatedPyramid(), MarkedSphere()])
def test_detection_is_the_same_on_rgb_rgba_and_row_reversed_rgba_views(target):
    """The rendered sensor hands the detector an RGBA view of the GL buffer, rows reversed by
    strides: it must see exactly what it sees in the RGB copy."""
    worlds = worlds_at(target, [Pose(rot_x(0.15) @ rot_y(-0.1), [0.02, -0.03, 0.9])])
    worlds.load(0)
    with RenderedSensor(worlds, CAMERA, target) as sensor:
        frame = sensor.renderer.frame()
        rgb = np.ascontiguousarray(frame[..., :3])
        reference = sensor.detector.detect(rgb)
        assert reference.visible.sum() >= 2
        for image in (frame, np.ascontiguousarray(frame)):
            detection = sensor.detector.detect(image)
            assert detection.status == reference.status
            assert np.array_equal(detection.pixels, reference.pixels, equal_nan=True)
            assert np.array_equal(detection.area, reference.area)
