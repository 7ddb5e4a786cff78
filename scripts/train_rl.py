"""Train a stable-baselines3 agent on a vsim servo env (features observation) and compare it with
the classical controllers on the same seeds.

    pip install -e '.[rl]'
    python scripts/train_rl.py [--env face] [--algo sac] [--minutes 15] [--timesteps N] [--out runs/rl_face]
    python scripts/train_rl.py --env face --model runs/rl_face/model.zip      # evaluate a saved model only
    python scripts/train_rl.py ... --report out/rl_face.md                     # also write the table there

Training stops at the wall-time budget (``--minutes``) or after ``--timesteps``,
whichever comes first, and saves the model. Evaluation runs the agent
(deterministic actions), the scenario's navigation-function controller
(nf_polyhedron on the face, nf_sphere on the sphere) and IBVS (point targets) on
the same ``--eval-episodes`` seeds, which training never sees, and prints success
rate, mean final errors and feature-loss rate from each episode's RunMetrics.
A trained model's folder gets ``evaluation.json`` and ``evaluation.md``; ``--report``
writes the same table to any path (markdown for ``.md``, else JSON).
The classical controllers act through the same normalised, clipped action as
the agent (a twist law through the plant's velocity loop, held per env step).
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import gymnasium as gym
from vsim.controllers.base import ControllerError
from vsim.envs import register_envs
from vsim.envs.policies import ControllerPolicy, ModelPolicy, evaluate, find_controller, summarize

ENVS = {"face": "vsim/ServoFace-v0", "sphere": "vsim/ServoSphere-v0", "pyramid": "vsim/ServoPyramid-v0"}
NF_CONTROLLERS = {"polyhedron_face": "nf_polyhedron", "marked_sphere": "nf_sphere"}
EVAL_SEED = 100_000  # evaluation seeds start here; training episodes are seeded from --seed upwards


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="face", help=f"{', '.join(ENVS)} or a registered env id")
    parser.add_argument("--algo", default="ppo", choices=("ppo", "sac"))
    parser.add_argument("--minutes", type=float, default=15.0, help="wall-time budget for training")
    parser.add_argument("--timesteps", type=int, default=10_000_000, help="at most this many env steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default runs/rl_<env>_<algo>)")
    parser.add_argument("--model", type=Path, default=None, help="evaluate this saved model instead of training")
    parser.add_argument("--report", type=Path, default=None, help="also write the table here (.md: markdown, else JSON)")
    return parser.parse_args()


class WallClockBudget:
    """An SB3 callback factory: stop training after ``seconds``, print progress every ``every`` seconds."""

    def __init__(self, seconds: float, every: float = 60.0):
        from stable_baselines3.common.callbacks import BaseCallback

        budget = self

        class _Callback(BaseCallback):
            def _on_training_start(self) -> None:
                budget.started = budget.last = time.perf_counter()

            def _on_step(self) -> bool:
                now = time.perf_counter()
                if now - budget.last >= every:
                    budget.last = now
                    budget.report(self.model, now)
                return now - budget.started < seconds

        self.seconds = seconds
        self.callback = _Callback()

    def report(self, model, now: float) -> None:
        episodes = list(model.ep_info_buffer)
        returns = [e["r"] for e in episodes]
        mean_return = sum(returns) / len(returns) if returns else math.nan
        successes = list(getattr(model, "ep_success_buffer", []))
        success = sum(successes) / len(successes) if successes else math.nan
        print(
            f"  {now - self.started:6.0f} s  {model.num_timesteps:8d} steps  "
            f"mean return {mean_return:8.2f}  success {success:.2f} (last {len(returns)} episodes)",
            flush=True,
        )


def train(args: argparse.Namespace, env_id: str, out: Path):
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(args.threads)
    n_envs = 1 if args.algo == "sac" else 4
    vec_env = make_vec_env(env_id, n_envs=n_envs, seed=args.seed)
    if args.algo == "sac":
        model = SAC("MlpPolicy", vec_env, learning_starts=2_000, seed=args.seed, device="cpu", verbose=0)
    else:
        model = PPO("MlpPolicy", vec_env, n_steps=1024, batch_size=256, seed=args.seed, device="cpu", verbose=0)
    budget = WallClockBudget(args.minutes * 60.0)
    limits = f"at most {args.minutes:g} min / {args.timesteps} steps"
    print(f"training {args.algo.upper()} on {env_id} for {limits}", flush=True)
    started = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=budget.callback)
    elapsed = time.perf_counter() - started
    budget.report(model, time.perf_counter())
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "model.zip")
    vec_env.close()
    print(f"trained {model.num_timesteps} steps in {elapsed / 60:.1f} min; saved {out / 'model.zip'}", flush=True)
    return model, {"algo": args.algo, "timesteps": int(model.num_timesteps), "minutes": elapsed / 60.0}


def load(args: argparse.Namespace):
    from stable_baselines3 import PPO, SAC

    model = (SAC if args.algo == "sac" else PPO).load(args.model, device="cpu")
    return model, {"algo": args.algo, "model": str(args.model)}


def reference_policies(env) -> dict:
    """The classical controllers that fit the env's target; a printed note for each that is missing."""
    target = env.unwrapped.target.kind
    names = [NF_CONTROLLERS.get(target), "ibvs"]
    policies = {}
    for name in filter(None, names):
        try:
            controller = find_controller(name)
        except ControllerError as error:
            print(f"note: {error}; skipped")
            continue
        if target not in controller.targets:
            print(f"note: {name} does not fit target {target}; skipped")
            continue
        policies[name] = ControllerPolicy(env, name)
    return policies


COLUMNS = ("policy", "success", "final pos err (mm)", "final rot err (deg)", "feature loss", "t converge (s)", "return")


def table_rows(rows: dict[str, dict]) -> list[list[str]]:
    """One row of formatted cells per policy, in the order of COLUMNS."""
    return [
        [
            name, f"{s['success_rate']:.2f}", f"{s['mean_final_position_error_m'] * 1000:.1f}",
            f"{s['mean_final_rotation_error_deg']:.2f}", f"{s['feature_loss_rate']:.2f}",
            f"{s['mean_time_to_converge_s']:.2f}", f"{s['mean_return']:.2f}",
        ]
        for name, s in rows.items()
    ]


def print_table(rows: dict[str, dict]) -> None:
    widths = [16] + [len(column) for column in COLUMNS[1:]]
    print("  ".join(f"{column:>{width}}" if i else f"{column:<{width}}" for i, (column, width) in
                    enumerate(zip(COLUMNS, widths))))
    for cells in table_rows(rows):
        print("  ".join(f"{cell:>{width}}" if i else f"{cell:<{width}}" for i, (cell, width) in
                        enumerate(zip(cells, widths))))


def markdown(report: dict) -> str:
    """The evaluation as a markdown section: what was evaluated, the training budget, the table."""
    seeds = report["seeds"]
    lines = [
        f"### {report['env']}: RL against the classical controllers",
        "",
        f"{len(seeds)} seeds ({seeds[0]}..{seeds[-1]}), the same for every policy; training: "
        f"{json.dumps(report['training'])}.",
        "",
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
    ]
    lines += ["| " + " | ".join(cells) + " |" for cells in table_rows(report["results"])]
    return "\n".join(lines) + "\n"


def write_report(report: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    text = markdown(report) if path.suffix == ".md" else json.dumps(report, indent=2) + "\n"
    path.write_text(text)
    print(f"wrote {path}")


def main() -> None:
    args = parse_args()
    register_envs()
    env_id = ENVS.get(args.env, args.env)
    out = args.out or Path("runs") / f"rl_{args.env.replace('/', '_')}_{args.algo}"
    model, training = load(args) if args.model else train(args, env_id, out)
    env = gym.make(env_id)
    seeds = range(EVAL_SEED, EVAL_SEED + args.eval_episodes)
    policies = {f"RL ({args.algo.upper()})": ModelPolicy(model), **reference_policies(env)}
    rows = {}
    for name, policy in policies.items():
        started = time.perf_counter()
        rows[name] = summarize(evaluate(env, policy, seeds))
        print(f"evaluated {name} on {len(seeds)} seeds in {time.perf_counter() - started:.1f} s", flush=True)
    print(f"\n{env_id}, seeds {seeds.start}..{seeds.stop - 1}, training: {json.dumps(training)}")
    print_table(rows)
    report = {"env": env_id, "seeds": list(seeds), "training": training, "results": rows}
    paths = [out / "evaluation.json", out / "evaluation.md"] if not args.model else []
    for path in paths + ([args.report] if args.report else []):
        write_report(report, path)


if __name__ == "__main__":
    main()
