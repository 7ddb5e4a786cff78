"""Pictures of each target as the camera sees it (docs/targets/): the rendered sensor's 640x480 view at a
bundled scenario's start and goal, with the features found by the detectors drawn on it, and the Gymnasium
env's default 84x84 image observation at its first reset (shown enlarged, pixels as squares).

    python scripts/target_pictures.py [--out docs/targets]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
from vsim.cli import ScriptParser
from vsim.run.atomic import atomic_output
from vsim.run.runner import Simulation
from vsim.run.scenario import load_scenario
from vsim.targets import FEATURE_COLOURS

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = {
    "polyhedron_face": "paper000/fig2a_nf.yaml",
    "truncated_pyramid": "benchmark/pyramid_ibvs.yaml",
    "point_cloud": "paper001/cloud_pnp_kinematic.yaml",
    "marked_sphere": "paper001/sphere_roll170_kinematic.yaml",
}
ENVS = {"polyhedron_face": "vsim/ServoFace-v0", "truncated_pyramid": "vsim/ServoPyramid-v0", "marked_sphere": "vsim/ServoSphere-v0"}


def camera_views(kind: str) -> list[np.ndarray]:
    """The rendered sensor's image at the scenario's start and goal, each feature it found circled in its
    display colour."""
    scenario = load_scenario(ROOT / "scenarios" / SCENARIOS[kind], ["sensing.mode=rendered", "sensing.noise_px=0"])
    simulation = Simulation(scenario)
    views = []
    try:
        for pose in (simulation.initial_pose, simulation.goal_pose):
            simulation.worlds.reset(pose)
            truth = simulation.worlds.truth(simulation.worlds.all)
            rendered = simulation.sensor.sensor
            image = rendered.image(truth, 0)
            reading = rendered.measure_image(image, 0)
            picture = np.ascontiguousarray(image)
            for index, (u, v) in enumerate(np.asarray(reading.pixels)):
                if np.isfinite([u, v]).all():
                    colour = tuple(int(c) for c in FEATURE_COLOURS[index % len(FEATURE_COLOURS)])
                    cv2.circle(picture, (int(round(u * 16)), int(round(v * 16))), 6 * 16, colour, 2, cv2.LINE_AA, shift=4)
            views.append(picture)
    finally:
        simulation.close()
    return views


def env_view(kind: str, scale: int = 4) -> np.ndarray | None:
    """The env's default image observation after reset(seed=0), each pixel drawn as scale x scale."""
    if kind not in ENVS:
        return None
    import gymnasium as gym

    env = gym.make(ENVS[kind], observation="image")
    try:
        observation, _ = env.reset(seed=0)
    finally:
        env.close()
    return cv2.resize(observation, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def sheet(views: list[np.ndarray]) -> np.ndarray:
    """The views side by side on a white strip, each on the height of the tallest."""
    height = max(view.shape[0] for view in views)
    padded = [np.pad(view, ((0, height - view.shape[0]), (0, 8), (0, 0)), constant_values=255) for view in views]
    return np.concatenate(padded, axis=1)


def main(argv=None) -> int:
    parser = ScriptParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "targets")
    args = parser.parse_args(argv)
    parser.output_dir(args.out, "--out")
    args.out.mkdir(parents=True, exist_ok=True)
    for kind in SCENARIOS:
        views = camera_views(kind)
        observation = env_view(kind)
        path = args.out / f"{kind}.png"
        with atomic_output(path) as temporary:
            cv2.imwrite(str(temporary), cv2.cvtColor(sheet(views + ([observation] if observation is not None else [])), cv2.COLOR_RGB2BGR))
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
