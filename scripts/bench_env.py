"""Env steps/s of the vsim Gymnasium envs, beside Gymnasium's InvertedPendulum-v5 measured in the same run.

    python scripts/bench_env.py [--env vsim/ServoFace-v0] [--seconds 1.0] [--rounds 3]

Cases: features mode, image mode at 84x84 and 320x240, each as a single env and as
an AsyncVectorEnv of 2 (forkserver workers; steps/s counts env steps, 2 per vector
step), and InvertedPendulum-v5 the same ways. Actions are uniform random, episodes
reset as they end (autoreset in the vector envs). The cases are measured in
``--rounds`` interleaved rounds and the best round is printed, so that load from
other processes on the machine hurts every case alike.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import gymnasium as gym
from vsim.envs import register_envs

PENDULUM = "InvertedPendulum-v5"


def single_rate(env, seconds: float) -> float:
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (256, *env.action_space.shape)).astype(np.float32)
    actions *= env.action_space.high
    steps, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        for action in actions[:64]:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        steps += 64
    return steps / (time.perf_counter() - started)


def vector_rate(envs, seconds: float) -> float:
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (64, *envs.action_space.shape)) * envs.single_action_space.high
    actions = actions.astype(np.float32)
    steps, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        for action in actions[:16]:
            envs.step(action)
        steps += 16 * envs.num_envs
    return steps / (time.perf_counter() - started)


def cases(env_id: str) -> dict[str, tuple[str, dict]]:
    return {
        f"{PENDULUM}": (PENDULUM, {}),
        f"{env_id} features": (env_id, {"observation": "features"}),
        f"{env_id} image 84x84": (env_id, {"observation": "image", "image_size": (84, 84)}),
        f"{env_id} image 320x240": (env_id, {"observation": "image", "image_size": (320, 240)}),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="vsim/ServoFace-v0")
    parser.add_argument("--seconds", type=float, default=1.0, help="measuring time per case and round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    register_envs()
    singles = {name: gym.make(env_id, **kwargs) for name, (env_id, kwargs) in cases(args.env).items()}
    vectors = {
        name: gym.make_vec(
            env_id, num_envs=2, vectorization_mode="async", vector_kwargs={"context": "forkserver"}, **kwargs
        )
        for name, (env_id, kwargs) in cases(args.env).items()
    }
    best: dict[tuple[str, str], float] = {}
    try:
        for _ in range(args.rounds):
            for name in singles:
                rates = {
                    "single": single_rate(singles[name], args.seconds),
                    "vector of 2": vector_rate(vectors[name], args.seconds),
                }
                for kind, rate in rates.items():
                    best[name, kind] = max(best.get((name, kind), 0.0), rate)
    finally:
        for env in (*singles.values(), *vectors.values()):
            env.close()
    print(f"{'case':<40} {'single env':>14} {'vector of 2':>14}")
    for name in singles:
        print(f"{name:<40} {best[name, 'single']:>10.0f} st/s {best[name, 'vector of 2']:>10.0f} st/s")
    features = f"{args.env} features"
    ratio = best[features, "single"] / best[PENDULUM, "single"]
    print(f"features / {PENDULUM} (single env): {ratio:.2f}")


if __name__ == "__main__":
    main()
