"""The MuJoCo camera renders with exactly the intrinsics K (guards the axis flip)."""
import mujoco
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x, rot_y
from vsim.sim.scene import CAMERA_NAME, CAMERA_SHELL_GROUP, Scene
from vsim.targets import PolyhedronFace


def place(scene: Scene, pose: Pose) -> None:
    """The scene's MjData at rest with the target at ``pose`` in the camera (mj_forward done)."""
    scene.load(scene.states_at(Pose.stack([pose]))[0])


def render(scene: Scene) -> np.ndarray:
    renderer = mujoco.Renderer(scene.model, scene.camera.height, scene.camera.width)
    try:
        option = mujoco.MjvOption()
        option.geomgroup[CAMERA_SHELL_GROUP] = 0
        renderer.update_scene(scene.data, camera=CAMERA_NAME, scene_option=option)
        return renderer.render().copy()
    finally:
        renderer.close()


def marker_centroid(image: np.ndarray, rgb) -> tuple[float, float]:
    diff = np.abs(image.astype(float) - np.asarray(rgb, dtype=float)).sum(axis=2)
    ys, xs = np.nonzero(diff < 60)
    assert len(xs) > 10, "marker not found in the rendered image"
    return float(xs.mean()), float(ys.mean())


@pytest.mark.parametrize(
    "camera",
    [
        Camera(640, 480, fx=727.3, fy=800.0, cx=351.0, cy=221.5),  # fx != fy, off-centre
        Camera.from_focal_mm(320, 240, 6.0, (0.011, 0.01), (150.0, 130.0)),
    ],
    ids=["640x480", "320x240"],
)
def test_rendered_marker_lands_where_K_predicts(camera):
    target = PolyhedronFace()
    scene = Scene(target, camera)
    poses = [
        Pose(np.eye(3), [0.0, 0.0, 1.0]),
        Pose(rot_x(0.3) @ rot_y(-0.2), [0.08, -0.05, 0.9]),
        Pose(rot_y(0.4), [-0.1, 0.07, 1.3]),
    ]
    for pose in poses:
        place(scene, pose)
        image = render(scene)
        predicted = camera.project(pose.apply(target.points))
        for index, colour in enumerate(target.colours):
            u, v = marker_centroid(image, colour)
            assert abs(u - predicted[index, 0]) < 0.5 and abs(v - predicted[index, 1]) < 0.5, (
                f"feature {index}: rendered ({u:.2f}, {v:.2f}) vs K ({predicted[index, 0]:.2f}, "
                f"{predicted[index, 1]:.2f})"
            )


def test_image_axes_follow_opencv_convention():
    """A marker right of and below the optical axis appears right of and below the centre."""
    camera = Camera(320, 240, 600.0, 600.0, 160.0, 120.0)
    target = PolyhedronFace()
    scene = Scene(target, camera)
    place(scene, Pose(np.eye(3), [0.0, 0.0, 1.0]))
    image = render(scene)
    u, v = marker_centroid(image, target.colours[0])  # body point (+x, +y)
    assert u > camera.cx + 10 and v > camera.cy + 10
