"""PnP and the homography reconstruction on rendered, detected views, against the true poses.

A few seeded random poses each, one world per pose, measured in one call (scripts/study_vision.py
has the 200-pose figures).
"""
import numpy as np
import pytest

from conftest import load_script
from vsim.camera import Camera
from vsim.math.se3 import Pose, axis_angle_to_matrix, rot_x, rot_y
from vsim.run.runner import Simulation, build_target, scenario_poses
from vsim.run.sampling import in_view, sample_poses
from vsim.run.scenario import RandomPoseSpec, ScenarioError, load_scenario
from vsim.sensing.rendered import RenderedSensor
from vsim.sim.scene import Scene
from vsim.sim.worlds import Worlds
from vsim.targets import MarkedSphere, PointCloud, PolyhedronFace, TruncatedPyramid
from vsim.vision.fiducials import feature_tag_corners
from vsim.vision.homography import HomographyReconstructor, rotation_distance
from vsim.vision.pnp import estimate_pose, measured_pose

CAMERA = Camera.from_fovy(640, 480, np.deg2rad(45.0))
GOAL = Pose(rot_x(0.2) @ rot_y(-0.15), [0.02, -0.03, 1.0])


def random_poses(target, count: int, seed: int) -> Pose:
    rng = np.random.default_rng(seed)
    return Pose.stack(sample_poses(RandomPoseSpec(), CAMERA, target, [rng])[0] for _ in range(count))


def rendered(target, poses: Pose, **options):
    """The rendered sensor's measurement of one world per pose (n,) of a scene of ``target``."""
    worlds = Worlds(Scene(target, CAMERA), len(poses))
    worlds.reset(poses)
    with RenderedSensor(worlds, CAMERA, **options) as sensor:
        return sensor.measure(worlds.truth(worlds.all))


@pytest.mark.parametrize(
    "target, median_deg",
    [(PolyhedronFace(), 0.6), (TruncatedPyramid(), 0.6), (PointCloud(), 0.6)],
    ids=["polyhedron_face", "truncated_pyramid", "point_cloud"],
)
def test_pnp_on_rendered_detections_recovers_the_pose(target, median_deg):
    """The cloud's rotation median 0.04 deg here (0.7 deg with its former centred 0.042 m tags, whose corners
    a nearer card's edge pulled by ~1.5 px; that bound was 1 deg)."""
    poses = random_poses(target, 5, seed=11)
    measured = rendered(target, poses)
    estimate, solved = estimate_pose(measured.pixels, measured.visible, target.points, CAMERA)
    assert solved.all()
    translation = np.linalg.norm(estimate.d - poses.d, axis=-1)
    rotation = np.degrees(rotation_distance(estimate.R, poses.R))
    assert np.median(translation) < 2e-3 and max(translation) < 10e-3  # m
    assert np.median(rotation) < median_deg and max(rotation) < 3.0  # deg


@pytest.mark.parametrize("target", [PolyhedronFace(), TruncatedPyramid(), PointCloud()], ids=lambda t: t.kind)
def test_the_detected_tag_corners_are_the_projected_layout_and_one_tag_gives_the_pose(target):
    """The rendered sensor's tag corners, in the layout's order, lie on the projections of
    Target.tag_corners (but where a nearer card of the cloud hides a corner of a farther tag: the
    detector's quad then ends on the card's edge, 5.5 px off here). The pose from the corners of the face's
    or the pyramid's first tag alone (the others dropped) is within 3% of the distance and 2 deg of the
    truth; the cloud's 4.8 cm tags, 22 px across at 1.25 m, leave its rotation up to 1.7 deg off alone
    (10 deg with the former 4.2 cm tags), so the cloud's pose takes every tag found."""
    poses = random_poses(target, 4, seed=13)
    measured = rendered(target, poses)
    projected = CAMERA.project(poses.apply(target.tag_corners.reshape(-1, 3))).reshape(measured.tag_corners.shape)
    found = np.isfinite(measured.tag_corners).all(axis=(-1, -2))
    assert found[:, 0].all() and found.mean() > 0.9
    error = np.linalg.norm(measured.tag_corners - projected, axis=-1)[found]
    assert np.median(error) < 0.3 and (error.max() < 1.5 or target.kind == "point_cloud")  # px
    tags = measured.tag_corners.copy()
    if target.kind != "point_cloud":
        tags[:, 1:] = np.nan
    estimate, known = measured_pose(measured.replace(tag_corners=tags), CAMERA, target)
    assert known.all()
    assert (np.linalg.norm(estimate.d - poses.d, axis=-1) < 0.03 * np.linalg.norm(poses.d, axis=-1)).all()
    assert np.degrees(rotation_distance(estimate.R, poses.R)).max() < 2.0


def test_homography_on_rendered_views_recovers_R_e_and_alpha():
    """Noise-free renders of the truncated pyramid: R_e = R R*^T and alpha = z / z* (eq. 7)."""
    target = TruncatedPyramid()
    poses = random_poses(target, 8, seed=12)
    goal = rendered(target, Pose.stack([GOAL]))
    reconstructor = HomographyReconstructor(CAMERA, goal.pixels, target.points)
    found = reconstructor.reconstruct(rendered(target, poses).pixels, np.zeros(len(poses), dtype=int))
    assert found.valid.all()
    rotation = np.degrees(rotation_distance(found.rotation, poses.R @ GOAL.R.T))
    alpha = np.abs(found.alpha / (poses.d[:, 2] / GOAL.d[2]) - 1.0)
    assert np.median(rotation) < 0.5 and max(rotation) < 2.0  # deg
    assert np.median(alpha) < 5e-3


@pytest.mark.parametrize("target", [MarkedSphere(), TruncatedPyramid()], ids=lambda t: t.kind)
def test_no_target_in_view_gives_all_features_missing_and_no_sphere(target):
    behind, aside = Pose(rot_y(np.pi), [0.0, 0.0, -1.0]), Pose(np.eye(3), [3.0, 0.0, 1.0])
    measured = rendered(target, Pose.stack([behind, aside]))
    assert not measured.visible.any() and np.isnan(measured.pixels).all()
    assert (measured.sphere is None) == (target.kind != "marked_sphere")
    if measured.sphere is not None:
        assert not measured.sphere.measured.any() and np.isnan(measured.sphere.Q).all()


# --- why a tag is missed: scripts/study_vision.py's ground truth of each feature's tag --------------


def test_the_study_tells_clipped_occluded_and_resolution_of_each_tag():
    """Square on at 0.5 m every face tag is inside and unhidden, 0.065 m x fx / 0.5 m / 6 cells per cell; a
    pyramid's base vertex 20 px from the image's right edge has its tag (beyond the vertex) clipped; the
    point cloud seen 45 deg along its diagonal hides a far tag behind a near plate."""
    study = load_script("study_vision")
    face = PolyhedronFace()
    space = study.Workspace("polyhedron_face", CAMERA, 0.3, 1.0, 60.0)
    views = study.tag_views(space, face, Pose.stack([Pose(np.eye(3), [0.0, 0.0, 0.5])]))
    assert views.inside.all() and views.unoccluded.all()
    np.testing.assert_allclose(views.pixels_per_cell, face.tag_side * CAMERA.fx / 0.5 / 6, rtol=1e-9)

    pyramid = TruncatedPyramid()
    vertex = pyramid.points[4]  # (0.14, 0.14, 0.04): its tag lies beyond it along +x and +y
    depth = 1.0 + vertex[2]
    shift = (CAMERA.width - 20.0 - CAMERA.cx) * depth / CAMERA.fx - vertex[0]
    views = study.tag_views(study.Workspace("truncated_pyramid", CAMERA, 0.5, 2.0, 45.0), pyramid, Pose.stack([Pose(np.eye(3), [shift, 0.0, 1.0])]))
    assert CAMERA.in_image(CAMERA.project(Pose(np.eye(3), [shift, 0.0, 1.0]).apply(pyramid.points)), 10.0).all()
    assert not views.inside[0, 4] and views.inside[0, :4].all() and views.unoccluded.all()

    cloud = PointCloud()
    turn = axis_angle_to_matrix(np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0), np.deg2rad(45.0))
    views = study.tag_views(study.Workspace("point_cloud", CAMERA, 0.3, 1.0, 60.0), cloud, Pose.stack([Pose(turn, [0.0, 0.0, 0.6])]))
    assert views.inside.all()
    assert not views.unoccluded.all() and views.unoccluded[:, :2].all()  # the near plates are never hidden


@pytest.mark.parametrize("turn", [np.eye(3), rot_x(0.175), rot_x(-0.175), rot_y(0.175), rot_y(-0.175)],
                         ids=["square_on", "x+10deg", "x-10deg", "y+10deg", "y-10deg"])
def test_the_clouds_nearer_cards_leave_every_tag_clear_near_its_axis(turn):
    """The cloud 0.6 m ahead, square on or turned 10 deg about x or y: every tag unhidden and every feature
    found within 0.3 px of its projection (0.13 px measured). With centred tags of the former 0.042 m side,
    a nearer card's edge pulled the farther tags' corners by 1.6 px square on (features 0.52 px off) and
    hid one from 5 deg about y."""
    study = load_script("study_vision")
    cloud = PointCloud()
    pose = Pose.stack([Pose(turn, [0.0, 0.0, 0.6])])
    views = study.tag_views(study.Workspace("point_cloud", CAMERA, 0.3, 1.0, 60.0), cloud, pose)
    assert views.inside.all() and views.unoccluded.all()
    measured = rendered(cloud, pose)
    assert measured.visible.all()
    assert np.linalg.norm(measured.pixels - CAMERA.project(pose.apply(cloud.points)), axis=-1).max() < 0.3


def test_the_studys_viewing_angle_adds_the_rays_angle_to_the_tilt():
    """On the optical axis the viewing angle is the tilt; square on but placed on a ray 20 deg off the axis, it
    is 20 deg; tilted 30 deg away from that ray, 50 deg."""
    study = load_script("study_vision")
    ray = np.array([np.sin(np.deg2rad(20.0)), 0.0, np.cos(np.deg2rad(20.0))])
    poses = Pose.stack([Pose(rot_x(np.deg2rad(40.0)), [0.0, 0.0, 1.0]), Pose(np.eye(3), ray), Pose(rot_y(np.deg2rad(-30.0)), ray)])
    np.testing.assert_allclose(study.viewing_angles(poses), [40.0, 20.0, 50.0], atol=1e-9)


def test_the_studys_poses_are_tilted_off_their_line_of_sight():
    """The study's tilt is the viewing angle at the target's origin, as the tests' (centred) targets have it,
    wherever in the image the pose was placed; the smallest rotation to a ray takes e3 onto it, also on the axis."""
    study = load_script("study_vision")
    space = study.Workspace("polyhedron_face", CAMERA, 0.3, 1.0, 75.0)
    poses, tilts = study.draw_poses(space, PolyhedronFace(), 40, np.random.default_rng(3))
    np.testing.assert_allclose(study.viewing_angles(poses), tilts, atol=1e-6)
    assert tilts.max() > 60.0  # the drawn tilts reach towards the largest
    for ray in ([0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [-0.3, 0.4, np.sqrt(0.75)]):
        R = study.line_of_sight(np.array(ray))
        np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], ray, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_the_studys_viewing_angle_at_the_spheres_mark_is_90_deg_at_the_limb():
    """A sphere of radius rho, its centre 1 m ahead, turned by theta about x: the mark b = d - rho r3 lies on the
    limb, where the line of sight grazes the sphere, when cos(theta) = rho / ||d||; square on, the mark faces the
    camera (0 deg); the angle at the origin is theta itself."""
    study = load_script("study_vision")
    rho = 0.1
    limb = np.arccos(rho / 1.0)
    poses = Pose.stack([Pose(rot_x(angle), [0.0, 0.0, 1.0]) for angle in (0.0, np.deg2rad(30.0), limb)])
    mark = [0.0, 0.0, -rho]
    cosine = (np.cos(np.deg2rad(30.0)) - rho) / np.hypot(rho * np.sin(np.deg2rad(30.0)), 1.0 - rho * np.cos(np.deg2rad(30.0)))
    np.testing.assert_allclose(study.viewing_angles(poses, mark), [0.0, np.degrees(np.arccos(cosine)), 90.0], atol=1e-9)
    np.testing.assert_allclose(study.viewing_angles(poses), np.degrees([0.0, np.deg2rad(30.0), limb]), atol=1e-9)


def test_random_poses_for_the_rendered_camera_keep_the_tag_of_every_feature_whole_in_the_image():
    """The pyramid's base tags lie beyond their vertices, so a vertex 60 px inside the image can carry a tag cut by
    its border, which the detector does not read (seed 0's goal of env_pyramid.yaml as the analytic sensor draws it:
    x2_0's tag reaches past the last row). With the rendered camera the draws keep every feature's tag whole."""
    analytic = load_scenario("env_pyramid")
    camera, target = analytic.camera.camera(), build_target(analytic)
    _, goal = scenario_poses(analytic, camera, target, [0])
    tags = feature_tag_corners(target)
    assert in_view(goal, camera, target, 60.0).all() and not in_view(goal, camera, target, 60.0, tags).any()
    scenario = load_scenario("env_pyramid", ["sensing.mode=rendered"])
    with pytest.raises(ScenarioError, match=r"^goal: controller 'ibvs' needs every feature seen .* misses x2_0 there"):
        Simulation(scenario, poses=(goal, goal))
    simulation = Simulation(scenario)  # its own draws: the goal view's every tag read
    try:
        assert simulation.controller.goal.all_visible.all()
        for pose in (simulation.initial_pose, simulation.goal_pose):
            assert in_view(pose, camera, target, 40.0, tags).all()
    finally:
        simulation.close()


def test_a_single_tags_ambiguous_view_gives_no_pose():
    """One face tag seen small and far at the image's corner: its two planar poses reproject about as well
    (1.35 times apart), and IPPE's better one was 120 deg off the truth, reported as known. Now no pose."""
    truth = Pose(  # pose 47 of a probe's random draws (the view is sensitive to it: it is given to full precision)
        np.array([
            [-0.8299112557801911, -0.055710910676758964, 0.5551068383301655],
            [-0.36722273014119866, -0.6945050745370978, -0.6187165489219314],
            [0.41999377852176656, -0.7173276767794384, 0.5559192658374261],
        ]),
        [0.7583703528423538, 0.5306128663684103, 1.3958291703968293],
    )
    face = PolyhedronFace()
    camera = Camera.from_fovy(640, 480, np.deg2rad(45.0))
    worlds = Worlds(Scene(face, camera), 1)
    worlds.reset(Pose.stack([truth]))
    with RenderedSensor(worlds, camera) as sensor:
        measured = sensor.measure(worlds.truth(worlds.all))
    assert measured.visible[0].tolist() == [False, False, False, True]
    _, known = measured_pose(measured, camera, face)
    assert not known[0]
