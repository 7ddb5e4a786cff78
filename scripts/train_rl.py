"""Train a stable-baselines3 agent (PPO or SAC) on vsim's native vector env (features observation,
twist actions) and compare it with the classical controllers on the same seeds.

    pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu && pip install -e ".[rl]"
    python scripts/train_rl.py [--env face] [--algo ppo] [--minutes 20] [--num-envs 4] [--out runs/rl_face_ppo]
    python scripts/train_rl.py --env face --algo ppo --model runs/rl_face_ppo/model.zip   # evaluate a saved model
    python scripts/train_rl.py ... --report out/rl_face.md                               # also write the table there

Training steps ``--num-envs`` envs as one batch of worlds (``gym.make_vec(...,
vectorization_mode="vector_entry_point")`` with same-step autoreset, through
:class:`vsim.envs.sb3.VectorEnvAdapter`), with the algorithm's default hyper-parameters
(SB3's, unchanged: the env's observation and reward are scaled for them). The action is
``twist``: a body twist tracked by the plant's damped velocity loop. Training stops at the
time budget (``--minutes`` of wall time, or of the process's CPU time with ``--clock cpu``) or after ``--timesteps`` env steps, whichever comes first, and
saves the model and its learning curve (success rate and mean return of the last 100 training
episodes against env steps) as ``curve.json`` and a plot (``--plot``, by default ``OUT/curve.png``; docs/rl.md's
is ``--plot docs/rl_face_ppo.png``). Every option is checked before training starts (one ``error:`` line, exit
status 2).

Evaluation runs the agent (deterministic actions), the scenario's navigation-function controller
(nf_polyhedron on the face, nf_sphere on the sphere) and IBVS (point targets) on the same
``--eval-episodes`` seeds (from 100000, which training never sees: its envs are seeded from
``--seed``), through the same normalised, clipped twist action, and prints success rate, mean
final errors and feature-loss rate from each episode's RunMetrics. The model's folder gets
``evaluation.json`` and ``evaluation.md`` (the table, with the training's seed, steps and budget); ``--report``
writes the same to any path (markdown for ``.md``, else JSON).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math
import time
from pathlib import Path

import vsim  # noqa: F401  (chooses the GL back end before mujoco is imported)
import gymnasium as gym
from gymnasium.vector import AutoresetMode
from vsim.controllers.base import controller_class
from vsim.run.atomic import json_text, save_figure, write_text
from vsim.cli import ScriptParser
from vsim.envs import register_envs
from vsim.envs.policies import ControllerPolicy, ModelPolicy, evaluate, summarize

ENVS = {"face": "vsim/ServoFace-v0", "sphere": "vsim/ServoSphere-v0", "pyramid": "vsim/ServoPyramid-v0"}
NF_CONTROLLERS = {"polyhedron_face": "nf_polyhedron", "marked_sphere": "nf_sphere"}
EVAL_SEED = 100_000  # evaluation seeds start here; training episodes are seeded from --seed upwards
ACTION = "twist"
MAX_SEED = 2**32 - 1  # SB3 seeds numpy's legacy global generator (np.random.seed) with --seed
CURVE_EVERY_S = 15.0  # a learning-curve point this often (wall time)


def parse_args() -> argparse.Namespace:
    parser = ScriptParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="face", help=f"{', '.join(ENVS)} (or its id: {', '.join(ENVS.values())})")
    parser.add_argument("--algo", default="ppo", choices=("ppo", "sac"))
    parser.add_argument("--minutes", type=float, default=20.0, help="time budget for training (on --clock)")
    parser.add_argument(
        "--clock", default="wall", choices=("wall", "cpu"),
        help="the budget's clock: wall time, or this process's CPU time (a fair budget on a shared machine)",
    )
    parser.add_argument("--wall-limit", type=float, default=None, help="with --clock cpu: stop after this many minutes of wall time too")
    parser.add_argument(
        "--timesteps", type=int, default=100_000_000,
        help="at most this many env steps (a batch of --num-envs at a time: rounded up to a multiple of it)",
    )
    parser.add_argument("--num-envs", type=int, default=None, help="envs in the batch (default 4: PPO's 2048-step rollouts of 4 envs)")
    parser.add_argument("--seed", type=int, default=0, help="0 to 2^32 - 1; training env i is seeded seed + i")
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default runs/rl_<env>_<algo>)")
    parser.add_argument("--plot", type=Path, default=None, help="learning-curve plot (default OUT/curve.png)")
    parser.add_argument("--model", type=Path, default=None, help="evaluate this saved model instead of training")
    parser.add_argument("--report", type=Path, default=None, help="also write the table here (.md: markdown, else JSON)")
    args = parser.parse_args()
    check_args(parser, args)
    return args


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Every option checked before anything trains or is written (parser.error: one line, exit status 2)."""
    register_envs()
    if ENVS.get(args.env, args.env) not in ENVS.values():
        parser.error(f"--env {args.env}: not one of vsim's servo envs; accepted: {', '.join(ENVS)} or {', '.join(ENVS.values())}")
    for name in ("minutes", "wall_limit"):
        value = getattr(args, name)
        if value is not None and not (0 < value < math.inf):
            parser.error(f"--{name.replace('_', '-')} {value:g}: accepted: a number of minutes above 0")
    for name in ("timesteps", "num_envs", "eval_episodes", "threads"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} {value}: accepted: 1 or more")
    if not 0 <= args.seed <= MAX_SEED:
        parser.error(
            f"--seed {args.seed}: accepted: a whole number 0 to 2^32 - 1 (SB3 seeds numpy's global generator with it)"
        )
    args.out = args.out or Path("runs") / f"rl_{args.env.replace('/', '_')}_{args.algo}"
    args.plot = args.plot or args.out / "curve.png"
    folders = {"--report": args.report and args.report.parent}
    if args.model is None:  # training writes the model, its curve and evaluation; evaluating a model only --report
        folders.update({"--out": args.out, "--plot": args.plot.parent})
    for flag, folder in folders.items():
        if folder is not None:
            parser.output_dir(folder, flag)
    missing = [name for name in ("torch", "stable_baselines3") if importlib.util.find_spec(name) is None]
    if missing:
        parser.error(
            f"{' and '.join(missing)} not installed: pip install torch==2.13.0 --index-url "
            "https://download.pytorch.org/whl/cpu, then pip install -e '.[rl]' in vsim's checkout"
        )
    if args.model is not None:
        check_model(parser, args)
    for folder in filter(None, folders.values()):  # made once every option has passed
        folder.mkdir(parents=True, exist_ok=True)


def check_model(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``--model`` is a file this script saved for ``--algo`` on ``--env`` (its spaces the env's)."""
    path = args.model if args.model.is_file() else args.model.with_name(args.model.name + ".zip")
    if not path.is_file():
        parser.error(f"--model {args.model}: no such file (a model saved by this script, OUT/model.zip)")
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(path, device="cpu", print_system_info=False)
    except Exception as error:  # SB3 raises what zipfile, pickle and torch raise
        parser.error(f"--model {args.model}: not a model saved by stable-baselines3 ({type(error).__name__}: {error})")
    algo = "sac" if "SAC" in getattr(data.get("policy_class"), "__module__", "").upper() else "ppo"
    if algo != args.algo:
        parser.error(f"--model {args.model}: a {algo.upper()} model; give --algo {algo}")
    env = gym.make(ENVS.get(args.env, args.env), action=ACTION)
    spaces = (env.observation_space, env.action_space)
    env.close()
    trained = (data.get("observation_space"), data.get("action_space"))
    if trained != spaces:
        shapes = [tuple(getattr(space, "shape", None) or ()) for space in trained + spaces]
        parser.error(
            f"--model {args.model}: trained on observations {shapes[0]} and actions {shapes[1]}, not those of "
            f"{args.env} ({shapes[2]} and {shapes[3]}, or other bounds); give the --env it was trained on"
        )



class LearningCurve:
    """An SB3 callback factory: a curve point (env steps, wall and CPU minutes, success rate and mean return of the
    last 100 training episodes) every ``every`` seconds of wall time, printed; training stops after ``seconds`` on
    ``clock`` (``"wall"`` or ``"cpu"``: this process's CPU time)."""

    def __init__(
        self, seconds: float, clock: str = "wall", wall_limit: float = math.inf, every: float = CURVE_EVERY_S,
        timesteps: int | None = None,
    ):
        from stable_baselines3.common.callbacks import BaseCallback

        curve = self

        class _Callback(BaseCallback):
            def _on_training_start(self) -> None:
                curve.started = curve.last = time.perf_counter()
                curve.cpu_started = time.process_time()

            def _on_step(self) -> bool:
                now = time.perf_counter()
                if now - curve.last >= every:
                    curve.last = now
                    curve.record(self.model, now)
                spent = now - curve.started if clock == "wall" else time.process_time() - curve.cpu_started
                within_steps = timesteps is None or self.model.num_timesteps < timesteps  # PPO would finish its rollout
                return spent < seconds and now - curve.started < wall_limit and within_steps

        self.seconds = seconds
        self.points: list[dict] = []
        self.callback = _Callback()

    def finish(self, model, now: float) -> None:
        """The curve's last point: the model at the end of training, unless the callback's last point is already it."""
        if not self.points or self.points[-1]["env_steps"] != model.num_timesteps:
            self.record(model, now)

    def record(self, model, now: float) -> None:
        returns = [float(e["r"]) for e in model.ep_info_buffer]
        successes = [float(success) for success in model.ep_success_buffer]
        point = {
            "env_steps": int(model.num_timesteps), "minutes": (now - self.started) / 60.0,
            "cpu_minutes": (time.process_time() - self.cpu_started) / 60.0,
            "success_rate": sum(successes) / len(successes) if successes else math.nan,
            "mean_return": sum(returns) / len(returns) if returns else math.nan, "episodes": len(returns),
        }
        self.points.append(point)
        print(
            f"  {point['minutes']:6.2f} min ({point['cpu_minutes']:5.2f} CPU) {point['env_steps']:9d} steps  mean return {point['mean_return']:8.2f}  "
            f"success {point['success_rate']:.2f} (last {len(returns)} episodes)",
            flush=True,
        )


def train_envs(env_id: str, num_envs: int, seed: int):
    """The native vector env of ``num_envs`` as an SB3 VecEnv, episodes' returns and successes recorded."""
    from stable_baselines3.common.vec_env import VecMonitor

    from vsim.envs.sb3 import VectorEnvAdapter

    envs = gym.make_vec(
        env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", autoreset_mode=AutoresetMode.SAME_STEP,
        action=ACTION,
    )
    adapter = VectorEnvAdapter(envs)
    adapter.seed(seed)
    return VecMonitor(adapter)


def train(args: argparse.Namespace, env_id: str, out: Path):
    import torch
    from stable_baselines3 import PPO, SAC

    torch.set_num_threads(args.threads)
    num_envs = args.num_envs or 4
    vec_env = train_envs(env_id, num_envs, args.seed)
    algorithm = SAC if args.algo == "sac" else PPO
    model = algorithm("MlpPolicy", vec_env, seed=args.seed, device="cpu", verbose=0)  # SB3's defaults
    wall_limit = math.inf if args.wall_limit is None else args.wall_limit * 60.0
    curve = LearningCurve(args.minutes * 60.0, args.clock, wall_limit, timesteps=args.timesteps)
    print(f"training {args.algo.upper()} on {env_id} x {num_envs} ({ACTION} actions) for at most "
          f"{args.minutes:g} min ({args.clock} clock) / {args.timesteps} steps", flush=True)
    started = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=curve.callback)
    elapsed = time.perf_counter() - started
    curve.finish(model, time.perf_counter())
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / "model.zip")
    vec_env.close()
    print(f"trained {model.num_timesteps} steps in {elapsed / 60:.1f} min; saved {out / 'model.zip'}", flush=True)
    training = {
        "algo": args.algo, "seed": args.seed, "num_envs": num_envs, "action": ACTION,
        "timesteps": int(model.num_timesteps), "minutes": elapsed / 60.0, "cpu_minutes": curve.points[-1]["cpu_minutes"],
        "clock": args.clock, "torch_threads": args.threads,
    }
    return model, training, curve.points


def plot_curve(points: list[dict], title: str, path: Path, evaluated: float | None) -> None:
    """The learning curve: training success rate and mean return against env steps (atomic write)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    steps = [p["env_steps"] for p in points]
    figure, (success, returns) = plt.subplots(1, 2, figsize=(10, 3.6))
    success.plot(steps, [p["success_rate"] for p in points], ".-", label="training episodes (last 100)")
    if evaluated is not None:
        success.axhline(evaluated, color="k", linestyle="--", label=f"evaluation: {evaluated:.2f}")
    success.axhline(0.9, color="r", linestyle=":", label="target 0.90")
    success.set(xlabel="env steps", ylabel="success rate", ylim=(-0.02, 1.02))
    for axes in (success, returns):
        axes.xaxis.set_major_formatter(matplotlib.ticker.EngFormatter())
    success.legend(loc="lower right", fontsize=8)
    returns.plot(steps, [p["mean_return"] for p in points], ".-")
    returns.set(xlabel="env steps", ylabel="mean return (last 100 episodes)")
    last = points[-1] if points else {"minutes": 0.0}
    cpu = f", {last['cpu_minutes']:.1f} min of CPU time" if "cpu_minutes" in last else ""
    figure.suptitle(f"{title} ({last['minutes']:.1f} min of training{cpu})", fontsize=10)
    figure.tight_layout()
    save_figure(figure, path, 100)
    plt.close(figure)
    print(f"wrote {path}")


def load(args: argparse.Namespace):
    from stable_baselines3 import PPO, SAC

    model = (SAC if args.algo == "sac" else PPO).load(args.model, device="cpu")
    return model, {"algo": args.algo, "seed": model.seed, "model": str(args.model)}, []  # the seed it was trained with


def reference_policies(env) -> dict:
    """The classical controllers that fit the env's target; a printed note for one that does not."""
    target = env.unwrapped.target.kind
    names = [NF_CONTROLLERS.get(target), "ibvs"]
    policies = {}
    for name in filter(None, names):
        if target not in controller_class(name).targets:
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


def write_report_text(path: Path, text: str) -> None:
    """``text`` to ``path``, atomically, and say so."""
    write_text(path, text)
    print(f"wrote {path}")


def write_report(report: dict, path: Path) -> None:
    write_report_text(path, markdown(report) if path.suffix == ".md" else json_text(report, 2))


def main() -> None:
    args = parse_args()
    env_id, out = ENVS.get(args.env, args.env), args.out
    model, training, curve = load(args) if args.model else train(args, env_id, out)
    env = gym.make(env_id, action=ACTION)
    seeds = range(EVAL_SEED, EVAL_SEED + args.eval_episodes)
    agent = f"RL ({args.algo.upper()})"
    policies = {agent: ModelPolicy(model), **reference_policies(env)}
    rows = {}
    for policy_name, policy in policies.items():
        started = time.perf_counter()
        rows[policy_name] = summarize(evaluate(env, policy, seeds))
        print(f"evaluated {policy_name} on {len(seeds)} seeds in {time.perf_counter() - started:.1f} s", flush=True)
    print(f"\n{env_id}, seeds {seeds.start}..{seeds.stop - 1}, training: {json.dumps(training)}")
    print_table(rows)
    report = {"env": env_id, "seeds": list(seeds), "training": training, "results": rows}
    paths = [out / "evaluation.json", out / "evaluation.md"] if not args.model else []
    for path in paths + ([args.report] if args.report else []):
        write_report(report, path)
    if curve:
        write_report_text(out / "curve.json", json_text(curve, 1))
        title = f"{args.algo.upper()} on {env_id} x {training['num_envs']}, features, {ACTION} actions"
        plot_curve(curve, title, args.plot, rows[agent]["success_rate"])


if __name__ == "__main__":
    main()
