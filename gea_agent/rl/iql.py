"""``gea-iql``: offline RL (IQL, Kostrikov et al. 2021) on a GEA checkpoint, read top to bottom like CleanRL.

The paper's "Offline RL" arm of its online-vs-offline comparison (Habitat Pick analysis, table
"online learning"): GEA-Base collects trajectories with action sampling, successes and failures
with their rewards (``gea-collect --expert gea:CKPT,temperature=1 --keep-failures``), and IQL
trains on them. As in gea-rl: LoRA on the LLM (all else frozen), the critic on the mean-pooled
visual tokens of the current frame and the LLM's final activation at the last observation token
(:meth:`GEAActorCritic.score`, features detached: the critic trains its heads only). Here

* ``V(s)`` is gea-rl's value MLP (its PopArt layer left at identity statistics: one output per task),
  trained by **expectile regression** towards the target Q: ``L_V = E |tau - 1(u < 0)| u^2``,
  ``u = min_i Q'_i(s, a) - V(s)``;
* two ``Q_i(s, a)`` heads (same MLP shape) also read the LLM's activation at the action's last token,
  trained by **TD** ``L_Q = sum_i E (r + gamma (1 - end) V(s') - Q_i(s, a))^2``; their target copies
  ``Q'_i`` follow by Polyak averaging;
* the policy is extracted by **advantage-weighted regression** on the action's log-prob under the
  leaderboard's constrained decoding: ``L_pi = -E min(exp(beta (Q'(s, a) - V(s))), max_weight) log pi(a|s)``.

``end`` is 1 at an episode's last step whether it succeeded or ran out of time (gea-rl's convention:
truncated episodes are not bootstrapped). Defaults: gamma 0.999 (the paper's RL discount), LoRA as
gea-rl's (paper: r 128, alpha 32, dropout 0.1), heads of gea-rl's critic size (4 layers, hidden 2048),
lr 3e-4 (the paper's RL rate); tau 0.7, beta 3, max weight 100, Polyak 0.005, batch 16 are IQL's
(not from the paper, which names only the algorithm).

Layout of ``--out`` as gea-rl's: ``run.json`` (settings; resuming with others is refused),
``log.csv``, ``train_state/state.pt`` (LoRA, heads, target heads, optimizer, torch RNG; minibatch
``u`` is a pure function of ``(seed, u)``, so a resume is bit-identical) and ``model/``: a plain GEA
checkpoint with LoRA merged in (``--agent gea:OUT/model``) and ``iql_run.json``, its offline budget.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from gea_api.cli import DefaultsHelpFormatter
from gea_envs._deps import extra_imports

with extra_imports("gea-iql"):  # torch, transformers, peft: the 'agent' extra
    import torch
    from torch import nn

    from gea_agent.rl.actor import LORA_TARGET, GEAActorCritic, Sample, Scores
    from gea_agent.rl.train import LOG_FILE, MODEL_DIR, STATE_DIR, STATE_FILE, Logger, claim_run_dir, save_state

RECORD_FILE = "iql_run.json"  # in MODEL_DIR: the offline budget behind the checkpoint


@dataclass
class IQLConfig:
    init: str  # the GEA checkpoint to start from (a directory or a shipped name such as "babyai")
    data: list[str]  # gea-collect --keep-failures directories: successes and failures with their rewards
    out: str
    updates: int = 1000
    batch_size: int = 16  # transitions per update (not from the paper)
    lr: float = 3e-4  # LoRA (the paper's RL rate)
    head_lr: float = 3e-4  # V and Q heads (IQL's)
    weight_decay: float = 0.01  # AdamW's default (not from the paper)
    gamma: float = 0.999  # the paper's RL discount
    expectile: float = 0.7  # IQL's tau
    beta: float = 3.0  # AWR inverse temperature (IQL's)
    max_weight: float = 100.0  # AWR weights clipped here (IQL's)
    polyak: float = 0.005  # target Q <- (1 - polyak) target Q + polyak Q (IQL's)
    max_grad_norm: float = 0.5  # per group (LoRA, heads); not from the paper (gea-rl's)
    lora_r: int = 128
    lora_alpha: int = 32
    lora_dropout: float = 0.1
    lora_target: str = LORA_TARGET
    value_hidden: int = 2048
    value_layers: int = 4
    seed: int = 0
    save_every: int = 100  # updates between train_state checkpoints
    log_every: int = 10
    threads: int = 1
    tasks: list[str] = field(default_factory=list)  # only these tasks of the data (empty: all)

    def identity(self) -> dict[str, Any]:
        """The settings a resume must share (not the budget or the bookkeeping)."""
        bookkeeping = ("updates", "save_every", "log_every", "threads", "out")
        return {k: v for k, v in asdict(self).items() if k not in bookkeeping}


# -- the IQL arithmetic (free of models, for tests) ------------------------------------------------------
def expectile_loss(diff: torch.Tensor, tau: float) -> torch.Tensor:
    """``mean(|tau - 1(diff < 0)| diff^2)``: the asymmetric L2 whose minimiser is the tau-expectile of ``diff``'s
    target (``diff = target - prediction``; tau 0.5 is half the mean squared error)."""
    weight = torch.where(diff < 0, 1.0 - tau, tau)
    return (weight * diff.pow(2)).mean()


def awr_weights(advantages: torch.Tensor, beta: float, max_weight: float) -> torch.Tensor:
    """``min(exp(beta A), max_weight)`` (no gradient flows into them)."""
    return torch.exp(beta * advantages.detach()).clamp(max=max_weight)


def polyak_update(target: nn.Module, online: nn.Module, rate: float) -> None:
    with torch.no_grad():
        for t, o in zip(target.parameters(), online.parameters(), strict=True):
            t.mul_(1.0 - rate).add_(o, alpha=rate)


def td_targets(rewards: torch.Tensor, ends: torch.Tensor, next_values: torch.Tensor, gamma: float) -> torch.Tensor:
    """``r + gamma (1 - end) V(s')`` (``next_values`` is not read where ``end``)."""
    return rewards + gamma * (1.0 - ends) * torch.where(ends.bool(), 0.0, next_values)


# -- the offline data -------------------------------------------------------------------------------------
@dataclass
class OfflineEpisode:
    task: int  # index into OfflineData.tasks
    spec: Any  # EmbodimentSpec
    instruction: str
    frames: list[bytes]  # T + 1 PNGs (decoded when a batch reads them)
    actions: list[Any]  # T text actions or float vectors
    rewards: np.ndarray  # (T,) float32
    success: bool
    source: str  # "<dir>:<task>#<attempt>"


class OfflineData:
    """Every recorded episode of ``gea-collect`` directories: the ``attempts-*`` shards' successes and, with
    ``--keep-failures``, the ``failures-*`` shards' failed attempts, in (directory, task, attempt) order."""

    def __init__(self, paths: list[str], tasks: list[str] | None = None):
        import pyarrow.parquet as pq

        from gea_api.datasets.native import DATA_DIR, read_footer, read_manifest
        from gea_envs.core import EmbodimentSpec

        self.episodes: list[OfflineEpisode] = []
        self.tasks: list[str] = []  # "benchmark/task"
        for root in map(Path, paths):
            if not (root / DATA_DIR).is_dir():
                raise FileNotFoundError(f"{root} is not a gea-collect directory (no {DATA_DIR}/)")
            if (read_manifest(root) or {}).get("random_action_prob", 0.0) > 0:
                raise ValueError(f"{root} was collected with --random-action-prob: its recorded actions are the "
                                 "expert's labels, not the executed ones, so its transitions are not offline-RL "
                                 "data; collect without it")
            for task_dir in sorted(p for p in (root / DATA_DIR).iterdir() if p.is_dir()):
                if tasks and task_dir.name not in tasks:
                    continue
                found = []
                for path in sorted(task_dir.glob("*.parquet")):
                    if not path.name.startswith(("attempts-", "failures-")):
                        continue
                    footer = read_footer(path)
                    if not footer["episodes"]:
                        continue
                    spec = EmbodimentSpec.from_dict(footer["spec"])
                    text = spec.action_type == "text"
                    table = pq.read_table(path, columns=["frame", "action_text" if text else "action", "reward"])
                    frames = table.column("frame").to_pylist()
                    actions = table.column("action_text" if text else "action").to_pylist()
                    rewards = table.column("reward").to_pylist()
                    for entry in footer["episodes"]:
                        first, length = entry["row_offset"], entry["length"]
                        found.append((entry["episode"], spec, entry, frames[first: first + length + 1],
                                      actions[first: first + length], rewards[first: first + length]))
                for attempt, spec, entry, frames, actions, rewards in sorted(found, key=lambda item: item[0]):
                    key = f"{spec.benchmark}/{spec.task}"
                    if key not in self.tasks:
                        self.tasks.append(key)
                    if spec.action_type != "text":
                        actions = [np.asarray(a, np.float32) for a in actions]
                    self.episodes.append(OfflineEpisode(
                        self.tasks.index(key), spec, entry["instruction"], frames, actions,
                        np.asarray(rewards, np.float32), bool(entry["success"]), f"{root}:{task_dir.name}#{attempt}"))
        self.index = [(e, t) for e, episode in enumerate(self.episodes) for t in range(len(episode.actions))]
        if not self.index:
            raise ValueError(f"no transitions in {paths} (tasks {tasks or 'all'})")

    def __len__(self) -> int:
        return len(self.index)

    def summary(self) -> dict[str, Any]:
        successes = sum(e.success for e in self.episodes)
        return {"episodes": len(self.episodes), "successes": successes, "failures": len(self.episodes) - successes,
                "transitions": len(self.index), "tasks": self.tasks}


def make_sample(actor: GEAActorCritic, data: OfflineData, episode: int, step: int,
                cache: dict[tuple[int, int], torch.Tensor]) -> Sample:
    """Step ``step`` of an episode as gea-rl's rollout would have read it: prompt, the window of the
    model's ``context`` frames with the actions between them, the recorded action; its constraint."""
    from gea_api.datasets.native import decode_image

    ep = data.episodes[episode]
    model = actor.model
    prompts = model.prompts
    first = max(0, step - model.config.context + 1)
    ids = prompts.prompt_ids(ep.spec, ep.instruction)
    prompt_length = len(ids)
    pixels = []
    for k in range(first, step + 1):
        if (episode, k) not in cache:
            cache[(episode, k)] = model.pixels([decode_image(ep.frames[k])])[0]
        pixels.append(cache[(episode, k)])
        ids = ids + prompts.frame_ids()
        if k < step:
            ids = ids + prompts.action_ids(ep.spec, [ep.actions[k]])[0]
    action = tuple(prompts.action_ids(ep.spec, [ep.actions[step]])[0])
    return Sample(ids, pixels, action, actor.constraint(ep.spec), ep.task, prompt_length=prompt_length)


def check_actions(actor: GEAActorCritic, data: OfflineData, init: str) -> None:
    """Fail before training, naming the fix, where the checkpoint cannot score a recorded action."""
    for ep in data.episodes:
        try:
            constraint = actor.constraint(ep.spec)
        except ValueError as err:
            raise ValueError(f"{init} cannot act in {ep.source}: {err}") from err
        for action in ep.actions[:1] if ep.spec.action_type != "text" else set(ep.actions):
            ids = actor.model.prompts.action_ids(ep.spec, [action])[0]
            if not all(ids[k] in set(constraint.allowed_next(ids[:k])) for k in range(len(ids))) \
                    or not constraint.is_complete(ids):
                raise ValueError(f"{ep.source}: action {action!r} is not one of the valid actions of "
                                 f"{ep.spec.benchmark}/{ep.spec.task} under {init}'s constrained decoding")


# -- the heads -----------------------------------------------------------------------------------------------
class QHead(nn.Module):
    """``Q(s, a)`` per task: an MLP on [frame mean, observation activation, action activation] (inputs detached)."""

    def __init__(self, width: int, hidden: int, layers: int, num_tasks: int):
        super().__init__()
        parts: list[nn.Module] = []
        for _ in range(layers - 1):
            parts += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        self.mlp = nn.Sequential(*parts, nn.Linear(width, num_tasks))

    def forward(self, scores: Scores) -> torch.Tensor:
        x = torch.cat([scores.frame_means.float(), scores.obs_hidden.detach().float(),
                       scores.action_hidden.detach().float()], dim=-1)
        return self.mlp(x).gather(1, scores.tasks.to(x.device)[:, None])[:, 0]


def state_value(actor: GEAActorCritic, scores: Scores) -> torch.Tensor:
    """``V(s)``: gea-rl's critic on the same features (its PopArt statistics stay at mean 0, std 1)."""
    return actor.popart(actor.value_features(scores.frame_means, scores.obs_hidden, None), scores.tasks)


def load_actor(config: IQLConfig, num_tasks: int) -> tuple[GEAActorCritic, nn.ModuleList]:
    from gea_agent.checkpoints import resolve_checkpoint
    from gea_agent.mllm.model import GEAModel

    model = GEAModel.load(resolve_checkpoint("gea", config.init))
    torch.manual_seed(config.seed)  # LoRA's, V's and the Q heads' initial weights
    actor = GEAActorCritic(model, num_tasks=num_tasks, lora_r=config.lora_r, lora_alpha=config.lora_alpha,
                           lora_dropout=config.lora_dropout, lora_target=config.lora_target,
                           value_hidden=config.value_hidden, value_layers=config.value_layers)
    backbone = model.config.backbone
    width = backbone.vision_hidden + 2 * backbone.text_hidden
    q = nn.ModuleList([QHead(width, config.value_hidden, config.value_layers, num_tasks) for _ in range(2)])
    return actor, q.to(model.device)


def train(config: IQLConfig, log: Any = print) -> Path:
    torch.set_num_threads(config.threads)
    out = claim_run_dir(config)

    # -- data, model, heads, optimiser ---------------------------------------------------------------------
    data = OfflineData(config.data, config.tasks or None)
    log(f"offline data: {data.summary()}")
    actor, q = load_actor(config, len(data.tasks))
    check_actions(actor, data, config.init)
    q_target = copy.deepcopy(q).requires_grad_(False)
    lora = [p for p in actor.model.parameters() if p.requires_grad]
    heads = [*actor.value_mlp.parameters(), *actor.popart.parameters(), *q.parameters()]
    optimizer = torch.optim.AdamW([{"params": lora, "lr": config.lr}, {"params": heads, "lr": config.head_lr}],
                                  weight_decay=config.weight_decay)

    # -- fresh start or exact resume ---------------------------------------------------------------------
    state_path = out / STATE_DIR / STATE_FILE
    start_update, wall_s = 0, 0.0
    if state_path.is_file():
        state = torch.load(state_path, weights_only=False)
        missing = actor.load_state_dict(state["actor"], strict=False)
        if missing.unexpected_keys:
            raise ValueError(f"train_state holds unknown tensors {missing.unexpected_keys[:3]}")
        q.load_state_dict(state["q"])
        q_target.load_state_dict(state["q_target"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rng"])
        start_update, wall_s = int(state["update"]), float(state["wall_s"])
        log(f"resuming {out} after update {start_update}")
    columns = ["update", "samples_per_s", "policy_loss", "v_loss", "q_loss", "v", "q", "advantage", "weight",
               "clipped_fraction", "log_prob"]
    logger = Logger(out, columns, start_update)

    for update in range(start_update + 1, config.updates + 1):
        started = time.perf_counter()
        # -- a minibatch of transitions: a pure function of (seed, update) ------------------------------------
        rng = np.random.default_rng([config.seed, update])
        cache: dict[tuple[int, int], torch.Tensor] = {}  # this update's decoded frames (windows share them)
        picks = [data.index[i] for i in rng.integers(len(data), size=config.batch_size)]
        samples = [make_sample(actor, data, e, t, cache) for e, t in picks]
        device = actor.model.device
        rewards = torch.tensor([float(data.episodes[e].rewards[t]) for e, t in picks], device=device)
        ends = torch.tensor([float(t == len(data.episodes[e].actions) - 1) for e, t in picks], device=device)
        following = [(e, t + 1) for e, t in picks if t + 1 < len(data.episodes[e].actions)]

        actor.train()  # LoRA dropout and the heads train; the frozen GEA model stays in eval mode
        scores = actor.score(samples)  # with gradients into LoRA (through the log-probs only)
        with torch.no_grad():
            next_values = torch.zeros(len(picks), device=device)
            if following:
                later = state_value(actor, actor.score([make_sample(actor, data, e, t, cache) for e, t in following]))
                next_values[ends == 0] = later.float()
            targets = td_targets(rewards, ends, next_values, config.gamma)
            target_q = torch.minimum(q_target[0](scores), q_target[1](scores))

        # -- the three losses: expectile V, TD Q, advantage-weighted log-likelihood ---------------------------
        v = state_value(actor, scores)
        v_loss = expectile_loss(target_q - v, config.expectile)
        q_loss = sum(((head(scores) - targets) ** 2).mean() for head in q)
        advantages = target_q - v.detach()
        weights = awr_weights(advantages, config.beta, config.max_weight)
        policy_loss = -(weights * scores.log_probs).mean()
        optimizer.zero_grad()
        (policy_loss + v_loss + q_loss).backward()
        if config.max_grad_norm:
            torch.nn.utils.clip_grad_norm_(lora, config.max_grad_norm)
            torch.nn.utils.clip_grad_norm_(heads, config.max_grad_norm)
        optimizer.step()
        polyak_update(q_target, q, config.polyak)

        # -- log, checkpoint -----------------------------------------------------------------------------------
        elapsed = time.perf_counter() - started
        wall_s += elapsed
        if update % config.log_every == 0 or update == config.updates:
            means = {"policy_loss": policy_loss, "v_loss": v_loss, "q_loss": q_loss, "v": v, "q": target_q,
                     "advantage": advantages, "weight": weights, "log_prob": scores.log_probs,
                     "clipped_fraction": (weights >= config.max_weight).float()}
            row = {"update": update, "samples_per_s": len(picks) / elapsed,
                   **{k: float(t.detach().mean()) for k, t in means.items()}}
            logger.write(row)
            log(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
        if update % config.save_every == 0 or update == config.updates:
            save_state(state_path, update=update, actor=actor.trainable_state(), q=q.state_dict(),
                       q_target=q_target.state_dict(), optimizer=optimizer.state_dict(),
                       torch_rng=torch.get_rng_state(), wall_s=wall_s)

    # -- the result: a plain GEA checkpoint with LoRA merged in (as gea-rl's) -----------------------------------
    from gea_agent.checkpoints import init_provenance, resolve_checkpoint
    from gea_agent.mllm.model import GEAModel

    merged = actor.merged_model(GEAModel.load(resolve_checkpoint("gea", config.init)))
    merged.save(out / MODEL_DIR)
    record = {"format": "gea-iql/1", **init_provenance(config.init),
              "data": config.data, **data.summary(), "updates": config.updates, "batch_size": config.batch_size,
              "env_steps": 0, "wall_s": round(wall_s, 1), "gamma": config.gamma, "expectile": config.expectile,
              "beta": config.beta, "lora_r": config.lora_r}
    (out / MODEL_DIR / RECORD_FILE).write_text(json.dumps(record, indent=1))
    log(f"wrote {out / MODEL_DIR} (--agent gea:{out / MODEL_DIR}); log: {out / LOG_FILE}")
    return out / MODEL_DIR


def parse_args(argv: list[str] | None) -> IQLConfig:
    parser = argparse.ArgumentParser(prog="gea-iql", description=__doc__.split("\n\n")[0],
                                     formatter_class=DefaultsHelpFormatter)
    for f in fields(IQLConfig):
        flag = "--" + f.name.replace("_", "-")
        required = f.name in ("init", "data", "out")
        default = None if required else (f.default_factory() if callable(f.default_factory) else f.default)
        if f.type.startswith("list"):
            parser.add_argument(flag, nargs="+", default=default, required=required)
        else:
            kind = {"int": int, "float": float}.get(f.type, str)
            parser.add_argument(flag, type=kind, default=default, required=required)
    args = vars(parser.parse_args(argv))
    return IQLConfig(**{f.name: args[f.name] for f in fields(IQLConfig)})


def main(argv: list[str] | None = None) -> int:
    train(parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
