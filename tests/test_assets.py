"""assets/: the MJCF scenes vsim loads are what scripts/write_assets.py writes; the model a scenario steps
is the asset with the scenario's values set, and `vsim export` writes it so that MuJoCo loads the same
model back (masses, inertias, damping, actuators, cameras, lights) and steps it to the same state."""
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import load_script

import vsim  # noqa: F401  (before mujoco renders)
from vsim.cli import main
from vsim.run.runner import Simulation, build_target, scenario_poses, scenario_spec
from vsim.run.scenario import load_scenario
from vsim.sim.scene import ASSET_DIR, BodyParams, Scene, asset_file, camera_qpos
from vsim.targets import TARGETS

ROOT = Path(__file__).resolve().parent.parent
write_assets = load_script("write_assets")


def test_assets_are_what_the_script_writes(tmp_path):
    written = write_assets.write_assets(tmp_path)
    names = sorted(str(path.relative_to(tmp_path)) for path in tmp_path.rglob("*") if path.is_file())
    bundled = sorted(str(path.relative_to(ASSET_DIR)) for path in ASSET_DIR.rglob("*") if path.is_file())
    assert names == bundled and len(written) == len(TARGETS) + 1
    for name in names:
        assert (tmp_path / name).read_bytes() == (ASSET_DIR / name).read_bytes(), name


#: Equal bit for bit: the camera body's physics, its actuators, the cameras, lights and textures.
EXACT = [
    "dof_damping", "dof_armature", "jnt_type", "actuator_gear", "actuator_trntype", "actuator_ctrlrange",
    "actuator_ctrllimited", "cam_pos", "cam_quat", "cam_resolution",
    "light_pos", "light_dir", "light_type", "light_diffuse", "light_castshadow", "geom_rgba", "tex_data",
]
#: MuJoCo writes MJCF numbers with 6 significant digits: what a scenario derives (the eye's focal length
#: and sensor size from its K, the target's geometry) is equal to 1e-5, relative (the eye to 5e-7: 0.0002 px at 640x480;
#: the fixed target's mass, computed from its geometry, moves no state). A scenario's own decimals (mass,
#: inertia, damping, time step) go through exactly.
CLOSE = [
    "body_mass", "body_inertia", "body_pos", "body_quat", "body_ipos", "geom_size", "geom_pos", "mesh_vert",
    "cam_fovy", "cam_intrinsic", "cam_sensorsize",
]


def compiled_equal(a: mujoco.MjModel, b: mujoco.MjModel) -> None:
    """The model's physics and the parts a user sees (cameras, lights, textures) agree."""
    assert (a.nbody, a.njnt, a.nu, a.ncam, a.nlight, a.ngeom, a.ntex) == (b.nbody, b.njnt, b.nu, b.ncam, b.nlight, b.ngeom, b.ntex)
    for name in EXACT:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for name in CLOSE:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-5, atol=1e-9, err_msg=name)
    camera = mujoco.mj_name2id(a, mujoco.mjtObj.mjOBJ_BODY, "camera")
    assert (a.body_mass[camera], *a.body_inertia[camera]) == (b.body_mass[camera], *b.body_inertia[camera])
    np.testing.assert_array_equal([a.opt.timestep, a.opt.disableflags, *a.opt.gravity], [b.opt.timestep, b.opt.disableflags, *b.opt.gravity])


@pytest.mark.parametrize("kind", sorted(TARGETS))
def test_an_asset_loads_as_the_scene_with_the_defaults(kind):
    """configure() on an asset file with the default target, camera and body changes nothing."""
    scene = Scene(TARGETS[kind](), write_assets.DEFAULT_CAMERA, BodyParams())
    compiled_equal(mujoco.MjModel.from_xml_path(str(asset_file(kind))), scene.model)


def test_the_scene_keeps_its_joint_damping_and_disabled_phases_in_the_mjcf():
    text = asset_file("polyhedron_face").read_text()
    model = mujoco.MjModel.from_xml_path(str(asset_file("polyhedron_face")))
    assert 'damping="' in text and model.dof_damping.min() > 0
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT


SCENARIO = ROOT / "scenarios" / "paper000" / "fig2a_nf_damped.yaml"
SETTINGS = ["dynamics.mass=2.5", "dynamics.inertia=[0.02,0.03,0.04]", "dynamics.linear_damping=3.5", "camera.fovy_deg=50"]


def stepped_state(model: mujoco.MjModel, state: np.ndarray) -> np.ndarray:
    """``state`` after 200 steps of ``model`` under a constant wrench."""
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, state, Scene.STATE)
    data.ctrl[:] = [0.3, -0.2, 0.5, 0.01, 0.02, -0.03]
    for _ in range(200):
        mujoco.mj_step(model, data)
    after = np.empty_like(state)
    mujoco.mj_getState(model, data, after, Scene.STATE)
    return after


def test_export_writes_the_model_the_run_steps(tmp_path):
    out = tmp_path / "scene.xml"
    assert main(["export", str(SCENARIO), str(out), "--quiet", *[f"--set={s}" for s in SETTINGS]]) == 0
    scenario = load_scenario(SCENARIO, SETTINGS)
    simulation = Simulation(scenario)
    try:
        stepped = simulation.scene.model
        exported = mujoco.MjModel.from_xml_path(str(out))
        assert stepped.light_castshadow.any() and not exported.light_castshadow.any()  # as vsim renders it: no shadows
        exported.light_castshadow[:] = stepped.light_castshadow
        compiled_equal(exported, stepped)
        assert exported.body("camera").mass[0] == 2.5
        # the same state stepped by both models: equal bit for bit
        start = simulation.worlds.states[0]
        after_stepped, after_exported = (stepped_state(model, start) for model in (stepped, exported))
        assert not np.array_equal(after_stepped, start)
        np.testing.assert_array_equal(after_stepped, after_exported)
    finally:
        simulation.close()


def test_the_exported_xml_opens_in_mujoco_from_another_folder(tmp_path):
    out = tmp_path / "exported" / "scene.xml"
    out.parent.mkdir()
    assert main(["export", str(SCENARIO), str(out), "--quiet"]) == 0
    code = "import mujoco, sys; m = mujoco.MjModel.from_xml_path(sys.argv[1]); print(m.ntex, m.nu)"
    done = subprocess.run([sys.executable, "-c", code, str(out)], cwd="/", capture_output=True, text=True, check=True)
    model = scenario_spec(load_scenario(SCENARIO)).compile()
    assert done.stdout.split() == [str(model.ntex), str(model.nu)]


@pytest.mark.parametrize("inertia", [
    [0.25 * 0.05**2 / 12, 0.25 * 0.08**2 / 12, 0.25 * (0.05**2 + 0.08**2) / 12],  # a plate: Iz over Ix + Iy by 2.7e-20
    [5.208333e-05, 0.0001333333, 0.0001854166],  # rigid, but not at 6 digits: 5.20833e-05 + 0.000133333 < 0.000185417
])
def test_a_thin_plates_inertia_runs_and_exports_a_file_mujoco_loads(tmp_path, inertia):
    """Old: the first was a traceback in `vsim run` and `vsim export` (MuJoCo's exact A + B >= C against the
    scenario's slack of 1e-12); the second exported (exit 0) a file MuJoCo refused to load."""
    setting = f"dynamics.inertia=[{', '.join(repr(value) for value in inertia)}]"
    assert main(["run", str(SCENARIO), "--quiet", "--set", "duration_s=0.05", "--set", setting]) == 0
    out = tmp_path / "plate.xml"
    assert main(["export", str(SCENARIO), str(out), "--quiet", "--set", setting]) == 0
    exported = mujoco.MjModel.from_xml_path(str(out)).body("camera").inertia
    assert np.allclose(exported, inertia, rtol=1e-5) and exported[0] + exported[1] >= exported[2]


def test_export_refuses_a_path_that_is_not_xml(tmp_path, capsys):
    assert main(["export", str(SCENARIO), str(tmp_path / "scene.txt")]) == 2
    assert "error: OUT" in capsys.readouterr().err and not (tmp_path / "scene.txt").exists()


def test_export_refuses_to_write_over_its_own_scenario(tmp_path, capsys):
    """Old: `vsim export scen.xml scen.xml` replaced the scenario file it read with the model (exit 0)."""
    scenario = tmp_path / "scen.xml"
    scenario.write_text(SCENARIO.read_text())
    assert main(["export", str(scenario), str(scenario)]) == 2
    assert capsys.readouterr().err == f"error: OUT {scenario}: the input SCENARIO; give each output its own path\n"
    assert scenario.read_text() == SCENARIO.read_text() and not (tmp_path / "textures").exists()


@pytest.mark.parametrize("sets", [[], ["sensing.mode=rendered", "sensing.shadows=true"]])
def test_the_exported_xml_renders_the_eye_image_vsim_renders(tmp_path, sets):
    """MuJoCo's own renderer of the exported file draws vsim's eye image (within its 6-digit rounding of the
    intrinsics): the file carries vsim's multisamples, shadow map, mesh quality and the lights' shadows. Old: the
    key light cast shadows and the buffer was multisampled, 10% of the pixels over 10 levels off."""
    from vsim.sim.render import CameraRenderer

    out = tmp_path / "scene.xml"
    assert main(["export", "quickstart", str(out), "--quiet", *[f"--set={s}" for s in sets]]) == 0
    simulation = Simulation(load_scenario("quickstart", sets))
    try:
        simulation.worlds.load(0)
        with CameraRenderer(simulation.scene, shadows=simulation.scenario.sensing.shadows) as renderer:
            ours = renderer.rgb()
        model = mujoco.MjModel.from_xml_path(str(out))
        data = mujoco.MjData(model)
        mujoco.mj_setState(model, data, simulation.worlds.states[0], Scene.STATE)
        mujoco.mj_forward(model, data)
        with mujoco.Renderer(model, *simulation.camera.size[::-1].astype(int)) as plain:
            plain.update_scene(data, camera="eye")
            theirs = plain.render()
        assert np.abs(theirs.astype(int) - ours.astype(int)).max() <= 2
    finally:
        simulation.close()


def test_the_exported_keyframe_is_the_runs_start(tmp_path):
    """Old: the file had no keyframe, MuJoCo's viewer opened it with the camera body at the origin, inside the target.
    Its keyframe "initial" is the state a run starts from: here a random start, the scenario seed's draw."""
    out = tmp_path / "scene.xml"
    assert main(["export", "env_face", str(out), "--quiet", "--set=seed=7"]) == 0
    scenario = load_scenario("env_face", ["seed=7"])
    (initial,), _ = scenario_poses(scenario, scenario.sensor_camera(), build_target(scenario), [scenario.seed])
    model = mujoco.MjModel.from_xml_path(str(out))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("initial").id)
    np.testing.assert_allclose(data.qpos, camera_qpos(initial.inverse()), rtol=1e-5, atol=1e-6)  # MJCF's 6 digits
    assert data.time == 0.0 and not data.qvel.any()


def test_export_names_the_image_effects_the_model_cannot_carry(tmp_path, capsys):
    """Old: the rendered camera's distortion and gamma were dropped without a word (MuJoCo's render of the file is
    the ideal pinhole image); the shadows the model carries are not named."""
    effects = ["sensing.mode=rendered", "sensing.distortion=[-0.3,0.05]", "sensing.gamma=2", "sensing.shadows=true"]
    assert main(["export", "quickstart", str(tmp_path / "scene.xml"), *[f"--set={s}" for s in effects]]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    assert notes == [
        "note: the MJCF cannot carry sensing.gamma, sensing.distortion (vsim applies them to MuJoCo's image): MuJoCo's "
        "render of the file is the camera's ideal pinhole image",
        PLANT_NOTES["twist"],
    ]
    assert main(["export", "quickstart", str(tmp_path / "scene.xml"), "--set=sensing.mode=rendered", "--set=sensing.shadows=true"]) == 0
    assert [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")] == [PLANT_NOTES["twist"]]


def test_export_names_the_sensor_settings_the_model_does_not_hold(tmp_path, capsys):
    """Old: a scenario's frame rate, pixel noise and latency went unmentioned (only the image effects were named)."""
    sensor = ["sensing.rate_hz=25", "sensing.noise_px=0.5", "sensing.latency_frames=2"]
    assert main(["export", "quickstart", str(tmp_path / "scene.xml"), *[f"--set={s}" for s in sensor]]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    assert notes[0] == ("note: the run's sensor (sensing.rate_hz 25.0, sensing.noise_px 0.5, sensing.latency_frames 2) is "
                        "vsim's, not the MJCF's: the file holds the scene it looks at")


PLANT_NOTES = {
    "twist": "note: the run tracks its controller's twists by a velocity loop (dynamics.velocity_loop_gain 20/s) that adds "
    "mass x gain (inertia x gain) to the joint damping while it steps; the file holds the body's own damping (its "
    "motors' wrenches drive it as vsim's wrench plant does)",
    "kinematic": "note: dynamics.mode kinematic: the run moves the camera body along its twists, not by MuJoCo's dynamics; "
    "the file holds the body the second-order plant steps",
}


@pytest.mark.parametrize("scenario, note", [
    ("scenarios/classical/mvtb_ibvs_4points.yaml", "twist"), ("scenarios/paper000/fig2a_nf.yaml", "kinematic"),
    ("scenarios/paper000/fig2a_nf_damped.yaml", None),
])
def test_export_notes_the_plant_control_the_model_cannot_carry(tmp_path, capsys, scenario, note):
    """Old: a twist command's velocity loop (extra joint damping while a run steps) and the kinematic mode were not
    said: the file's body, pushed by the run's wrenches, ended 2.56 m off the run's path in 2 s."""
    assert main(["export", str(ROOT / scenario), str(tmp_path / "scene.xml")]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    assert notes == ([PLANT_NOTES[note]] if note else [])


@pytest.mark.parametrize("make", ["symlink", "fifo", "directory"])
def test_export_refuses_a_texture_path_it_cannot_replace(tmp_path, capsys, make):
    """Old: a symbolic link in textures/ was followed and its target overwritten, a FIFO hung the export, a
    folder gave a traceback after writing the other textures."""
    textures = tmp_path / "textures"
    textures.mkdir()
    kept = tmp_path / "kept.txt"
    kept.write_text("kept")
    there = textures / "backdrop.png"
    {"symlink": lambda: there.symlink_to(kept), "fifo": lambda: os.mkfifo(there), "directory": there.mkdir}[make]()
    assert main(["export", "quickstart", str(tmp_path / "scene.xml")]) == 2
    assert capsys.readouterr().err.startswith(f"error: OUT {textures}: {there} is a")
    assert kept.read_text() == "kept" and sorted(p.name for p in tmp_path.iterdir()) == ["kept.txt", "textures"]
    assert [p.name for p in textures.iterdir()] == ["backdrop.png"]


def test_a_face_of_more_points_than_its_asset_file_adds_their_prints():
    """The asset file holds the default face's four prints; a face of 5 to 8 points gets the others added to
    the spec (old: every run, export and env of such a face failed with an AttributeError)."""
    scenario = load_scenario("quickstart", ["target.num_points=6", "sensing.mode=rendered", "duration_s=0.02"])
    simulation = Simulation(scenario)
    try:
        model = simulation.scene.model
        assert [model.geom(f"print_{i}").id >= 0 for i in range(6)] == [True] * 6
        measured = simulation.sensor.measure(simulation.worlds.truth(simulation.worlds.all))
        assert measured.pixels.shape == (1, 6, 2) and measured.visible.all()
    finally:
        simulation.close()


@pytest.fixture
def asset_copy(tmp_path, monkeypatch):
    """The bundled assets copied under tmp_path, and vsim reading its scenes from the copy."""
    import shutil

    import vsim.resources

    copy = tmp_path / "assets"
    shutil.copytree(ASSET_DIR, copy)
    monkeypatch.setattr(vsim.resources, "assets_dir", lambda: copy)
    return copy


@pytest.mark.parametrize("out", ["polyhedron_face.xml", "marked_sphere.xml", "textures/backdrop.png"])
def test_export_refuses_to_write_over_the_scenes_vsim_loads(asset_copy, capsys, out):
    """Old: `vsim export quickstart.yaml assets/polyhedron_face.xml` replaced the bundled scene (exit 0), and
    every later export of a face scenario was a traceback (its keyframe 'initial' twice)."""
    before = {path: path.read_bytes() for path in asset_copy.rglob("*") if path.is_file()}
    target = asset_copy / out
    code = main(["export", str(SCENARIO), str(target if target.suffix == ".xml" else asset_copy / "scene.xml")])
    if target.suffix == ".xml":
        assert code == 2 and capsys.readouterr().err == (
            f"error: OUT {target}: the input {target} (a scene vsim loads); give each output its own path\n")
    else:  # a model beside the scenes: its textures would go over the backdrop the scenes read
        assert code == 2 and f"the input {target} (a texture vsim's scenes read)" in capsys.readouterr().err
    assert {path: path.read_bytes() for path in asset_copy.rglob("*") if path.is_file()} == before


def test_writing_a_scene_leaves_its_spec_as_it_was(tmp_path):
    """Old: scene_files pointed the spec's textures at files in a scratch folder it then deleted: the Scene's
    spec no longer compiled (Worlds' stepping models and the eye model are made from it)."""
    from vsim.sim.scene import write_scene

    scene = Simulation(load_scenario(SCENARIO)).scene

    def textures():
        return scene.spec.modelfiledir, [(texture.file, bytes(texture.data)) for texture in scene.spec.textures]

    before = textures()
    write_scene(scene.spec, tmp_path / "scene.xml")
    assert textures() == before
    assert scene.spec.compile().ntex == scene.model.ntex


def test_a_keyframe_replaces_one_of_its_name(tmp_path):
    from vsim.sim.scene import add_keyframe

    spec = scenario_spec(load_scenario(SCENARIO))
    state = Simulation(load_scenario(SCENARIO)).worlds.states[0]
    add_keyframe(spec, "initial", state)
    add_keyframe(spec, "initial", state)
    assert [key.name for key in spec.keys] == ["initial"]


def test_write_assets_help_writes_nothing():
    """Old: scripts/write_assets.py --help ignored the flag and rewrote assets/."""
    import subprocess
    import sys

    before = {path: path.stat().st_mtime_ns for path in (ROOT / "assets").rglob("*") if path.is_file()}
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "write_assets.py"), "--help"], capture_output=True,
                          text=True, timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0 and done.stdout.startswith("usage: write_assets.py")
    assert {path: path.stat().st_mtime_ns for path in before} == before
