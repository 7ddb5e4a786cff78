"""Paper 001's y = (Q, lambda, s) from the image: circle fit, arrow recovery, the analytic read-out through a
camera estimate, rendered accuracy."""
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, rot_y, rot_z, so3_exp
from vsim.math.sphere_map import SafeSet, approximate_sphere_image, camera_map, visibility
from vsim.math.sphere_map import SphereImage
from vsim.sensing.analytic import sphere_in_fov
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.render import CameraRenderer
from vsim.sim.scene import Scene
from vsim.sim.worlds import Worlds
from vsim.targets import MarkedSphere
from vsim.vision.sphere_fit import (
    print_float_off,
    SphereMeter,
    edge_points,
    fit_circle,
    fit_image_circle,
    sphere_features,
    sphere_through_estimate,
)

CAMERA = Camera.from_fovy(640, 480, np.deg2rad(45.0))
TARGET = MarkedSphere()
SAFE = SafeSet(0.25, 0.04, 0.27, 0.02)  # nf_sphere's default


def angle(a, b) -> float:
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


def angles(a, b) -> np.ndarray:
    """Angles between the rows of a and b (n, 3)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.einsum("ni,ni->n", a, b))


def circle_rays(centre: np.ndarray, radius: float, count: int) -> np.ndarray:
    """Unit rays on the image-sphere circle {r : s . r = sqrt(1 - lambda^2)}."""
    centre = centre / np.linalg.norm(centre)
    u = np.cross(centre, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(centre, u)
    t = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    ring = np.cos(t)[:, None] * u + np.sin(t)[:, None] * w
    return np.sqrt(1.0 - radius**2) * centre + radius * ring


def visible_poses(count: int, seed: int) -> list[Pose]:
    """Random poses with the mark and the arrow mark facing the camera."""
    rng = np.random.default_rng(seed)
    poses = []
    while len(poses) < count:
        d = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(0.6, 1.2)])
        R = so3_exp(rng.normal(size=3) * 0.6)  # r3 near e3: the mark -rho r3 faces the camera
        pose = Pose(R, d)
        if TARGET.unoccluded(pose).all():
            poses.append(pose)
    return poses


def test_fit_circle_recovers_the_plane_of_exact_rays():
    rng = np.random.default_rng(8)
    centres = rng.normal(size=(6, 3)) * [0.2, 0.2, 0.0] + [0.0, 0.0, 1.0]
    radii = rng.uniform(0.02, 0.3, 6)
    rays = np.stack([circle_rays(c, r, 50) for c, r in zip(centres, radii)])
    normal, offset = fit_circle(rays)
    assert normal.shape == (6, 3) and offset.shape == (6,)
    for i in range(6):
        assert angle(normal[i], centres[i]) < 1e-12
        assert abs(np.sqrt(1 - offset[i] ** 2) - radii[i]) < 1e-12
    single = fit_circle(rays[2])  # one set of rays, no batch axis
    assert np.allclose(single[0], normal[2], atol=1e-15) and single[1] == pytest.approx(offset[2], abs=1e-15)


def test_fit_circle_fits_only_the_used_rays_and_gives_nan_for_non_finite_ones():
    centre = np.array([0.2, -0.1, 1.0])
    rays = circle_rays(centre, 0.12, 50)
    spoilt = rays.copy()
    spoilt[:10] = [0.0, 0.0, 1.0]  # not on the circle
    spoilt[10] = np.nan
    used = np.ones((3, 50), dtype=bool)
    used[0, :11] = False
    normal, offset = fit_circle(np.stack([spoilt, spoilt, rays]), used=used)
    assert angle(normal[0], centre) < 1e-12 and abs(np.sqrt(1 - offset[0] ** 2) - 0.12) < 1e-12
    assert np.all(np.isnan(normal[1])) and np.isnan(offset[1])
    assert np.allclose(normal[2], normal[0], atol=1e-12)


def test_fit_image_circle_drops_outliers():
    centre = np.array([-0.1, 0.05, 1.0])
    rays = circle_rays(centre, 0.08, 200)
    rng = np.random.default_rng(0)
    rays += rng.normal(scale=2e-4, size=rays.shape)  # ~0.1 px of noise at f = 580
    outward = rays[:10] - (rays[:10] @ centre)[:, None] * centre / (centre @ centre)
    bump = rays[:10] + 5e-3 * outward / np.linalg.norm(outward, axis=1, keepdims=True)  # a mark on the limb, ~3 px out
    rays = np.vstack([bump / np.linalg.norm(bump, axis=1, keepdims=True), rays[10:]])
    fit = fit_image_circle(rays / np.linalg.norm(rays, axis=1, keepdims=True), outlier=1e-3)
    assert fit is not None and fit.inliers <= 190
    assert angle(fit.centre, centre) < 1e-4
    assert abs(fit.radius / 0.08 - 1) < 2e-3


def test_Q_from_exact_pixels_matches_the_camera_map_exactly():
    """Eqs. (5), (10)-(11): the rays of the mark and the arrow point give c(H)'s Q, and y keeps lambda, s."""
    poses = Pose.stack(visible_poses(20, seed=1))
    Q, radius, centre = camera_map(poses, TARGET.radius)
    pixels = CAMERA.project(poses.apply(TARGET.points))
    y = sphere_features(pixels[:, 0], pixels[:, 1], radius, centre, CAMERA)
    assert np.allclose(y.Q, Q, atol=1e-9)
    assert np.array_equal(y.radius, radius) and np.array_equal(y.centre, centre)


def test_the_arrow_point_is_on_the_tangent_at_b_along_e2():
    """Both markers lie on b + t e2: the point-cloud chord (40)-(41) is then the arrow exactly,
    and the sphere hides the markers exactly when the mark is hidden (eq. 8)."""
    mark, arrow = TARGET.points
    assert np.allclose(mark, [0.0, 0.0, -TARGET.radius]) and arrow[0] == 0.0 and arrow[2] == mark[2] and arrow[1] > 0
    poses = Pose.stack(visible_poses(10, seed=2))
    rays = poses.apply(TARGET.points)
    chord_Q, _, _ = approximate_sphere_image(rays / np.linalg.norm(rays, axis=2, keepdims=True))
    assert np.allclose(chord_Q, camera_map(poses, TARGET.radius)[0], atol=1e-9)
    rng = np.random.default_rng(7)
    poses = Pose(so3_exp(rng.normal(size=(200, 3))), np.column_stack([np.zeros((200, 2)), rng.uniform(0.3, 1.5, 200)]))
    seen = visibility(poses, TARGET.radius) > 0.0
    assert np.array_equal(TARGET.unoccluded(poses), np.column_stack([seen, seen]))


def test_sphere_features_is_nan_where_a_pixel_is_missing_or_gives_no_direction():
    pose = visible_poses(1, seed=3)[0]
    _, radius, centre = camera_map(pose, TARGET.radius)
    mark, arrow = CAMERA.project(pose.apply(TARGET.points))
    y = sphere_features(
        np.array([mark, mark, mark, mark]), np.array([arrow, [np.nan, np.nan], mark, arrow]),
        np.array([radius, radius, radius, np.nan]), np.tile(centre, (4, 1)), CAMERA,
    )
    assert np.array_equal(y.measured, [True, False, False, False])
    assert np.all(np.isnan(y.Q[1:])) and np.all(np.isnan(y.centre[1:]))


def test_analytic_sphere_features_are_read_through_the_camera_estimate():
    """With the true camera the exact outline and marks give c(H) back (eq. 6 and 10-11); with a longer
    assumed focal length every angle shrinks. Unmeasured rows stay NaN; one row is the batch's row."""
    camera = Camera.from_fovy(640, 480, np.deg2rad(70.0))
    poses = Pose.stack(
        [
            Pose(rot_x(0.3), [0.05, -0.03, 0.6]),
            Pose(rot_y(0.2) @ rot_z(1.0), [-0.1, 0.04, 0.8]),
            Pose(rot_y(1.4), [0.3, 0.0, 0.05]),  # the sphere reaches behind the camera: part of its outline is unseen
            Pose(np.eye(3), [0.0, 0.0, 0.5]),  # not measured
        ]
    )
    Q, radius, centre = camera_map(poses, TARGET.radius)
    measured = np.array([True, True, True, False])
    sphere = SphereImage(np.where(measured[:, None, None], Q, np.nan), np.where(measured, radius, np.nan),
                            np.where(measured[:, None], centre, np.nan))
    pixels = camera.project(poses.apply(TARGET.points))
    assert np.any(poses.d[:, 2] - TARGET.radius < 0.0)
    exact = sphere_through_estimate(sphere, pixels, camera, camera)
    assert np.array_equal(exact.measured, measured)
    assert np.allclose(exact.Q[:3], Q[:3], atol=1e-9) and np.allclose(exact.radius[:3], radius[:3], rtol=1e-9)
    assert np.allclose(exact.centre[:3], centre[:3], atol=1e-9)
    longer = camera.with_relative_error(focal=0.25)
    seen = sphere_through_estimate(sphere, pixels, camera, longer)
    assert seen.radius[0] < 0.9 * radius[0]  # a longer assumed focal length shrinks every angle
    assert np.linalg.norm(seen.centre[0, :2]) < np.linalg.norm(centre[0, :2])
    for i in range(4):
        row = sphere_through_estimate(sphere.select(slice(i, i + 1)), pixels[i : i + 1], camera, longer)
        for whole, single in zip(seen, row):
            assert np.allclose(whole[i : i + 1], single, rtol=1e-12, atol=1e-14, equal_nan=True)


def drawn_sphere(arrow: bool = True, arrow_end: int = 290) -> np.ndarray:
    """An orange disc of radius 60 px on grey at the image centre, a black dash at its centre and (optionally)
    a wider black bar below it, along +v from v = 260 to ``arrow_end``: what the camera sees of a centred
    marked sphere (no renderer)."""
    import cv2

    image = np.full((CAMERA.height, CAMERA.width, 3), 110, dtype=np.uint8)
    cv2.circle(image, (320, 240), 60, (240, 140, 40), thickness=-1, lineType=cv2.LINE_8)
    cv2.rectangle(image, (318, 235), (322, 245), (15, 15, 15), thickness=-1)
    if arrow:
        cv2.rectangle(image, (316, 260), (324, arrow_end), (15, 15, 15), thickness=-1)
    return image


def test_an_arrow_reaching_past_the_limb_is_read_whole_and_dark_background_beside_it_is_not():
    """The arrow floats off the sphere in the mark's tangent plane: a bar from v = 260 to 320 crosses the limb
    at v = 300 onto the grey background and its centroid is still the whole bar's (v = 290); a dark blot on
    the background away from the sphere is no print."""
    import cv2

    image = drawn_sphere(arrow_end=320)
    cv2.rectangle(image, (40, 40), (140, 140), (15, 15, 15), thickness=-1)  # larger than either print
    reading = SphereMeter(CAMERA).measure(image)
    assert np.allclose(reading.pixels, [[320.0, 240.0], [320.0, 290.0]], atol=1e-9)
    assert reading.sphere.measured[0]


def test_prints_on_and_beyond_the_limb_are_read_where_they_lie():
    """Seen obliquely, the flat prints leave the outline: a dash across the limb at v = 300 (half on the sphere,
    half on the backdrop) and an arrow wholly beyond it, 15-45 px below; both centroids are the whole bars'. An
    arrow floating 45 px off a sphere 60 px in radius reaches 1.75 rho from its centre: a sphere's of arrow angle
    1 rad (1.85 rho); the default's (1.21 rho) cannot, and its meter takes no such blob for a print."""
    import cv2

    image = np.full((CAMERA.height, CAMERA.width, 3), 110, dtype=np.uint8)
    cv2.circle(image, (320, 240), 60, (240, 140, 40), thickness=-1, lineType=cv2.LINE_8)
    cv2.rectangle(image, (318, 295), (322, 305), (15, 15, 15), thickness=-1)
    cv2.rectangle(image, (316, 315), (324, 345), (15, 15, 15), thickness=-1)
    reading = SphereMeter(CAMERA, print_extent=MarkedSphere(arrow_angle=1.0).print_extent).measure(image)
    assert np.allclose(reading.pixels, [[320.0, 300.0], [320.0, 330.0]], atol=1e-9)
    assert reading.sphere.measured[0]
    assert np.isnan(SphereMeter(CAMERA).measure(image).pixels).all()


def test_the_spheres_shadow_beside_it_is_no_print():
    """A dark disc on the backdrop against the sphere's side, reaching 100 px beyond its limb (its shadow, which
    a gamma under 1 darkens to ink): farther than the default arrow can float (0.21 of the sphere's image
    radius), so the prints are read as without it. Taken for the arrow (the larger, wider blob), it made the real
    arrow the mark: Q 139 deg off, reported as measured."""
    import cv2

    assert MarkedSphere().print_extent == pytest.approx(np.sqrt(1.0 + np.tan(0.6) ** 2 + 0.08**2), abs=1e-12)
    image = np.full((CAMERA.height, CAMERA.width, 3), 110, dtype=np.uint8)
    cv2.circle(image, (420, 280), 55, (40, 40, 40), thickness=-1, lineType=cv2.LINE_8)
    plain = drawn_sphere()
    sphere = np.any(plain != 110, axis=-1)
    image[sphere] = plain[sphere]
    reading = SphereMeter(CAMERA).measure(image)
    assert np.allclose(reading.pixels, SphereMeter(CAMERA).measure(plain).pixels, atol=1e-9)
    assert np.allclose(reading.pixels, [[320.0, 240.0], [320.0, 275.0]], atol=1e-9)
    assert reading.sphere.measured[0]


def test_the_spheres_own_deep_shade_is_no_print():
    """A dark but saturated orange patch on the sphere (its shaded side, HSV value 45) is the sphere, not ink."""
    import cv2

    image = drawn_sphere()
    cv2.rectangle(image, (265, 225), (290, 255), (45, 25, 5), thickness=-1)
    reading = SphereMeter(CAMERA).measure(image)
    assert np.allclose(reading.pixels, [[320.0, 240.0], [320.0, 275.0]], atol=1e-9)


def test_prints_are_read_through_the_cameras_exposure_and_gamma():
    """Ink is told by its darkness against the backdrop, not by a fixed grey level: under gamma 2.2 the black
    print reads 70 of 255, under exposure 0.5 the backdrop 55."""
    from vsim.sensing.effects import ImageEffects

    for effects in (ImageEffects(gamma=2.2), ImageEffects(exposure=0.5), ImageEffects(exposure=2.0)):
        reading = SphereMeter(CAMERA).measure(effects.tone_table()[drawn_sphere()])
        assert np.allclose(reading.pixels, [[320.0, 240.0], [320.0, 275.0]], atol=1e-9)


def test_the_spheres_shade_is_sphere_under_a_gamma_under_one():
    """Gamma 0.6 darkens the sphere's deepest rendered shade (RGB 73, 42, 12 under the scene's lights) to (32, 13,
    2), darker than half the backdrop (130, to 83): still orange, of chroma (max - min) 30, so it is no print (a
    floor on the HSV value, 40, took it for ink, a blob larger than either print)."""
    import cv2

    from vsim.sensing.effects import ImageEffects

    image = np.full((CAMERA.height, CAMERA.width, 3), 130, dtype=np.uint8)
    cv2.circle(image, (320, 240), 60, (240, 140, 40), thickness=-1, lineType=cv2.LINE_8)
    cv2.rectangle(image, (265, 225), (290, 255), (73, 42, 12), thickness=-1)
    cv2.rectangle(image, (318, 235), (322, 245), (15, 15, 15), thickness=-1)
    cv2.rectangle(image, (316, 260), (324, 290), (15, 15, 15), thickness=-1)
    darker = ImageEffects(gamma=0.6).tone_table()[image]
    assert np.array_equal(darker[240, 270], [32, 13, 2]) and darker[0, 0, 0] == 83
    reading = SphereMeter(CAMERA).measure(darker)
    assert np.allclose(reading.pixels, [[320.0, 240.0], [320.0, 275.0]], atol=1e-9)


def test_a_print_cut_by_the_images_border_is_not_read():
    """The arrow beyond the limb runs out of the image (the bar from u = 622 to 660, the image 640 wide): its
    blob ends at the border, and a centroid of its seen part (630.5) would be 10.5 px off; no reading (ArUco
    likewise drops a candidate at the border)."""
    import cv2

    image = np.full((CAMERA.height, CAMERA.width, 3), 110, dtype=np.uint8)
    cv2.circle(image, (590, 240), 40, (240, 140, 40), thickness=-1, lineType=cv2.LINE_8)
    cv2.rectangle(image, (600, 238), (610, 242), (15, 15, 15), thickness=-1)
    cv2.rectangle(image, (622, 236), (660, 244), (15, 15, 15), thickness=-1)
    assert CAMERA.width == 640
    reading = SphereMeter(CAMERA).measure(image)
    assert np.isnan(reading.pixels).all() and not reading.sphere.measured[0]
    inside = image.copy()
    inside[:, 632:] = 110  # the same arrow ending at u = 631, inside the image: read
    assert np.allclose(SphereMeter(CAMERA).measure(inside).pixels, [[605.0, 240.0], [626.5, 240.0]], atol=1e-9)


def test_an_arrow_reaching_past_the_tracked_box_is_read_whole():
    """Tracked from a first frame, the sphere is looked for in the box around its last silhouette (u 229-411);
    an arrow beyond the limb reaching past it (u 385-425) is cut there, so the whole image is searched and the
    arrow read whole (u = 405; 45 px off a sphere 60 px in radius: a sphere's of arrow angle 1 rad)."""
    import cv2

    meter = SphereMeter(CAMERA, print_extent=MarkedSphere(arrow_angle=1.0).print_extent)
    meter.measure(drawn_sphere())
    assert meter._box == (229, 149, 412, 332)
    image = np.full((CAMERA.height, CAMERA.width, 3), 110, dtype=np.uint8)
    cv2.circle(image, (320, 240), 60, (240, 140, 40), thickness=-1, lineType=cv2.LINE_8)
    cv2.rectangle(image, (350, 238), (360, 242), (15, 15, 15), thickness=-1)
    cv2.rectangle(image, (385, 236), (425, 244), (15, 15, 15), thickness=-1)
    reading = meter.measure(image)
    assert np.allclose(reading.pixels, [[355.0, 240.0], [405.0, 240.0]], atol=1e-9) and reading.sphere.measured[0]


def test_a_mark_outside_the_outline_is_a_piece_of_the_arrow():
    """The mark b lies on the sphere's visible face: two bars beyond the limb, the smaller 7 px out, are the
    arrow seen edge-on and broken, not the mark and the arrow."""
    import cv2

    image = np.full((CAMERA.height, CAMERA.width, 3), 110, dtype=np.uint8)
    cv2.circle(image, (320, 240), 60, (240, 140, 40), thickness=-1, lineType=cv2.LINE_8)
    cv2.rectangle(image, (318, 305), (322, 309), (15, 15, 15), thickness=-1)
    cv2.rectangle(image, (316, 315), (324, 345), (15, 15, 15), thickness=-1)
    reading = SphereMeter(CAMERA).measure(image)
    assert not reading.sphere.measured[0] and np.isnan(reading.pixels).all()


def test_two_blobs_alike_in_size_are_not_the_mark_and_the_arrow():
    """The arrow covers 2.9 times the mark's area in any view; an edge-on arrow broken into two equal pieces
    (drawn: two equal dashes) gives no reading, where the same pair with a real arrow gives one."""
    import cv2

    image = drawn_sphere(arrow=False)
    cv2.rectangle(image, (318, 265), (322, 275), (15, 15, 15), thickness=-1)  # a second dash, the first's size
    reading = SphereMeter(CAMERA).measure(image)
    assert not reading.sphere.measured[0] and np.isnan(reading.pixels).all()
    assert SphereMeter(CAMERA).measure(drawn_sphere()).sphere.measured[0]


def test_sphere_meter_reads_a_drawn_sphere_and_gives_a_nan_row_when_a_print_is_missing():
    meter = SphereMeter(CAMERA)
    reading = meter.measure(drawn_sphere())
    y = reading.sphere
    assert y.Q.shape == (1, 3, 3) and y.measured[0]
    assert np.allclose(reading.pixels, [[320.0, 240.0], [320.0, 275.0]], atol=1e-9)  # the prints' centroids
    assert y.radius[0] == pytest.approx(np.sin(np.arctan(60.5 / CAMERA.fy)), rel=0.02)
    assert np.allclose(y.centre[0], [0.0, 0.0, 1.0], atol=2e-3)
    assert np.allclose(y.Q[0, :, 1], [0.0, 1.0, 0.0], atol=0.05)  # the arrow points down the image (+v)
    missing = SphereMeter(CAMERA).measure(drawn_sphere(arrow=False))
    assert missing.sphere.Q.shape == (1, 3, 3) and not missing.sphere.measured[0] and np.isnan(missing.pixels).all()


def test_edge_points_are_the_midpoints_between_inside_and_outside_pixels():
    inside = np.zeros((6, 7), dtype=np.uint8)
    inside[2:4, 1:5] = 1  # rows 2-3, columns 1-4
    points = edge_points(inside)
    assert {tuple(p) for p in points} == {
        (0.5, 2.0), (4.5, 2.0), (0.5, 3.0), (4.5, 3.0),  # along rows
        *((u, 1.5) for u in (1.0, 2.0, 3.0, 4.0)), *((u, 3.5) for u in (1.0, 2.0, 3.0, 4.0)),  # along columns
    }


def sphere_worlds(poses: Pose) -> Worlds:
    """One world per pose (n,) of the marked sphere's scene, at rest."""
    worlds = Worlds(Scene(TARGET, CAMERA), len(poses))
    worlds.reset(poses)
    return worlds


def rendered_images(poses: Pose) -> list[np.ndarray]:
    worlds = sphere_worlds(poses)
    with CameraRenderer(worlds.scene) as renderer:
        images = []
        for world in worlds.all:
            worlds.load(world)
            images.append(renderer.rgb())
    return images


def test_a_sphere_cut_by_the_border_is_read_from_the_outline_in_view_while_it_goes_half_round():
    """The sphere beyond the right border, its prints turned into the image: cut to 107 of its 145 px (the outline
    in view leaves a gap of 139 deg about s), y as c(H) gives it (lambda within 1%, s and q1 within 1 mrad;
    measured 0.3%, 0.15 and 0.36 mrad); cut to 52 px (a gap of 220 deg), the prints are read but not y."""
    poses = Pose.stack([Pose(rot_y(1.2), [0.40, 0.0, 0.8]), Pose(rot_y(1.2), [0.48, 0.0, 0.8])])
    readings = [SphereMeter(CAMERA).measure(image) for image in rendered_images(poses)]
    Q, radius, centre = camera_map(poses, TARGET.radius)
    read, beyond = readings[0].sphere, readings[1]
    assert read.measured[0]
    assert abs(read.radius[0] / radius[0] - 1.0) < 0.01
    assert angle(read.centre[0], centre[0]) < 1e-3 and angle(read.Q[0, :, 0], Q[0, :, 0]) < 1e-3
    assert np.isfinite(beyond.pixels).all() and not beyond.sphere.measured[0]


def test_an_outline_that_is_no_circle_gives_no_reading():
    """The camera 0.19 m from the sphere, its prints cutting into the limb: the outline's points scatter 41 px
    about the best circle (every one an inlier, the 3-sigma bound as wide as the scatter). Old: y read as
    measured with lambda 0.250 for 0.526. The same sphere 0.6 m away is read (its outline within 0.3 px)."""
    near = Pose(np.array([
        [-0.3593389774345554, -0.9316264130185324, -0.05429296328725285],
        [0.9302408217822183, -0.36222509088065724, 0.058694097032349006],
        [-0.07434724464451434, -0.029414453976277035, 0.9967985137985741],
    ]), [0.02219965402816954, 0.008784633809640785, 0.18848556671579825])
    far = Pose(near.R, near.d * (0.6 / near.d[2]))
    near_reading, far_reading = (SphereMeter(CAMERA).measure(image) for image in rendered_images(Pose.stack([near, far])))
    assert np.isfinite(near_reading.pixels).all() and not near_reading.sphere.measured[0]
    radius = camera_map(Pose.stack([far]), TARGET.radius)[1][0]
    assert far_reading.sphere.measured[0] and abs(far_reading.sphere.radius[0] / radius - 1.0) < 0.01


def test_no_reading_when_the_prints_leave_the_image_or_the_sphere_is_absent():
    cut, behind, whole = Pose(np.eye(3), [0.4, 0.0, 0.8]), Pose(rot_y(np.pi), [0.0, 0.0, -1.0]), Pose(np.eye(3), [0.0, 0.0, 0.8])
    images = rendered_images(Pose.stack([cut, behind, whole]))  # its prints beyond the right border; behind; in view
    readings = [SphereMeter(CAMERA).measure(image) for image in images]
    assert [reading.sphere.measured[0] for reading in readings] == [False, False, True]


def test_rendered_sphere_measurement_against_the_camera_map():
    """Noise-free renders, fast settings, views in nf_sphere's default safe set: s and q1 within 1 mrad, q2
    within 2 mrad, lambda within 0.5% (medians; measured: 0.05, 0.12, 1.2 mrad and 0.2%).

    q2 is the centroids' error across the arrow over the chord between the prints
    (scripts/study_vision.py has the 200-pose figures).
    """
    poses = Pose.stack(visible_poses(40, seed=4))
    poses = poses[sphere_in_fov(CAMERA, poses, TARGET.radius) & SAFE.contains(*camera_map(poses, TARGET.radius))]
    assert len(poses) >= 10
    worlds = sphere_worlds(poses)
    with RenderedSensor(worlds, CAMERA) as sensor:
        y = sensor.measure(worlds.truth(worlds.all)).sphere
    Q, radius, centre = camera_map(poses, TARGET.radius)
    assert y.measured.all()
    s_err = np.median(angles(y.centre, centre))
    lambda_err = np.median(np.abs(y.radius / radius - 1))
    q1_err, q2_err = np.median(angles(y.Q[..., 0], Q[..., 0])), np.median(angles(y.Q[..., 1], Q[..., 1]))
    print(f"\nmedians over {len(poses)} poses: s {1e3 * s_err:.3f} mrad, lambda {100 * lambda_err:.3f}%, "
          f"q1 {1e3 * q1_err:.3f} mrad, q2 {1e3 * q2_err:.3f} mrad")
    assert s_err < 1e-3 and q1_err < 1e-3 and q2_err < 2e-3 and lambda_err < 5e-3


def test_camera_estimate_error_shows_in_the_measurement():
    """A 10% focal error rescales lambda and tilts s: the sensor uses the estimate, not the truth."""
    worlds = sphere_worlds(Pose.stack([Pose(rot_x(0.3) @ rot_z(0.3), [0.12, 0.05, 0.9])]))
    truth = worlds.truth(worlds.all)
    wrong = CAMERA.with_relative_error(focal=0.1)
    with RenderedSensor(worlds, CAMERA) as right_sensor, RenderedSensor(worlds, wrong) as wrong_sensor:
        right = right_sensor.measure(truth).sphere
        biased = wrong_sensor.measure(truth).sphere
    assert biased.radius[0] == pytest.approx(right.radius[0] / 1.1, rel=0.01)
    assert angle(biased.centre[0], right.centre[0]) > 5e-3


def test_the_reading_is_the_same_on_rgb_and_on_the_renderers_rgba_view():
    worlds = sphere_worlds(Pose.stack(visible_poses(1, seed=5)))
    worlds.load(0)
    with CameraRenderer(worlds.scene) as renderer:
        frame = renderer.frame()
        from_rgb = SphereMeter(CAMERA).measure(np.ascontiguousarray(frame[..., :3]))
        from_view = SphereMeter(CAMERA).measure(frame)
    assert from_rgb.sphere.measured[0]
    for a, b in zip(from_rgb.sphere, from_view.sphere):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("lam", [0.05, 0.4, 0.6, 0.8])
def test_how_far_the_prints_can_reach_beyond_the_outline(lam):
    """print_float_off against the sphere's own image: points of the spheres of radius rho and E rho (E the default
    print_extent) about a centre on the optical axis at rho / lambda, imaged; the farthest image radius of each,
    their difference (0.21 of the outline's radius far off, 2.1 at lambda 0.8: a fixed fraction dropped a close
    sphere's prints)."""
    focal, extent = 600.0, MarkedSphere().print_extent
    angles = np.linspace(0.0, np.pi, 200001)
    def image_radius(radius):  # the farthest image radius (px) of the sphere's points, seen from the origin
        points = np.column_stack([radius * np.sin(angles), 1.0 / lam + radius * np.cos(angles)])  # rho = 1
        return float(np.max(focal * points[:, 0] / points[:, 1]))
    outline = image_radius(1.0)
    assert print_float_off(outline, focal, extent) == pytest.approx(image_radius(extent) - outline, rel=1e-6)
    assert print_float_off(outline, focal, 1.01 / lam) == np.inf  # the larger sphere holds the camera
