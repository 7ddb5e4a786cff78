"""The MuJoCo camera renders with exactly the intrinsics K (guards the axis flip): the printed tags'
corners, found by OpenCV's ArUco detector, land where K projects them."""
import cv2
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, rot_y
from vsim.sim.render import CameraRenderer
from vsim.sim.scene import Scene
from vsim.targets import PolyhedronFace
from vsim.vision.fiducials import TagDetector, TagLayout


def place(scene: Scene, pose: Pose) -> None:
    """The scene's MjData at rest with the target at ``pose`` in the camera (mj_forward done)."""
    scene.load(scene.states_at(Pose.stack([pose]))[0])


def render(scene: Scene) -> np.ndarray:
    """The eye view with the rendered sensor's settings (vsim.sim.render.CameraRenderer: no multisampling)."""
    with CameraRenderer(scene) as renderer:
        return renderer.rgb()


def tag_corners(image: np.ndarray, target) -> np.ndarray:
    """(T, 4, 2) the target's tag corners found in the image (each must be found)."""
    corners = TagDetector(TagLayout.of(target)).corners(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY))
    assert np.isfinite(corners).all(), "a tag was not found in the rendered image"
    return corners


def printed_corners(target) -> np.ndarray:
    """(T, 4, 3) the tags' corners in the target's body frame."""
    return np.array([sheet.to_body(tag.corners()) for sheet in target.sheets for tag in sheet.tags])


@pytest.mark.parametrize(
    "camera",
    [
        Camera(640, 480, fx=727.3, fy=800.0, cx=351.0, cy=221.5),  # fx != fy, off-centre
        Camera.from_focal_mm(320, 240, 6.0, (0.011, 0.01), (150.0, 130.0)),
    ],
    ids=["640x480", "320x240"],
)
def test_rendered_tag_corners_land_where_K_predicts(camera):
    target = PolyhedronFace()
    scene = Scene(target, camera)
    poses = [
        Pose(np.eye(3), [0.0, 0.0, 1.0]),
        Pose(rot_x(0.3) @ rot_y(-0.2), [0.08, -0.05, 0.9]),
        Pose(rot_y(0.4), [-0.1, 0.07, 1.3]),
    ]
    for pose in poses:
        place(scene, pose)
        found = tag_corners(render(scene), target)
        predicted = camera.project(pose.apply(printed_corners(target)))
        error = np.linalg.norm(found - predicted, axis=-1)
        assert np.median(error) < 0.3 and error.max() < 0.7, f"corner errors (px): {np.round(error, 2)}"


def test_image_axes_follow_opencv_convention():
    """The tag of the feature right of and below the optical axis appears right of and below the centre,
    its corners in OpenCV's order (clockwise in the image from top-left: the print is not mirrored)."""
    camera = Camera(320, 240, 600.0, 600.0, 160.0, 120.0)
    target = PolyhedronFace()
    scene = Scene(target, camera)
    place(scene, Pose(np.eye(3), [0.0, 0.0, 1.0]))
    corners = tag_corners(render(scene), target)[0]  # feature 0's tag: body point (+x, +y)
    assert corners[:, 0].min() > camera.cx and corners[:, 1].min() > camera.cy
    top_left, top_right, bottom_right, bottom_left = corners
    assert top_right[0] > top_left[0] and bottom_left[1] > top_left[1] and bottom_right[0] > bottom_left[0]


@pytest.mark.parametrize("fraction", [0.3, 0.7])
def test_a_pixel_is_drawn_where_its_centre_is_covered_so_the_image_spans_half_a_pixel_beyond_its_centres(fraction):
    """MuJoCo draws pixel (u, v) where the surface covers the point (u, v): a card's right edge projected at
    u = 371 + fraction has column 371 as its last. So the image covers [-0.5, W - 0.5] x [-0.5, H - 0.5], the
    edges Camera.border_margin measures to (old: [0, W] x [0, H], half a pixel off: a point at u = 639.8 of a
    640-wide image, beyond its last pixel, was in view)."""
    camera = Camera(640, 480, 600.0, 600.0, 320.0, 240.0)
    target = PolyhedronFace()
    sheet = target.sheets[0]
    scene = Scene(target, camera)
    edge_x = sheet.plate_vertices()[1, 0]  # the printed face's right edge (body x), the face straight ahead
    depth = 1.0
    shift = (371.0 + fraction - camera.cx) * depth / camera.fx - edge_x  # the body x moved so the edge lands there
    pose = Pose(np.eye(3), [shift, 0.0, depth])
    place(scene, pose)
    with CameraRenderer(scene) as renderer:
        segmentation = renderer.segmentation()
    geom = scene.model.geom(sheet.name).id
    row = int(round(camera.cy + camera.fy * sheet.centre[1] / depth))  # the card's middle row
    drawn = np.flatnonzero(segmentation[row] == geom)
    assert drawn.max() == 371
    assert camera.border_margin(np.array([camera.width - 1.0, 240.0])) == 0.5
    assert camera.border_margin(np.array([camera.width - 0.5, 240.0])) == 0.0 > camera.border_margin(np.array([639.8, 240.0]))
    assert camera.border_margin(np.array([-0.3, 240.0])) == pytest.approx(0.2)
