"""Env steps/s of vsim's Gymnasium envs, side by side in one run with Gymnasium's own vector envs and
InvertedPendulum-v5.

    python scripts/bench_env.py [--env vsim/ServoFace-v0] [--num-envs 64] [--seconds 1.0] [--rounds 3]
    python scripts/bench_env.py --backend warp [--sizes 1,4,16,64,256,1024,4096] [--seconds 2.0]

CPU backend (the default): the cases below, measured in ``--rounds`` interleaved rounds (the best
round of each printed, so that load from other processes on the machine hurts every case alike), then
the ratios the issue asks for:

* ``native vector``: ``gym.make_vec(env, num_envs=N, vectorization_mode="vector_entry_point")``
  (one batch of N worlds), features mode, and image mode at 84x84;
* ``SyncVectorEnv``: Gymnasium's SyncVectorEnv over N single vsim envs, features mode;
* ``AsyncVectorEnv pendulum``: Gymnasium's AsyncVectorEnv over 8 InvertedPendulum-v5 (forkserver workers);
* ``single``: one vsim env (features) and one InvertedPendulum-v5; beside them the vsim env's MuJoCo
  steps alone (the time of its ``Worlds.step`` calls in a run like the single env's, as env steps/s):
  the most the single env could reach were everything else free.

``--backend warp``: the native vector env on MuJoCo Warp for N in ``--sizes``: features mode
(env steps/s) and image mode at 84x84 (frames/s: one 84x84 eye image per env step), on the Warp
device it finds (a CUDA GPU, else the CPU device, which the header names), beside the CPU backend's
features mode at the same N.

Actions are uniform random; episodes reset as they end (autoreset in the vector envs). A vector
step of N envs counts N env steps.
"""
from __future__ import annotations

import argparse
import importlib.util
import math
import time

import numpy as np

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import gymnasium as gym
from vsim.cli import ScriptParser
from vsim.envs import register_envs

PENDULUM = "InvertedPendulum-v5"
PENDULUM_ENVS = 8
TARGETS = {  # (case, reference case, the ratio asked for)
    "native vector / SyncVectorEnv": ("native vector features", "SyncVectorEnv features", 5.0),
    "native vector / AsyncVectorEnv pendulum": ("native vector features", "AsyncVectorEnv pendulum", 3.0),
    "single vsim / single pendulum": ("single vsim features", "single pendulum", 1.0),
}


def single_rate(env, seconds: float) -> float:
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (64, *env.action_space.shape)).astype(np.float32)
    actions *= env.action_space.high
    steps, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        steps += len(actions)
    return steps / (time.perf_counter() - started)


def physics_rate(env, seconds: float) -> float:
    """Env steps per second of the MuJoCo stepping alone (the env's ``Worlds.step``) over a :func:`single_rate`
    run of a vsim env: the most its steps/s could reach were sensing, control, reward and records free."""
    worlds = env.unwrapped.episodes.worlds
    step, spent = worlds.step, [0.0]

    def timed_step(*args, **kwargs):
        started = time.perf_counter()
        step(*args, **kwargs)
        spent[0] += time.perf_counter() - started

    worlds.step = timed_step
    try:
        started = time.perf_counter()
        rate = single_rate(env, seconds)
        return rate * (time.perf_counter() - started) / spent[0]
    finally:
        del worlds.step


def vector_rate(envs, seconds: float, least_steps: int = 4) -> float:
    """Env steps/s of a vector env (N per vector step), over ``seconds`` and at least ``least_steps`` vector steps."""
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = (rng.uniform(-1.0, 1.0, (8, *envs.action_space.shape)) * envs.single_action_space.high).astype(np.float32)
    envs.step(actions[0])  # first-use costs (a renderer, compiled kernels) out of the timing
    steps, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds or steps < least_steps:
        envs.step(actions[steps % len(actions)])
        steps += 1
    return steps * envs.num_envs / (time.perf_counter() - started)


def cpu_cases(env_id: str, num_envs: int) -> dict:
    """name -> (rate function, env)."""
    native = {"vectorization_mode": "vector_entry_point", "num_envs": num_envs}
    return {
        "native vector features": (vector_rate, gym.make_vec(env_id, observation="features", **native)),
        "native vector image 84x84": (vector_rate, gym.make_vec(env_id, observation="image", image_size=(84, 84), **native)),
        "SyncVectorEnv features": (
            vector_rate, gym.vector.SyncVectorEnv([lambda: gym.make(env_id, observation="features")] * num_envs),
        ),
        "AsyncVectorEnv pendulum": (
            vector_rate,
            gym.make_vec(PENDULUM, num_envs=PENDULUM_ENVS, vectorization_mode="async", vector_kwargs={"context": "forkserver"}),
        ),
        "single vsim features": (single_rate, gym.make(env_id, observation="features")),
        "single pendulum": (single_rate, gym.make(PENDULUM)),
        "single vsim, MuJoCo steps alone": (physics_rate, gym.make(env_id, observation="features")),
    }


def measure(cases: dict, seconds: float, rounds: int) -> dict[str, float]:
    best: dict[str, float] = {}
    for _ in range(rounds):
        for name, (rate, env) in cases.items():
            best[name] = max(best.get(name, 0.0), rate(env, seconds))
    return best


def cpu_main(args) -> None:
    cases = cpu_cases(args.env, args.num_envs)
    try:
        best = measure(cases, args.seconds, args.rounds)
    finally:
        for _, env in cases.values():
            env.close()
    print(f"{args.env}, N = {args.num_envs} (AsyncVectorEnv: {PENDULUM_ENVS} x {PENDULUM}), best of {args.rounds} rounds:")
    for name, rate in best.items():
        print(f"  {name:<32} {rate:>10.0f} env steps/s")
    for label, (case, reference, asked) in TARGETS.items():
        ratio = best[case] / best[reference]
        print(f"  {label:<42} {ratio:6.2f}x  (asked >= {asked:g}x: {'met' if ratio >= asked else 'NOT met'})")
    print(f"  single vsim's MuJoCo steps alone / single pendulum {best['single vsim, MuJoCo steps alone'] / best['single pendulum']:6.2f}x"
          " (the most the single env could reach, its physics steps' own time)")


def warp_main(args) -> None:
    from vsim.sim.warp_worlds import warp_device

    device = warp_device()
    gpu = device.startswith("cuda")
    print(f"{args.env} on MuJoCo Warp, device {device}" + ("" if gpu else " (no GPU available: CPU-device figures)"))
    print(f"  {'N':>6} {'features env steps/s':>22} {'image 84x84 frames/s':>22} {'cpu backend features':>22}")
    cases = (
        ("warp", {"observation": "features"}), ("warp", {"observation": "image", "image_size": (84, 84)}),
        ("cpu", {"observation": "features"}),
    )
    for size in args.sizes:
        rates = []
        for backend, kwargs in cases:
            envs = gym.make_vec(args.env, num_envs=size, vectorization_mode="vector_entry_point", backend=backend, **kwargs)
            rates.append(max(vector_rate(envs, args.seconds) for _ in range(args.rounds)))
            envs.close()
        print(f"  {size:>6} {rates[0]:>22.0f} {rates[1]:>22.0f} {rates[2]:>22.0f}", flush=True)
    if gpu:
        print("  asked on one H100: features >= 100,000 env steps/s, image 84x84 >= 10,000 frames/s")


def check_args(parser: ScriptParser, args) -> None:
    """Every option checked before anything runs (one ``error:`` line, exit status 2); --sizes made a list."""
    try:
        args.sizes = [int(size) for size in args.sizes.split(",")]
    except ValueError:
        parser.error(f"--sizes {args.sizes}: accepted: whole numbers of envs, 1 or more, separated by commas (1,4,16)")
    for flag, value in (("--sizes", min(args.sizes)), ("--num-envs", args.num_envs), ("--rounds", args.rounds)):
        if value < 1:
            parser.error(f"{flag} {value}: accepted: 1 or more")
    if not 0.0 < args.seconds < math.inf:
        parser.error(f"--seconds {args.seconds:g}: accepted: a number of seconds above 0")
    if args.backend == "warp" and importlib.util.find_spec("mujoco_warp") is None:
        parser.error("--backend warp: MuJoCo Warp is not installed; pip install -e '.[warp]' in vsim's checkout (or pip install mujoco-warp)")


def main() -> None:
    parser = ScriptParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="vsim/ServoFace-v0")
    parser.add_argument("--backend", default="cpu", choices=("cpu", "warp"))
    parser.add_argument("--num-envs", type=int, default=64, help="N of the native and Sync vector envs (cpu)")
    parser.add_argument("--sizes", default="1,4,16,64,256,1024,4096", help="the N of the warp sweep")
    parser.add_argument("--seconds", type=float, default=1.0, help="measuring time per case and round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    check_args(parser, args)
    register_envs()
    (warp_main if args.backend == "warp" else cpu_main)(args)


if __name__ == "__main__":
    main()
