"""``gea-baselines train``: a Stable-Baselines3 specialist on a benchmark's train split.

    gea-baselines train --benchmark babyai --task GoToRedBall --algo ppo --timesteps 200000 --seed 0 \\
        --out runs/sb3/babyai-GoToRedBall-ppo
    gea-leaderboard run --agent sb3:runs/sb3/babyai-GoToRedBall-ppo --benchmarks babyai \\
        --tasks GoToRedBall --out runs/sb3-eval

Hyperparameters come from ``hyperparams/<algo>.yml`` (rl-baselines3-zoo style), overridable
per run. Several ``--task`` values train one multi-task policy whose observation includes the
instruction. ``--out`` holds ``config.json``, ``checkpoint.zip`` (every ``--checkpoint-every``
steps, plus the replay buffer for off-policy algorithms), CSV logs under ``logs/`` and, when
finished, ``model.zip``. Re-running the same command resumes from the checkpoint (the resumed
run continues the same model and step count; env RNG streams restart, so it is not
bit-identical to an uninterrupted run).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from gea_agent.checkpoints import resolve_checkpoint
from gea_api.cli import DefaultsHelpFormatter

HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"
RUN_KEYS = {"n_envs", "n_timesteps", "policy", "frame_stack", "render_size"}
ALGOS = ("ppo", "dqn", "sac")
CONFIG_FILE, MODEL_FILE, CHECKPOINT_FILE, REPLAY_FILE = "config.json", "model.zip", "checkpoint.zip", "replay.pkl"


class BaselineConfigError(ValueError):
    """Bad hyperparameters, or an output directory that holds a different training run."""


def algo_class(name: str) -> Any:
    from gea_envs._deps import require

    sb3 = require("stable_baselines3", "baselines", "SB3 baselines")
    if name not in ALGOS:
        raise BaselineConfigError(f"unknown algorithm {name!r}; choose one of {list(ALGOS)}")
    return getattr(sb3, name.upper())


def load_hyperparams(algo: str, benchmark: str, task: str, path: Path | None = None,
                     source: str = "rgb") -> dict[str, Any]:
    """``default`` of the benchmark, updated with the task's own entry. Policies on the privileged
    state (``source="state"``) read the entry ``<benchmark>-state``."""
    path = path or HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        raise BaselineConfigError(f"no hyperparameters for {algo!r}: {path} does not exist")
    data = yaml.safe_load(path.read_text()) or {}
    key = benchmark if source == "rgb" else f"{benchmark}-{source}"
    if key not in data:
        raise BaselineConfigError(f"{path}: no entry for {key!r} (has: {sorted(data)})")
    entry = data[key]
    return {**entry.get("default", {}), **entry.get(task, {})}


@dataclass
class TrainConfig:
    """Everything that defines a training run; saved as config.json next to the model."""

    benchmark: str
    tasks: list[str]
    algo: str
    seed: int
    timesteps: int
    n_envs: int
    render_size: int
    frame_stack: int
    policy: str
    algo_kwargs: dict[str, Any]
    observation: dict[str, Any]
    action_type: str
    text_actions: list[str] = field(default_factory=list)
    split: str = "train"

    def identity(self) -> dict[str, Any]:
        data = asdict(self)
        data.pop("timesteps")  # a longer budget continues the same run
        return data


def describe_run(path: str | Path) -> str:
    """A training run's budget in words, for the leaderboard's tables (``--agent sb3:DIR``)."""
    import csv

    root = resolve_checkpoint("sb3", str(path).split(",")[0])  # agent options (",sample") follow the directory
    config = json.loads((root / CONFIG_FILE).read_text())
    steps, seconds = 0, 0.0
    for log in sorted((root / "logs").glob("*/progress.csv")):
        rows = list(csv.DictReader(log.open()))
        if rows:
            steps = max(steps, int(float(rows[-1]["time/total_timesteps"])))
            seconds += float(rows[-1]["time/time_elapsed"])
    sees = "privileged state" if config["observation"].get("source") == "state" else f"RGB {config['render_size']} px"
    envs = f"{config['n_envs']} env" + ("s" if config["n_envs"] > 1 else "")
    text = f"{config['algo'].upper()} on {sees}, {steps or config['timesteps']:,} env steps ({envs})"
    return text + (f", {seconds / 60:.0f} min" if seconds else "")


def default_policy(observation: Any) -> str:
    if observation.with_instruction:
        return "MultiInputPolicy"
    return "MlpPolicy" if observation.source == "state" else "CnnPolicy"


def build_config(args: argparse.Namespace) -> TrainConfig:
    import gea_envs
    from gea_agent.baselines.adapters import ObservationConfig

    bench = gea_envs.benchmark_config(args.benchmark)
    for task in args.task:
        bench.task(task)
    bench.check_split(args.split)
    env = gea_envs.make(bench.env_id(args.task[0]), split=args.split)
    spec = gea_envs.spec_of(env)
    env.close()
    if args.algo == "sac" and spec.action_type != "continuous":
        raise BaselineConfigError(f"SAC needs continuous actions; {args.benchmark} takes text actions (use ppo/dqn)")
    if args.algo == "dqn" and spec.action_type != "text":
        raise BaselineConfigError(f"DQN needs discrete actions; {args.benchmark} takes vectors (use ppo/sac)")
    params = load_hyperparams(args.algo, args.benchmark, args.task[0], args.hyperparams, args.observation)
    observation = ObservationConfig(with_instruction=len(args.task) > 1, source=args.observation)
    if observation.with_instruction and int(params.get("frame_stack", 0)) > 1:
        raise BaselineConfigError("frame_stack is supported for single-task (image-only) policies")
    if observation.with_instruction and "features_extractor" in params.get("policy_kwargs", {}):
        # Dict observations go through SB3's CombinedExtractor (NatureCNN + flatten), not an image CNN.
        params = {**params, "policy_kwargs": {k: v for k, v in params["policy_kwargs"].items()
                                              if k not in ("features_extractor", "features_extractor_kwargs")}}
    return TrainConfig(
        benchmark=args.benchmark,
        tasks=list(args.task),
        algo=args.algo,
        seed=args.seed,
        timesteps=args.timesteps or int(params.get("n_timesteps", 100_000)),
        n_envs=args.n_envs or int(params.get("n_envs", 1)),
        render_size=args.render_size or int(params.get("render_size", bench.render_size)),
        frame_stack=int(params.get("frame_stack", 0)),
        policy=params.get("policy", default_policy(observation)),
        algo_kwargs={k: v for k, v in params.items() if k not in RUN_KEYS},
        observation=observation.to_dict(),
        action_type=spec.action_type,
        text_actions=list(spec.text_actions),
        split=args.split,
    )


def make_vec_env(config: TrainConfig) -> Any:
    """``n_envs`` adapted envs (tasks round-robin) in a DummyVecEnv: cheap envs step faster in one
    process than through SubprocVecEnv's pipes on 2 cores."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    import gea_envs
    from gea_agent.baselines.adapters import ObservationConfig, adapt_env

    observation = ObservationConfig(**config.observation)
    bench = gea_envs.benchmark_config(config.benchmark)

    def factory(task: str) -> Any:
        return lambda: Monitor(adapt_env(
            gea_envs.make(bench.env_id(task), split=config.split, render_size=config.render_size), observation))

    venv = DummyVecEnv([factory(config.tasks[i % len(config.tasks)]) for i in range(config.n_envs)])
    venv.seed(config.seed)
    return VecFrameStack(venv, config.frame_stack) if config.frame_stack > 1 else venv


def _progress_callback(total: int, initial: int, enabled: bool) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Progress(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, initial=initial, unit="step", disable=not enabled, dynamic_ncols=True)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return Progress()


def _checkpoint_callback(out: Path, every: int, off_policy: bool) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoint(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.last = 0

        def _on_step(self) -> bool:
            if self.num_timesteps - self.last >= every:
                save_checkpoint(self.model, out, off_policy)
                self.last = self.num_timesteps
            return True

    return Checkpoint()


def save_checkpoint(model: Any, out: Path, off_policy: bool) -> None:
    """Model (and replay buffer) written to temporary files, then renamed: a kill never leaves a
    half-written checkpoint."""
    tmp = out / "checkpoint.tmp.zip"
    model.save(tmp)
    if off_policy:
        model.save_replay_buffer(out / "replay.tmp.pkl")
        (out / "replay.tmp.pkl").replace(out / REPLAY_FILE)
    tmp.replace(out / CHECKPOINT_FILE)


def train(config: TrainConfig, out: Path, checkpoint_every: int, progress: bool = True) -> Path:
    """Train (or resume) and return the path of the final model."""
    import torch
    from stable_baselines3.common.logger import configure

    torch.set_num_threads(1)  # measured on 2 cores: several times faster than 2 threads under load
    out.mkdir(parents=True, exist_ok=True)
    config_path = out / CONFIG_FILE
    if config_path.exists():
        previous = TrainConfig(**json.loads(config_path.read_text()))
        if previous.identity() != config.identity():
            raise BaselineConfigError(f"{out} holds a different training run; use a new --out (or the same options)")
    config_path.write_text(json.dumps(asdict(config), indent=2))

    algo = algo_class(config.algo)
    off_policy = config.algo in ("dqn", "sac")
    venv = make_vec_env(config)
    checkpoint = out / CHECKPOINT_FILE
    if checkpoint.exists():
        model = algo.load(checkpoint, env=venv, device="cpu")
        if off_policy and (out / REPLAY_FILE).exists():
            model.load_replay_buffer(out / REPLAY_FILE)
        print(f"resuming {out} at step {model.num_timesteps}", file=sys.stderr)
    else:
        from gea_agent.baselines.networks import resolve_policy_kwargs

        kwargs = dict(config.algo_kwargs)
        if "policy_kwargs" in kwargs:
            try:
                kwargs["policy_kwargs"] = resolve_policy_kwargs(kwargs["policy_kwargs"])
            except ValueError as err:
                raise BaselineConfigError(str(err)) from err
        model = algo(config.policy, venv, seed=config.seed, device="cpu", verbose=0, **kwargs)
    done = model.num_timesteps
    remaining = config.timesteps - done
    if remaining > 0:
        model.set_logger(configure(str(out / "logs" / f"from_step_{done:09d}"), ["csv"]))
        model.learn(
            remaining,
            reset_num_timesteps=False,
            callback=[_progress_callback(config.timesteps, done, progress),
                      _checkpoint_callback(out, checkpoint_every, off_policy)],
        )
        save_checkpoint(model, out, off_policy)
    model.save(out / MODEL_FILE)
    venv.close()
    return out / MODEL_FILE


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gea-baselines", description=__doc__.split("\n")[0],
                                     formatter_class=DefaultsHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    t = commands.add_parser("train", help="train (or resume) an SB3 specialist", formatter_class=DefaultsHelpFormatter)
    t.add_argument("--benchmark", required=True)
    t.add_argument("--task", required=True, action="append", help="repeat for a multi-task policy")
    t.add_argument("--algo", choices=ALGOS, default="ppo")
    t.add_argument("--timesteps", type=int, help="total environment steps (default: hyperparams n_timesteps)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--n-envs", type=int)
    t.add_argument("--render-size", type=int, help="image size the policy sees (default: hyperparams)")
    t.add_argument("--split", default="train")
    t.add_argument("--observation", choices=("rgb", "state"), default="rgb",
                   help="what the policy sees: the RGB frame (a baseline) or the privileged simulator "
                        "state (an expert for domains without a scripted one)")
    t.add_argument("--hyperparams", type=Path, help="a zoo-style YAML instead of the shipped one")
    t.add_argument("--checkpoint-every", type=int, default=20_000)
    t.add_argument("--out", required=True, type=Path)
    t.add_argument("--no-progress", action="store_true")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from gea_envs._deps import MissingDependencyError  # after parsing: --help imports no env registry

    try:
        if args.timesteps is not None and args.timesteps < 1:
            raise BaselineConfigError(f"--timesteps must be positive, got {args.timesteps}")
        config = build_config(args)
        path = train(config, args.out, args.checkpoint_every, progress=not args.no_progress)
    except (BaselineConfigError, KeyError, MissingDependencyError) as err:
        print(f"gea-baselines: error: {err.args[0] if err.args else err}", file=sys.stderr)
        return 2
    print(f"model: {path}\nevaluate: gea-leaderboard run --agent sb3:{args.out} --benchmarks {config.benchmark} "
          f"--tasks {','.join(config.tasks)} --out runs/eval-{args.out.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
