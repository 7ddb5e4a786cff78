"""vsim.vision.fiducials: tag homographies against closed forms and OpenCV, the ArUco detector on printed
tags warped by known homographies, honest misses, and tracking that finds what a full search finds."""
import cv2
import numpy as np
import pytest

from vsim.prints import dictionary
from vsim.targets import PolyhedronFace, TruncatedPyramid
from vsim.vision.fiducials import TagDetector, TagLayout, TagTracker, corner_triangles, feature_pixels, tag_homographies

RNG = np.random.default_rng(3)


def random_quads(count: int) -> np.ndarray:
    """(count, 4, 2) convex quadrilaterals in OpenCV's corner order: squares seen at random perspectives."""
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    quads = []
    for _ in range(count):
        H = np.eye(3) + np.diag([40.0, 40.0, 0.0]) + RNG.normal(0.0, [[4, 4, 80], [4, 4, 80], [0.01, 0.01, 0]])
        H[2, 2] = 1.0
        points = np.c_[square, np.ones(4)] @ H.T
        quads.append(points[:, :2] / points[:, 2:])
    return np.array(quads)


def apply(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    mapped = np.c_[points, np.ones(len(points))] @ H.T
    return mapped[:, :2] / mapped[:, 2:]


def test_tag_homographies_carry_the_corners_and_agree_with_opencv_inside():
    layout = TagLayout.of(PolyhedronFace())
    quads = random_quads(len(layout.ids))
    ours = tag_homographies(layout, quads)
    inside = RNG.uniform(-0.5, 0.5, (20, 2)) * np.ptp(layout.corners[0], axis=0)
    for tag, quad in enumerate(quads):
        np.testing.assert_allclose(apply(ours[tag], layout.corners[tag]), quad, atol=1e-9)
        theirs, _ = cv2.findHomography(layout.corners[tag], quad, 0)
        np.testing.assert_allclose(apply(ours[tag], inside), apply(theirs, inside), atol=1e-4)


def test_a_tag_with_three_corners_on_a_line_has_no_homography_and_leaves_the_others():
    """Corners on a line (or three of them: a triangle of 0.25 px^2) make the DLT singular: NaN for that tag alone,
    in a batch of worlds (np.linalg.solve raised for the whole batch)."""
    layout = TagLayout.of(PolyhedronFace())
    quads = np.broadcast_to(random_quads(len(layout.ids)), (2, len(layout.ids), 4, 2)).copy()
    quads[1, 0] = [[100.0, 100.0], [120.0, 100.0], [140.0, 100.0], [160.0, 100.0]]
    side = quads[1, 1, 3] - quads[1, 1, 1]
    across = np.array([-side[1], side[0]]) / np.linalg.norm(side)
    quads[1, 1, 2] = quads[1, 1, 1] + 0.5 * side + across * 0.5 / np.linalg.norm(side)  # corner 2 all but on 1-3
    assert corner_triangles(quads[1, 1])[0] == pytest.approx(0.25, rel=1e-6)
    H = tag_homographies(layout, quads)
    assert np.array_equal(np.isnan(H).any(axis=(-2, -1)), [[False] * len(layout.ids), [True, True] + [False] * (len(layout.ids) - 2)])
    np.testing.assert_array_equal(H[0], tag_homographies(layout, quads[0]))


def test_a_tags_centre_is_where_its_diagonals_cross():
    """A feature of a five-point face is its tag's centre: the homography puts it at the intersection of the
    corner quadrilateral's diagonals (closed form: p0 + t (p2 - p0) with t from the 2x2 system)."""
    layout = TagLayout.of(PolyhedronFace(num_points=5))
    assert not layout.feature_point.any()
    quads = random_quads(len(layout.ids))
    found = feature_pixels(layout, quads)
    for quad, pixel in zip(quads, found):
        p0, p1, p2, p3 = quad
        t, _ = np.linalg.solve(np.c_[p2 - p0, p1 - p3], p1 - p0)
        np.testing.assert_allclose(pixel, p0 + t * (p2 - p0), atol=1e-9)


def test_a_missing_corner_is_a_missing_feature():
    layout = TagLayout.of(TruncatedPyramid())
    quads = random_quads(len(layout.ids))
    quads[2, 1] = np.nan
    found = feature_pixels(layout, quads)
    missing = ~np.isfinite(found).all(axis=-1)
    assert np.array_equal(missing, layout.feature_tag == 2)


SUPERSAMPLE = 4
#: Output pixel coordinates -> supersampled ones (pixel centres at integers in both: a 4x4 block's centre).
TO_FINE = np.array([[SUPERSAMPLE, 0.0, 1.5], [0.0, SUPERSAMPLE, 1.5], [0.0, 0.0, 1.0]])


def printed_view(target, homography_of_tag) -> tuple[np.ndarray, np.ndarray]:
    """A 640x480 grey image of the target's tag cards, each card's texture warped into the image by
    ``homography_of_tag(tag)`` (tag plane metres -> pixels; drawn 4x finer, then area-averaged as a
    sensor's pixels integrate light), and the true corners (T, 4, 2)."""
    size = (640 * SUPERSAMPLE, 480 * SUPERSAMPLE)
    image = np.full(size[::-1], 128, np.uint8)
    layout = TagLayout.of(target)
    truth = []
    for tag, sheet in enumerate(target.sheets):
        card = cv2.cvtColor(sheet.image(), cv2.COLOR_RGB2GRAY)
        H = homography_of_tag(tag)
        side = sheet.width
        # texture pixel (col, row) centre -> card metres (u, v), row 0 at v = -side / 2
        texel = side / card.shape[1]
        to_metres = np.array([[texel, 0.0, -side / 2 + texel / 2], [0.0, texel, -side / 2 + texel / 2], [0.0, 0.0, 1.0]])
        warp = TO_FINE @ H @ to_metres
        mask = cv2.warpPerspective(np.full_like(card, 255), warp, size, flags=cv2.INTER_NEAREST)
        drawn = cv2.warpPerspective(card, warp, size, flags=cv2.INTER_LINEAR)
        image = np.where(mask > 0, drawn, image)
        corners = np.c_[layout.corners[tag], np.ones(4)] @ H.T
        truth.append(corners[:, :2] / corners[:, 2:])
    return cv2.resize(image, (640, 480), interpolation=cv2.INTER_AREA), np.array(truth)


def face_homography(tag: int) -> np.ndarray:
    """Metres on tag ``tag``'s plane -> pixels: the face's tags 700 px per metre, spread out, slightly tilted."""
    centre = np.array([[160.0, 120.0], [480.0, 120.0], [480.0, 360.0], [160.0, 360.0]])[tag]
    H = np.array([[700.0, 60.0, centre[0]], [-40.0, 700.0, centre[1]], [0.2, -0.3, 1.0]])
    return H


def test_the_detector_finds_warped_prints_to_a_fraction_of_a_pixel():
    target = PolyhedronFace()
    image, truth = printed_view(target, face_homography)
    found = TagDetector(TagLayout.of(target)).corners(image)
    error = np.linalg.norm(found - truth, axis=-1)
    assert np.isfinite(found).all() and np.median(error) < 0.3 and error.max() < 0.6, error


def test_a_covered_tag_and_a_tag_seen_twice_are_missing():
    target = PolyhedronFace()
    image, truth = printed_view(target, face_homography)
    covered = image.copy()
    x0, y0 = truth[1].min(axis=0).astype(int)
    x1, y1 = truth[1].max(axis=0).astype(int)
    covered[y0 + (y1 - y0) // 3 : y1 - (y1 - y0) // 3, x0:x1] = 128  # a band across tag 1
    found = TagDetector(TagLayout.of(target)).corners(covered)
    assert np.isnan(found[1]).all() and np.isfinite(found[[0, 2, 3]]).all()
    twice = image.copy()
    tag0 = image[int(truth[0][:, 1].min()) - 12 : int(truth[0][:, 1].max()) + 12, int(truth[0][:, 0].min()) - 12 : int(truth[0][:, 0].max()) + 12]
    twice[250 : 250 + tag0.shape[0], 250 : 250 + tag0.shape[1]] = tag0  # a second print of id 0
    found = TagDetector(TagLayout.of(target)).corners(twice)
    assert np.isnan(found[0]).all() and np.isfinite(found[[1, 2, 3]]).all()


class CountingDetector(TagDetector):
    """Counts the whole-image searches."""

    searches = 0

    def corners(self, grey, region=None):
        self.searches += region is None
        return super().corners(grey, region)


def test_tracking_finds_what_a_full_search_finds_and_searches_whole_images_after_a_miss():
    target = PolyhedronFace()
    layout = TagLayout.of(target)
    detector = CountingDetector(layout)
    tracker = TagTracker(detector)
    full = TagDetector(layout)
    searched = []
    for frame in range(14):
        jump = 120.0 if frame >= 11 else 0.0  # at frame 11 the tags jump further than the region reaches
        shift = np.array([[1.0, 0.0, 4.0 * frame - jump], [0.0, 1.0, -3.0 * frame], [0.0, 0.0, 1.0]])
        image, _ = printed_view(target, lambda tag: shift @ face_homography(tag))
        if frame in (8, 9):
            image[:240, 320:] = 128  # tag 1 gone for two frames
        before = detector.searches
        tracked = tracker.corners(image)
        searched.append(detector.searches > before)
        np.testing.assert_allclose(tracked, full.corners(image), atol=1e-4)  # float32 corners, offset by the region
        assert np.isfinite(tracked).all() == (frame not in (8, 9))
    # the first frame, frame 8 (tag 1 lost), 9 and 10 (after a frame without tag 1), 11 (every tag lost by the jump)
    assert [frame for frame, whole in enumerate(searched) if whole] == [0, 8, 9, 10, 11]


def test_a_tag_coming_into_view_far_from_the_tracked_ones_is_found_in_the_frame_it_appears():
    target = PolyhedronFace()
    layout = TagLayout.of(target)
    tracker, full = TagTracker(TagDetector(layout)), TagDetector(layout)
    for frame in range(6):
        centres = np.array([[120.0, 120.0], [1000.0 if frame < 3 else 540.0, 120.0], [120.0, 360.0], [120.0, 240.0]])
        image, _ = printed_view(target, lambda tag: np.array([[700.0, 0.0, centres[tag, 0]], [0.0, 700.0, centres[tag, 1]], [0.0, 0.0, 1.0]]))
        tracked = tracker.corners(image)
        np.testing.assert_allclose(tracked, full.corners(image), atol=1e-4)
        assert np.isfinite(tracked[1]).all() == (frame >= 3)  # tag 1 off the image, then at x = 540


def test_a_region_takes_the_tags_the_whole_image_takes_as_small_as_they_come():
    """OpenCV's smallest tag is a rate of the searched image's larger side: a region around small tags in a large
    image took tags of 10-14 px that a search of the whole image drops; the region's rates are now the image's."""
    layout = TagLayout.of(PolyhedronFace())
    for side in (24, 14, 10):
        image = np.full((1080, 1920), 255, np.uint8)
        for tag, tag_id in enumerate(layout.ids):
            printed = cv2.resize(cv2.aruco.generateImageMarker(dictionary(), int(tag_id), side * 6), (side, side), interpolation=cv2.INTER_AREA)
            x, y = 900 + (tag % 2) * 3 * side, 500 + (tag // 2) * 3 * side
            image[y : y + side, x : x + side] = printed
        detector = TagDetector(layout)
        region = (850, 450, 1050, 650)
        found, whole = detector.corners(image, region), detector.corners(image)
        assert np.array_equal(np.isfinite(found).all(axis=(1, 2)), np.isfinite(whole).all(axis=(1, 2))), side
