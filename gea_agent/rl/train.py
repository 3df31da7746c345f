"""``gea-rl``: GEA stage 2, online PPO (+ lambda * SFT) with LoRA, read top to bottom like CleanRL's ppo.py.

Paper ("Stage 2", "PPO Details", "Training Details", appendix "RL Training Additional Details"):
LoRA (r=128, alpha=32, dropout 0.1) on the LLM, all else frozen; a value MLP from scratch (4
layers, hidden 2048) on the mean-pooled visual tokens and the LLM's final activation at the last
observation token; PopArt per task; rollout 128, 2 PPO epochs x 6 minibatches, clip 0.2, AdamW
lr 3e-4 without schedule, entropy coefficient 1e-4 on the normalised entropy, GAE tau 0.95,
gamma 0.999; L = L_PPO + 0.1 L_SFT. Choices the paper leaves open are marked "not from the paper".

Layout of ``--out``: ``run.json`` (settings; resuming with others is refused), ``log.csv`` (one row
per update; TensorBoard events beside it when ``tensorboard`` is installed), ``train_state/state.pt``
(everything a bit-identical resume needs; each env as its episode's seed + actions, replayed on
resume: gea_agent.rl.envs) and ``model/``: a plain GEA checkpoint with LoRA merged into the LLM, so
``--agent gea:OUT/model`` needs no new loader, and its ``rl_run.json`` (the RL budget, for describe).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from gea_api.cli import DefaultsHelpFormatter
from gea_envs._deps import extra_imports

with extra_imports("gea-rl"):  # torch, transformers, peft: the 'agent' extra
    import torch

    from gea_agent.rl.actor import LORA_TARGET, GEAActorCritic, Sample
    from gea_agent.rl.envs import EnvPool, ProcessEnvPool, make_pool
    from gea_agent.rl.ppo import explained_variance, gae, ppo_policy_loss

STATE_DIR, STATE_FILE, LOG_FILE, MODEL_DIR = "train_state", "state.pt", "log.csv", "model"
RECORD_FILE = "rl_run.json"  # in MODEL_DIR: the budget behind the checkpoint (gea_agent.mllm.agent.describe)
# Privileged inputs the critic may read beside its features (the paper's "optional privileged state").
# "step": the episode's step count / STEP_SCALE. A context-1 policy cannot see how long its episode has
# run, yet in a time-limited task the return-to-go depends on it: on GEA-Base's sampled BabyAI episodes
# E[G | step] alone explains 12-44% of the return-to-go's variance per level (docs/rl.md, session 16).
# "privileged": the step input and, beside it, each env's gea_envs.privileged_state (zero-padded to the
# widest task's): in BabyAI the shortest path's length to the subgoal, which a critic of frame features has
# to infer; its temporal differences then credit each step's progress (docs/rl.md, session 18).
CRITIC_STATES = {"none": 0, "step": 1, "privileged": None}
STEP_SCALE = 100.0


@dataclass
class RLConfig:
    init: str  # the GEA checkpoint to start from (a directory or a shipped name such as "tiny")
    out: str
    env_ids: list[str] = field(default_factory=lambda: ["gea/BabyAI-GoToRedBallNoDists-v0"])
    envs_per_task: int = 4  # the paper runs 6 per GPU (appendix); batched through one policy forward
    env_workers: int = 0  # 0: envs step in the trainer's process; N: in N worker processes (same results)
    split: str = "train"
    render_size: int | None = None  # None: the env's default (the model resizes to its image size)
    # More keyword arguments of every env, as KEY=VALUE (VALUE read as YAML), e.g. BabyAI's dense
    # "progress_reward=0.05" (not from the paper: its RL domains have dense rewards of their own).
    env_options: list[str] = field(default_factory=list)
    updates: int = 100
    rollout: int = 128
    epochs: int = 2
    minibatches: int = 6
    lr: float = 3e-4
    value_lr: float = 1.5e-4  # the paper's "value function learning [rate] of 1.5e-4" (read as a rate)
    weight_decay: float = 0.01  # AdamW's default (not from the paper)
    clip: float = 0.2
    ent_coef: float = 1e-4
    vf_coef: float = 0.5  # not from the paper (CleanRL's); only the value MLP sees it (inputs detached)
    gamma: float = 0.999
    gae_lambda: float = 0.95
    norm_adv: bool = True  # per-minibatch advantage normalisation (CleanRL; not from the paper)
    max_grad_norm: float = 0.5  # not from the paper (CleanRL's)
    lora_r: int = 128
    lora_alpha: int = 32
    lora_dropout: float = 0.1
    lora_target: str = LORA_TARGET  # a regex of module names, or 'llm' / 'vision' (actor.lora_target_modules)
    value_hidden: int = 2048
    value_layers: int = 4
    critic_state: str = "none"  # privileged critic input (CRITIC_STATES); the policy never reads it
    # Sampling temperature of the policy PPO trains (not from the paper: 1). Below 1 the rollouts resemble
    # greedy decoding, so a failure that only greedy decoding meets (a memoryless policy's loops) is met in
    # training too; acting and scoring share it, so the ratio is that tempered policy's.
    temperature: float = 1.0
    popart_beta: float = 0.01  # not from the paper
    sft_data: list[str] = field(default_factory=list)  # stage-1 datasets for the joint loss (empty: PPO only)
    sft_coef: float = 0.1
    sft_batch_size: int = 2
    prefix_cache: bool = True
    seed: int = 0
    save_every: int = 1  # updates between train_state checkpoints
    threads: int = 1

    def identity(self) -> dict[str, Any]:
        """The settings a resume must share (not the budget or the bookkeeping)."""
        bookkeeping = ("updates", "save_every", "threads", "out", "env_workers")
        return {k: v for k, v in asdict(self).items() if k not in bookkeeping}


def env_options(config: RLConfig) -> dict[str, Any]:
    """``--env-options KEY=VALUE ...`` as keyword arguments (each VALUE parsed as YAML: 0.05, true, text)."""
    import yaml

    options = {}
    for item in config.env_options:
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier():
            raise ValueError(f"--env-options takes KEY=VALUE items, e.g. progress_reward=0.05; got {item!r}")
        options[key] = yaml.safe_load(value)
    return options


def make_envs(config: RLConfig) -> tuple[EnvPool | ProcessEnvPool, list[int]]:
    """The pool of ``envs_per_task`` envs of each task (slot order: task-major) and each slot's task."""
    tasks = [task for task in range(len(config.env_ids)) for _ in range(config.envs_per_task)]
    pool = make_pool([config.env_ids[t] for t in tasks], config.split, config.render_size, config.env_workers,
                     env_options(config))
    return pool, tasks


def check_embodiments(actor: GEAActorCritic, specs: list[Any], config: RLConfig) -> None:
    """Fail before the first step, naming the fix, when the checkpoint cannot act in one of the envs."""
    for task, env_id in enumerate(config.env_ids):
        spec = specs[task * config.envs_per_task]
        try:
            actor.constraint(spec)
        except ValueError as err:
            raise ValueError(f"{config.init} cannot act in {env_id}: {err}. Start from a checkpoint whose action "
                             f"tokenizer was trained with {spec.benchmark} actions (docs/rl.md, 'Home')") from err


def sft_loss_on(actor: GEAActorCritic, batch: dict[str, torch.Tensor], seed: int) -> torch.Tensor:
    """The SFT loss of ``batch``, its LoRA dropout drawn from its own seeded stream.

    The global torch RNG (the PPO forwards' dropout) is left where it was, so adding the SFT
    term (or only monitoring it, at weight 0) does not change PPO's random draws.
    """
    device = actor.model.device
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(seed)
        return actor.model(batch)


def critic_states(config: RLConfig, ep_length: np.ndarray, privileged: list[np.ndarray] | None = None,
                  width: int = 0) -> torch.Tensor | None:
    """Each env's privileged critic input (None for "none"): its episode's step count, and for
    "privileged" its env's privileged state (``privileged``, one per env) zero-padded to ``width``."""
    if config.critic_state == "none":
        return None
    steps = torch.from_numpy(ep_length / STEP_SCALE).float()[:, None]
    if config.critic_state != "privileged":
        return steps
    if privileged is None or len(privileged) != len(ep_length):
        raise ValueError("--critic-state privileged needs each env's privileged state")
    padded = torch.zeros(len(privileged), width)
    for slot, state in enumerate(privileged):
        padded[slot, :len(state)] = torch.from_numpy(state)
    return torch.cat([steps, padded], dim=1)


def privileged_width(config: RLConfig) -> int:
    """The widest privileged state among ``config.env_ids`` (one throwaway env each); 0 unless asked for.

    Fails before training, naming the fix, when an env exposes none.
    """
    if config.critic_state != "privileged":
        return 0
    import gea_envs
    from gea_agent.rl.envs import make_env

    widths = []
    for env_id in dict.fromkeys(config.env_ids):
        env = make_env(env_id, config.split, config.render_size, env_options(config))
        try:
            env.reset(seed=0)
            widths.append(len(gea_envs.privileged_state(env)))
        except gea_envs.ExpertUnavailableError as err:
            raise ValueError(f"--critic-state privileged: {env_id} has no privileged state ({err}); "
                             "use --critic-state step for it") from err
        finally:
            env.close()
    return max(widths)


def critic_state_dim(config: RLConfig, width: int = 0) -> int:
    if config.critic_state not in CRITIC_STATES:
        raise ValueError(f"unknown --critic-state {config.critic_state!r}; choose one of {sorted(CRITIC_STATES)}")
    fixed = CRITIC_STATES[config.critic_state]
    return 1 + width if fixed is None else fixed


def load_actor(config: RLConfig, privileged: int = 0) -> GEAActorCritic:
    """The actor-critic of ``config``; ``privileged``: the width of the envs' privileged states."""
    from gea_agent.checkpoints import resolve_checkpoint
    from gea_agent.mllm.model import GEAModel

    state_dim = critic_state_dim(config, privileged)
    model = GEAModel.load(resolve_checkpoint("gea", config.init))
    torch.manual_seed(config.seed)  # LoRA's and the value MLP's initial weights
    return GEAActorCritic(model, num_tasks=len(config.env_ids), lora_r=config.lora_r, lora_alpha=config.lora_alpha,
                          lora_dropout=config.lora_dropout, lora_target=config.lora_target,
                          value_hidden=config.value_hidden, value_layers=config.value_layers,
                          state_dim=state_dim, popart_beta=config.popart_beta,
                          record_logits=False, temperature=config.temperature)


class Logger:
    """``log.csv`` with a fixed header (and TensorBoard when the package is there)."""

    def __init__(self, directory: Path, columns: list[str], resume_update: int):
        self.path, self.columns = directory / LOG_FILE, columns
        rows = []
        if resume_update and self.path.is_file():  # drop rows of updates that the resume recomputes
            with self.path.open() as f:
                rows = [r for r in csv.DictReader(f) if int(r["update"]) <= resume_update]
        with self.path.open("w", newline="") as f:
            writer = csv.DictWriter(f, columns)
            writer.writeheader()
            writer.writerows(rows)
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tensorboard: Any = SummaryWriter(str(directory / "tensorboard"))
        except ImportError:  # tensorboard is optional: the CSV holds the same numbers
            self.tensorboard = None

    def write(self, row: dict[str, float]) -> None:
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, self.columns).writerow({c: row.get(c, "") for c in self.columns})
        if self.tensorboard is not None:
            for key, value in row.items():
                if key != "update" and isinstance(value, float | int) and math.isfinite(value):
                    self.tensorboard.add_scalar(key, value, int(row["update"]))
            self.tensorboard.flush()


def save_state(path: Path, **state: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)  # a crash while writing leaves the previous checkpoint intact


def start_episodes(pool: EnvPool | ProcessEnvPool, actor: GEAActorCritic, specs: list[Any], tasks: list[int],
                   seeds: np.random.Generator, slots: list[int]) -> dict[int, dict[str, Any]]:
    """New episodes in ``slots``: per slot (in order) an env reset seed, then the actor's sampling seed."""
    if not slots:
        return {}
    drawn = {slot: (int(seeds.integers(2**31)), int(seeds.integers(2**31))) for slot in slots}
    first = pool.reset({slot: env_seed for slot, (env_seed, _) in drawn.items()})
    for slot, (_, actor_seed) in drawn.items():
        actor.start(slot, specs[slot], first[slot]["instruction"], tasks[slot], actor_seed)
    return first


def claim_run_dir(config: Any) -> Path:
    """Create ``config.out`` and write its ``run.json``; refuse to resume a run with other settings.

    ``config`` is a trainer's dataclass with ``out`` and ``identity()`` (gea-rl's, gea-iql's).
    """
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    run_file = out / "run.json"
    if run_file.is_file():
        previous = json.loads(run_file.read_text())["identity"]
        # A setting added to the trainer after the run began is absent from its run.json: at its default it
        # is what that run did, so the run resumes.
        defaults = {f.name: f.default for f in fields(config)}
        current = config.identity()
        changed = sorted(k for k in current if previous.get(k, defaults.get(k)) != current[k])
        if changed:
            raise ValueError(f"{out} holds a run with other settings ({changed}); use another --out")
    run_file.write_text(json.dumps({"identity": config.identity(), "config": asdict(config)}, indent=1))
    return out


def train(config: RLConfig, log: Any = print) -> Path:
    torch.set_num_threads(config.threads)
    out = claim_run_dir(config)

    # -- model, optimiser, envs --------------------------------------------------------------------------
    width = privileged_width(config)
    actor = load_actor(config, width)
    lora = [p for n, p in actor.model.named_parameters() if p.requires_grad]
    critic = [*actor.value_mlp.parameters(), *actor.popart.parameters()]
    optimizer = torch.optim.AdamW([{"params": lora, "lr": config.lr}, {"params": critic, "lr": config.value_lr}],
                                  weight_decay=config.weight_decay)  # constant lr: no schedule (paper)
    pool, env_tasks = make_envs(config)
    specs = pool.specs()
    check_embodiments(actor, specs, config)
    task_names = [env_id.removeprefix("gea/").removesuffix("-v0") for env_id in config.env_ids]
    num_envs, steps = len(pool), config.rollout
    batch_size = num_envs * steps
    if batch_size < config.minibatches:
        raise ValueError(f"{batch_size} samples per rollout cannot fill {config.minibatches} minibatches")
    seeds = np.random.default_rng(config.seed)  # episode seeds, one stream for all envs
    sft_sampler = None
    if config.sft_data:
        from gea_agent.data.sampler import SpanSampler
        from gea_agent.mllm.sft import make_batch, open_sources

        sft_sampler = SpanSampler(open_sources(config.sft_data), context=actor.model.config.context,
                                  seed=config.seed, mode="every_target")

    # -- fresh start or exact resume ---------------------------------------------------------------------
    state_path = out / STATE_DIR / STATE_FILE
    start_update, sft_index, wall_s = 0, 0, 0.0
    ep_return, ep_length = np.zeros(num_envs), np.zeros(num_envs, dtype=np.int64)
    if state_path.is_file():
        state = torch.load(state_path, weights_only=False)
        missing = actor.load_state_dict(state["actor"], strict=False)
        if missing.unexpected_keys:
            raise ValueError(f"train_state holds unknown tensors {missing.unexpected_keys[:3]}")
        optimizer.load_state_dict(state["optimizer"])
        if not isinstance(state["envs"], list):
            raise ValueError(f"{state_path} holds pickled envs (an older gea-rl): it cannot resume; use another --out")
        observations = state["observations"]
        pool.restore(state["envs"], observations)  # fresh envs, reset with their seeds, actions replayed and checked
        for slot, saved in enumerate(state["slots"]):
            actor.start(slot, specs[slot], "", env_tasks[slot], 0)
            slot_state = actor.slots[slot]
            slot_state.prompt_ids = saved["prompt_ids"]
            slot_state.history.extend(saved["history"])
            slot_state.generator.set_state(saved["generator"])
        seeds.bit_generator.state = state["seeds"]
        ep_return, ep_length = state["ep_return"], state["ep_length"]
        start_update, sft_index = int(state["update"]), int(state["sft_index"])
        wall_s = float(state.get("wall_s", 0.0))
        torch.set_rng_state(state["torch_rng"])
        log(f"resuming {out} after update {start_update}")
    else:
        first = start_episodes(pool, actor, specs, env_tasks, seeds, list(range(num_envs)))
        observations = [first[slot] for slot in range(num_envs)]
    columns = ["update", "global_step", "steps_per_s", "rollout_steps_per_s", "episodes", "return", "success",
               "entropy", "policy_loss", "value_loss", "sft_loss", "approx_kl", "clip_fraction", "explained_variance"]
    for name in task_names:
        columns += [f"return/{name}", f"success/{name}", f"popart_mean/{name}", f"popart_std/{name}"]
    logger = Logger(out, columns, start_update)
    slots = list(range(num_envs))
    tasks_t = torch.tensor(env_tasks)

    def critic_inputs(lengths: np.ndarray) -> torch.Tensor | None:
        privileged = pool.privileged_states() if config.critic_state == "privileged" else None
        return critic_states(config, lengths, privileged, width)

    try:
        for update in range(start_update + 1, config.updates + 1):
            started = time.perf_counter()
            # -- rollout: sample constrained actions, step every env (in process or in the workers) --------------
            actor.eval()  # no LoRA dropout while acting: the stored log-probs are the policy's
            samples: list[Sample] = []
            rewards, ends = torch.zeros(steps, num_envs), torch.zeros(steps, num_envs)
            values, log_probs = torch.zeros(steps, num_envs), torch.zeros(steps, num_envs)
            finished: list[tuple[int, float, float]] = []  # (task, return, success)
            for t in range(steps):
                step = actor.act(slots, [o["rgb"] for o in observations], critic_inputs(ep_length),
                                 prefix_cache=config.prefix_cache)
                samples += step.samples
                values[t], log_probs[t] = step.values, step.log_probs
                ended = []
                for slot, (obs, reward, terminated, truncated, info) in enumerate(pool.step(step.actions)):
                    rewards[t, slot] = reward
                    ep_return[slot] += reward
                    ep_length[slot] += 1
                    observations[slot] = obs
                    if terminated or truncated:
                        ends[t, slot] = 1.0
                        finished.append((env_tasks[slot], float(ep_return[slot]), float(info.get("success", False))))
                        ep_return[slot], ep_length[slot] = 0.0, 0
                        ended.append(slot)
                for slot, obs in start_episodes(pool, actor, specs, env_tasks, seeds, ended).items():
                    observations[slot] = obs
            last_values = actor.value(slots, [o["rgb"] for o in observations], critic_inputs(ep_length))
            rollout_time = time.perf_counter() - started

            # -- advantages, then PopArt statistics (the outputs they rescale stay the same) --------------------
            advantages, returns = gae(rewards, values, ends, last_values, config.gamma, config.gae_lambda)
            flat_tasks = tasks_t.repeat(steps)  # samples are step-major: sample i is env i % num_envs
            actor.popart.update(returns.flatten(), flat_tasks)
            flat_adv, flat_returns, flat_logp = advantages.flatten(), returns.flatten(), log_probs.flatten()
            targets = actor.popart.normalize(flat_returns, flat_tasks).float()

            # -- PPO epochs ------------------------------------------------------------------------------------
            actor.train()
            order = torch.Generator().manual_seed(config.seed * 1_000_003 + update)
            stats: dict[str, list[float]] = {k: [] for k in ("policy_loss", "value_loss", "entropy", "approx_kl",
                                                              "clip_fraction", "sft_loss")}
            predicted = torch.zeros(batch_size)
            for _epoch in range(config.epochs):
                for chunk in torch.randperm(batch_size, generator=order).chunk(config.minibatches):
                    new_logp, entropy, new_values = actor.evaluate([samples[i] for i in chunk.tolist()])
                    adv = flat_adv[chunk]
                    if config.norm_adv and len(chunk) > 1:
                        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                    policy_loss, pstats = ppo_policy_loss(new_logp, flat_logp[chunk], adv, config.clip)
                    value_loss = 0.5 * (new_values - targets[chunk]).pow(2).mean()
                    loss = policy_loss + config.vf_coef * value_loss - config.ent_coef * entropy.mean()
                    if sft_sampler is not None:  # the joint loss L_PPO + lambda L_SFT (at lambda 0: only logged)
                        spans = [sft_sampler.sample(sft_index + k) for k in range(config.sft_batch_size)]
                        with torch.set_grad_enabled(config.sft_coef != 0):
                            sft_loss = sft_loss_on(actor, make_batch(actor.model, spans)[0],
                                                   seed=config.seed * 1_000_003 + sft_index)
                        sft_index += config.sft_batch_size
                        if config.sft_coef != 0:
                            loss = loss + config.sft_coef * sft_loss
                        stats["sft_loss"].append(float(sft_loss.detach()))
                    optimizer.zero_grad()
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_([*lora, *critic], config.max_grad_norm)
                    optimizer.step()
                    predicted[chunk] = new_values.detach()
                    for key, value in (("policy_loss", policy_loss), ("value_loss", value_loss),
                                       ("entropy", entropy.mean())):
                        stats[key].append(float(value.detach()))
                    stats["approx_kl"].append(pstats.approx_kl)
                    stats["clip_fraction"].append(pstats.clip_fraction)
            actor.refresh_prefixes()  # LoRA moved: every episode's prompt cache is stale

            # -- log, checkpoint ---------------------------------------------------------------------------------
            elapsed = time.perf_counter() - started
            wall_s += elapsed
            row: dict[str, float] = {"update": update, "global_step": update * batch_size,
                                     "steps_per_s": batch_size / elapsed,
                                     "rollout_steps_per_s": batch_size / rollout_time,
                                     "episodes": len(finished),
                                     "return": float(np.mean([f[1] for f in finished])) if finished else float("nan"),
                                     "success": float(np.mean([f[2] for f in finished])) if finished else float("nan"),
                                     "explained_variance": explained_variance(predicted, targets)}
            row.update({k: float(np.mean(v)) if v else float("nan") for k, v in stats.items()})
            for task, name in enumerate(task_names):
                mine = [f for f in finished if f[0] == task]
                row[f"return/{name}"] = float(np.mean([f[1] for f in mine])) if mine else float("nan")
                row[f"success/{name}"] = float(np.mean([f[2] for f in mine])) if mine else float("nan")
                row[f"popart_mean/{name}"] = float(actor.popart.mean[task])
                row[f"popart_std/{name}"] = float(actor.popart.std[task])
            logger.write(row)
            log(f"update={update} steps={update * batch_size} return={row['return']:.3f} success={row['success']:.2f} "
                f"entropy={row['entropy']:.3f} kl={row['approx_kl']:.4f} value_loss={row['value_loss']:.4f} "
                f"steps/s={row['steps_per_s']:.1f}")
            if update % config.save_every == 0 or update == config.updates:
                save_state(state_path, update=update, actor=actor.trainable_state(), optimizer=optimizer.state_dict(),
                           envs=pool.records(), observations=observations, seeds=seeds.bit_generator.state,
                           slots=[{"prompt_ids": s.prompt_ids, "history": list(s.history),
                                   "generator": s.generator.get_state()} for s in (actor.slots[i] for i in slots)],
                           ep_return=ep_return, ep_length=ep_length, sft_index=sft_index,
                           torch_rng=torch.get_rng_state(), wall_s=wall_s)
    finally:
        pool.close()  # the worker processes too, also when training stops with an error

    # -- the result: a plain GEA checkpoint with LoRA merged in ---------------------------------------------
    from gea_agent.checkpoints import init_provenance, resolve_checkpoint
    from gea_agent.mllm.model import GEAModel

    merged = actor.merged_model(GEAModel.load(resolve_checkpoint("gea", config.init)))
    merged.save(out / MODEL_DIR)
    record = {"format": "gea-rl/1", **init_provenance(config.init),
              "env_ids": config.env_ids, "split": config.split, "envs_per_task": config.envs_per_task,
              "env_options": env_options(config),
              "updates": config.updates, "env_steps": config.updates * batch_size, "wall_s": round(wall_s, 1),
              "sft_data": config.sft_data, "sft_coef": config.sft_coef if config.sft_data else 0.0,
              "lora_r": config.lora_r, "critic_state": config.critic_state, "temperature": config.temperature}
    (out / MODEL_DIR / RECORD_FILE).write_text(json.dumps(record, indent=1))
    log(f"wrote {out / MODEL_DIR} (--agent gea:{out / MODEL_DIR})")
    return out / MODEL_DIR


def parse_args(argv: list[str] | None) -> RLConfig:
    parser = argparse.ArgumentParser(prog="gea-rl", description=__doc__.split("\n\n")[0],
                                     formatter_class=DefaultsHelpFormatter)
    defaults = {f.name: f for f in fields(RLConfig)}
    for f in fields(RLConfig):
        flag = "--" + f.name.replace("_", "-")
        required = f.name in ("init", "out")
        default = None if required else (f.default_factory() if callable(f.default_factory) else f.default)
        if f.type in ("bool",):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default)
        elif f.type.startswith("list"):
            parser.add_argument(flag, nargs="+", default=default)
        else:
            kind = {"int": int, "float": float, "int | None": int}.get(f.type, str)
            parser.add_argument(flag, type=kind, default=default, required=required)
    args = vars(parser.parse_args(argv))
    return RLConfig(**{k: args[k] for k in defaults})


def main(argv: list[str] | None = None) -> int:
    train(parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
