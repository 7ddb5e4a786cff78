"""CameraRenderer: eye view without the camera shell, depth, segmentation, overview, life cycle."""
import multiprocessing

import mujoco
import numpy as np
import pytest

from vsim.camera import Camera
from vsim.math.se3 import Pose, rot_x
from vsim.sim.render import (
    DEFAULT_MESH,
    FAST,
    SILHOUETTE_MESH,
    CameraRenderer,
    RenderError,
    render_settings,
)
from vsim.sim.scene import CAMERA_NAME, CAMERA_SHELL_GROUP, Scene, joint_velocity
from vsim.targets import MarkedSphere, PolyhedronFace

CAMERA = Camera(320, 240, 300.0, 300.0, 160.0, 120.0)
POSE = Pose(rot_x(0.2), [0.02, -0.01, 0.8])


def place(scene: Scene, pose: Pose) -> None:
    """The scene's MjData at rest with the target at ``pose`` in the camera."""
    scene.load(scene.states_at(Pose.stack([pose]))[0])


def make_scene(target=PolyhedronFace(), camera=CAMERA) -> Scene:
    scene = Scene(target, camera)
    place(scene, POSE)
    return scene


def shell_geoms(scene: Scene) -> set[int]:
    return {g for g in range(scene.model.ngeom) if scene.model.geom_group[g] == CAMERA_SHELL_GROUP}


def test_rgb_is_an_image_of_the_camera_size_and_shows_the_printed_tags():
    """Black ink on white cards where the tags project (a tag's centre cell is black or white, its
    border black)."""
    target = PolyhedronFace()
    scene = make_scene(target)
    with CameraRenderer(scene) as renderer:
        image = renderer.rgb()
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    grey = image.mean(axis=-1)
    for sheet in target.sheets:
        (tag,) = sheet.tags
        border = sheet.to_body(tag.centre + 0.45 * tag.side * np.array([1.0, 0.0]))  # in the black border
        card = sheet.to_body(tag.centre + 0.58 * tag.side * np.array([1.0, 0.0]))  # in the quiet zone
        (u, v), (uc, vc) = CAMERA.project(POSE.apply(np.stack([border, card])))
        assert grey[int(round(v)), int(round(u))] < 60 and grey[int(round(vc)), int(round(uc))] > 170


def test_the_eye_view_hides_the_camera_shell_group():
    """The shell sits behind the eye (and is back-face culled); moved in front of it, it shows
    in a plain render of every group, but not through CameraRenderer."""
    scene = make_scene()
    shell = sorted(shell_geoms(scene))
    scene.model.geom_pos[shell[0]] = [0.0, 0.0, 0.3]  # the shell box 0.3 m in front of the eye
    mujoco.mj_forward(scene.model, scene.data)
    option = mujoco.MjvOption()
    option.geomgroup[:] = 1
    plain = mujoco.Renderer(scene.model, 240, 320)
    try:
        plain.enable_segmentation_rendering()
        plain.update_scene(scene.data, camera=CAMERA_NAME, scene_option=option)
        seen_plain = set(np.unique(plain.render()[..., 0]).tolist())
    finally:
        plain.close()
    with CameraRenderer(scene) as renderer:
        seen_eye = set(np.unique(renderer.segmentation()).tolist())
    assert shell[0] in seen_plain
    assert not seen_eye & set(shell)


def test_segmentation_puts_each_tag_card_where_its_feature_projects():
    target = PolyhedronFace()
    scene = make_scene(target)
    with CameraRenderer(scene) as renderer:
        ids = renderer.segmentation()
    assert ids.shape == (240, 320) and ids.dtype == np.int32
    projected = CAMERA.project(POSE.apply(target.points))
    for k, (u, v) in enumerate(projected):
        assert ids[int(round(v)), int(round(u))] == scene.model.geom(f"print_{k}").id
    assert ids[0, 0] == scene.model.geom("backdrop").id


def test_depth_is_z_along_the_optical_axis():
    scene = make_scene()
    with CameraRenderer(scene) as renderer:
        depth = renderer.depth()
    u, v = CAMERA.project(POSE.apply(np.zeros((1, 3))))[0]  # the face's centre (a point on the face)
    assert depth.shape == (240, 320)
    assert abs(depth[int(round(v)), int(round(u))] - POSE.d[2]) < 2e-3
    assert depth[0, 0] > POSE.d[2] + 0.3  # the backdrop, behind the target


def test_overview_has_the_requested_size_and_shows_the_camera_body():
    scene = make_scene()
    with CameraRenderer(scene) as renderer:
        wide = renderer.overview(400, 300)
        place(scene, Pose(np.eye(3), [0.0, 0.0, 50.0]))  # the camera far away, out of view
        without_camera = renderer.overview(400, 300)
    assert wide.shape == (300, 400, 3) and wide.std() > 5.0
    assert not np.array_equal(wide, without_camera)


def test_image_follows_the_state_after_a_physics_step_without_mj_forward():
    """After mj_step, MuJoCo's camera pose is that of the previous state; the renderer recomputes it."""
    scene = Scene(PolyhedronFace(), CAMERA)
    state = scene.states_at(Pose.stack([POSE]))[0]
    state[scene.qvel_columns] = joint_velocity(state[scene.qpos_columns], np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0]))
    scene.load(state)
    with CameraRenderer(scene) as renderer:
        before = renderer.rgb()
        for _ in range(50):
            mujoco.mj_step(scene.model, scene.data)
        moved = renderer.rgb()
        stepped = np.empty(scene.state_size)
        mujoco.mj_getState(scene.model, scene.data, stepped, Scene.STATE)
        scene.load(stepped)  # same state, fresh kinematics (mj_forward)
        reference = renderer.rgb()
    assert not np.array_equal(before, moved)
    assert np.array_equal(moved, reference)


def test_renderer_is_lazy_closes_idempotently_and_refuses_after_close():
    scene = make_scene()
    renderer = CameraRenderer(scene)
    assert renderer._eye is None  # no GL context until the first image
    renderer.rgb()
    assert renderer._eye is not None
    renderer.close()
    renderer.close()
    with pytest.raises(RenderError, match="after close"):
        renderer.rgb()


def test_creating_a_renderer_leaves_the_models_visual_settings_as_they_were():
    scene = make_scene(MarkedSphere())
    before = (scene.model.vis.global_.offwidth, scene.model.vis.quality.offsamples, scene.model.vis.quality.numslices)
    with CameraRenderer(scene, pretty=True) as renderer:
        renderer.rgb()
        renderer.overview(200, 150)
    after = (scene.model.vis.global_.offwidth, scene.model.vis.quality.offsamples, scene.model.vis.quality.numslices)
    assert before == after


def test_fast_and_pretty_settings():
    assert render_settings(PolyhedronFace()) == FAST and FAST.mesh == DEFAULT_MESH
    assert render_settings(MarkedSphere()).mesh == SILHOUETTE_MESH
    pretty = render_settings(PolyhedronFace(), pretty=True)
    assert pretty.shadows and pretty.offsamples > 0
    scene = make_scene()
    with CameraRenderer(scene) as fast, CameraRenderer(scene, pretty=True) as nice:
        colours_fast = len(np.unique(fast.rgb().reshape(-1, 3), axis=0))
        colours_nice = len(np.unique(nice.rgb().reshape(-1, 3), axis=0))
    assert colours_nice > colours_fast  # multisampled edges blend colours


def _render_in_child(renderer: CameraRenderer, queue) -> None:
    try:
        renderer.rgb()
        queue.put("rendered")
    except RenderError as error:
        queue.put(f"RenderError: {error}")


def test_a_forked_child_of_a_process_with_a_gl_context_refuses_instead_of_hanging():
    scene = make_scene()
    with CameraRenderer(scene) as renderer:
        renderer.rgb()  # this process now holds a GL context
        context = multiprocessing.get_context("fork")
        queue = context.Queue()
        child = context.Process(target=_render_in_child, args=(renderer, queue))
        child.start()
        child.join(timeout=30)
        if child.is_alive():
            child.kill()
            pytest.fail("the forked child hung instead of refusing to render")
    assert queue.get(timeout=5).startswith("RenderError: a GL context was created in parent process")


def test_frame_is_the_rgb_image_as_a_read_only_rgba_view_that_the_next_image_overwrites():
    """frame(): the same pixels as rgb(), no copy (the GL buffer's rows reversed by strides);
    rgb() images are the caller's to keep."""
    scene = make_scene()
    with CameraRenderer(scene) as renderer:
        first_rgb, first_frame = renderer.rgb(), renderer.frame()
        kept = first_frame.copy()
        assert first_frame.shape == (240, 320, 4) and first_frame.dtype == np.uint8
        assert np.array_equal(first_frame[..., :3], first_rgb)
        assert not first_frame.flags.writeable and first_frame.strides[0] < 0
        place(scene, Pose(rot_x(-0.2), [0.05, 0.02, 0.9]))
        second_rgb, second_frame = renderer.rgb(), renderer.frame()
    assert np.shares_memory(first_frame, second_frame)
    assert np.array_equal(first_frame, second_frame) and not np.array_equal(kept, second_frame)
    assert np.array_equal(second_frame[..., :3], second_rgb) and not np.array_equal(first_rgb, second_rgb)
