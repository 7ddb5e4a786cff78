"""Frame-to-frame tracking of markers and of the sphere's outline, and the tables and kernels behind
the detector: each must give what a search of the whole image gives (fixed poses, few of them)."""
import cv2
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, rot_y, rot_z
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.scene import Scene
from vsim.sim.worlds import Worlds
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace, TruncatedPyramid
from vsim.vision import _kernels
from vsim.vision.detect import DetectorSettings, MarkerDetector, MarkerTracker, hue_lookup
from vsim.vision.sphere_fit import SphereMeter, fit_circle, fit_image_circle, measure_circle

CAMERA = Camera.from_fovy(320, 240, np.deg2rad(45.0))
COLOURS = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 0, 255]], dtype=np.uint8)


def sequence() -> list[Pose]:
    """A smooth sweep, a jump, a view with part of the target out of the image, and back."""
    sweep = [
        Pose(rot_x(0.2 * np.sin(a)) @ rot_y(0.2 * np.cos(a)), [0.02 * np.cos(a), 0.02 * np.sin(a), 0.8])
        for a in np.linspace(0.0, 1.5, 8)
    ]
    jump = [Pose(rot_z(1.0) @ rot_x(-0.3), [-0.05, 0.04, 0.6]), Pose(rot_z(1.02) @ rot_x(-0.3), [-0.05, 0.04, 0.6])]
    cut = [Pose(np.eye(3), [0.33, 0.0, 0.8]), Pose(np.eye(3), [0.30, 0.0, 0.8]), Pose(np.eye(3), [0.1, 0.0, 0.8])]
    return sweep + jump + cut + sweep[:3]


def same_detection(tracked, full) -> bool:
    return (
        tracked.status == full.status
        and np.allclose(tracked.pixels, full.pixels, atol=1e-9, equal_nan=True)
        and np.allclose(tracked.area, full.area, atol=1e-9)
    )


def sequence_worlds(target) -> Worlds:
    """One world per view of :func:`sequence`, in its order: load them one after the other."""
    worlds = Worlds(Scene(target, CAMERA), len(sequence()))
    worlds.reset(Pose.stack(sequence()))
    return worlds


@pytest.mark.parametrize("target", [PolyhedronFace(), TruncatedPyramid(), PointCloud(), MarkedSphere()])
def test_tracked_markers_are_the_markers_a_full_search_finds(target):
    worlds = sequence_worlds(target)
    with RenderedSensor(worlds, CAMERA, target) as sensor:
        tracker = MarkerTracker(sensor.detector)
        for world in worlds.all:
            worlds.load(world)
            frame = sensor.renderer.frame()
            assert same_detection(tracker.detect(frame), sensor.detector.detect(frame))
    assert tracker.frames == len(sequence())
    assert 1 < tracker.searches < tracker.frames  # it tracked, and it searched after the jump and the cut


def test_sphere_outline_tracked_is_the_outline_of_a_full_search():
    target = MarkedSphere()
    worlds = sequence_worlds(target)
    meter = SphereMeter(CAMERA)
    fitted = 0
    with RenderedSensor(worlds, CAMERA, target) as sensor:
        for world in worlds.all:
            worlds.load(world)
            frame = sensor.renderer.frame()
            detection = sensor.detector.detect(frame)
            tracked = meter.measure(frame, detection.pixels[0], detection.pixels[1])
            full = measure_circle(frame, CAMERA)
            if not tracked.measured[0]:
                assert full is None or not detection.visible[:2].all()
                continue
            fitted += 1
            assert abs(tracked.radius[0] - full.radius) < 1e-12
            assert np.allclose(tracked.centre[0], full.centre, atol=1e-12)
    assert fitted >= 8


def test_tracker_searches_again_while_a_feature_is_missing():
    image = np.zeros((120, 160, 3), dtype=np.uint8)
    for k, centre in enumerate([(40, 40), (120, 40), (40, 90)]):
        cv2.circle(image, centre, 6, tuple(int(c) for c in COLOURS[k]), -1)
    tracker = MarkerTracker(MarkerDetector(COLOURS))
    for _ in range(3):
        detection = tracker.detect(image)
    assert detection.status[3] == "not_seen"
    assert tracker.searches == 3
    cv2.circle(image, (120, 90), 6, tuple(int(c) for c in COLOURS[3]), -1)
    tracker.detect(image)
    tracker.detect(image)
    assert tracker.searches == 4 and tracker.detect(image).visible.all()


def test_a_marker_moved_out_of_its_window_is_found_by_a_search():
    image = np.zeros((120, 160, 3), dtype=np.uint8)
    tracker = MarkerTracker(MarkerDetector(COLOURS[:1]))
    cv2.circle(image, (30, 30), 6, (255, 0, 0), -1)
    assert tracker.detect(image).visible[0]
    image[:] = 0
    cv2.circle(image, (130, 90), 6, (255, 0, 0), -1)
    detection = tracker.detect(image)
    assert detection.visible[0] and np.allclose(detection.pixels[0], (130, 90), atol=0.05)
    assert tracker.searches == 2


def test_a_marker_behind_two_others_is_occluded_by_both():
    """A blob touching two other markers has its common edge with each measured on its own."""
    image = np.zeros((200, 200, 3), dtype=np.uint8)
    cv2.circle(image, (100, 100), 12, (255, 0, 0), -1)  # behind both
    cv2.circle(image, (115, 100), 12, (0, 255, 0), -1)
    cv2.circle(image, (100, 115), 12, (0, 0, 255), -1)  # in front of all
    detection = MarkerDetector(COLOURS[:3], DetectorSettings(stride=1)).detect(image)
    assert detection.status == ("occluded", "occluded", "found")


def test_label_table_gives_opencvs_hue_and_chroma_rule():
    rng = np.random.default_rng(2)
    pixels = rng.integers(0, 256, size=(20000, 3), dtype=np.uint8)
    pixels[:256] = np.column_stack([np.arange(256)] * 3)  # greys
    settings = DetectorSettings()
    detector = MarkerDetector(COLOURS, settings)
    hsv = cv2.cvtColor(pixels[:, None, :], cv2.COLOR_RGB2HSV_FULL)[:, 0].astype(int)
    chroma = np.round(hsv[:, 1] * hsv[:, 2] / 255.0)
    lookup, _ = hue_lookup(COLOURS, settings)
    expected = np.where(chroma >= settings.min_chroma, lookup[hsv[:, 0]], 255)
    assert np.array_equal(detector.labels(pixels), expected)
    rgba = np.concatenate([pixels, np.full((len(pixels), 1), 255, np.uint8)], axis=1)
    assert np.array_equal(detector.labels(rgba), expected)


def test_silhouette_kernels_grey_level_is_opencvs_on_every_colour():
    words = np.arange(1 << 24, dtype=np.uint32).reshape(4096, 4096)
    rgb = cv2.cvtColor(words.view(np.uint8).reshape(4096, 4096, 4), cv2.COLOR_RGBA2RGB)
    channels = [rgb[..., i].astype(np.int64) for i in range(3)]
    grey = (
        _kernels.GREY_R * channels[0] + _kernels.GREY_G * channels[1] + _kernels.GREY_B * channels[2]
        + (1 << (_kernels.GREY_SHIFT - 1))
    ) >> _kernels.GREY_SHIFT
    assert np.array_equal(grey, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))


def test_silhouette_scan_counts_boxes_and_edges_a_drawn_disc():
    image = np.zeros((60, 80, 4), dtype=np.uint8)
    cv2.circle(image, (40, 30), 10, (200, 200, 200, 255), -1)
    count, box, points = _kernels.silhouette_scan(_kernels.packed_words(image[::-1][::-1]), 10, 5, 70, 55, 12)
    assert count == int((cv2.cvtColor(image, cv2.COLOR_RGBA2GRAY) > 12).sum())
    assert box == (30, 20, 51, 41)
    assert np.allclose(points.mean(axis=0), (40.0, 30.0), atol=0.05)
    empty = _kernels.silhouette_scan(_kernels.packed_words(image), 0, 0, 10, 10, 12)
    assert empty[0] == 0 and len(empty[2]) == 0


def test_compiled_rays_are_the_cameras_rays():
    camera = Camera(width=320, height=240, fx=300.0, fy=280.0, cx=150.0, cy=125.0, skew=2.5)
    pixels = np.random.default_rng(1).uniform([0.0, 0.0], [320.0, 240.0], size=(50, 2))
    assert np.allclose(_kernels.unit_rays(pixels, 300.0, 280.0, 150.0, 125.0, 2.5), camera.pixel_to_ray(pixels), atol=1e-15)


def test_scan_windows_blobs_are_the_8_connected_components_in_raster_order():
    """The run-joining blob finder against OpenCV's connected components on random shapes."""
    rng = np.random.default_rng(3)
    label_table = np.full(1 << 24, 255, dtype=np.uint8)
    label_table[0x0000FF] = 0  # red
    label_table[0x00FF00] = 1  # green
    chroma_table = np.zeros(1 << 24, dtype=np.uint8)
    chroma_table[0x0000FF], chroma_table[0x00FF00] = 200, 255
    for _ in range(20):
        kinds = rng.choice(3, size=(40, 50), p=[0.45, 0.35, 0.2])
        words = np.array([0, 0x0000FF, 0x00FF00], dtype=np.uint32)[kinds]
        stats, contacts, least = _kernels.scan_windows(
            words, np.array([[0, 0, 50, 40]]), np.array([0]), label_table, chroma_table, 255
        )
        mask = (kinds == 1).astype(np.uint8)
        count, components, cv_stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        first_pixel = [np.flatnonzero(components.ravel() == c)[0] for c in range(1, count)]
        order = 1 + np.argsort(first_pixel)
        assert len(stats) == count - 1 and least == 200
        ys, xs = np.mgrid[:40, :50]
        for row, component in zip(stats, order):
            x, y, w, h, area = cv_stats[component]
            inside = components == component
            assert tuple(row[_kernels.X0:_kernels.PIXELS + 1]) == (x, y, x + w, y + h, area)
            assert row[_kernels.SUM_X] == xs[inside].sum() and row[_kernels.SUM_Y] == ys[inside].sum()
            assert row[_kernels.CHROMA_X] == 200 * xs[inside].sum()
        touching = cv2.dilate((kinds == 2).astype(np.uint8), np.ones((3, 3), np.uint8)) & mask
        assert len(contacts) == touching.sum()
        assert np.array_equal(contacts[:, 1:3], np.argwhere(touching)[:, ::-1])  # raster order


def test_compiled_circle_fit_is_opencvs_plane_fit_to_rounding():
    rng = np.random.default_rng(5)
    for _ in range(20):
        centre = rng.normal(size=3) * [0.2, 0.2, 0.0] + [0.0, 0.0, 1.0]
        centre /= np.linalg.norm(centre)
        radius = rng.uniform(0.02, 0.3)
        u = np.cross(centre, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(centre, u)
        t = rng.uniform(0.0, 2.0 * np.pi, 300)
        rays = np.sqrt(1 - radius**2) * centre + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * w)
        rays += rng.normal(scale=1e-5, size=rays.shape)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        normal, offset = fit_circle(rays)
        fit = fit_image_circle(rays, outlier=1.0)  # no ray is an outlier: one plane fit
        assert fit.inliers == len(rays)
        assert abs(fit.radius - np.sqrt(1 - offset**2)) < 1e-12
        assert np.allclose(fit.centre, normal, atol=1e-12)
