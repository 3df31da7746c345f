"""Do a gea-rl run's advantages credit the BabyAI actions that make progress? One rollout, measured.

Loads a ``gea-rl`` run (its ``run.json`` settings and ``train_state``: LoRA, critic, PopArt), plays one
rollout of ``--envs-per-task`` envs a level x ``--rollout`` steps with its policy, and classifies
every action by what it did to the level's shortest-path length to the subgoal (the first value of
BabyAI's privileged state, ``gea_envs.privileged_state``): *progress* (it fell, or the episode was
won), *none* (unchanged), *regress* (it rose). The advantages are computed as gea-rl computes them
(its gamma and GAE lambda, with the run's critic), then normalised over the rollout, and also at
lambda 0.95 and 1.0 with the same critic. If the advantages carry the credit PPO needs, progress
actions have clearly positive mean advantage and the others negative.

    python benchmarks/gea_rl_credit.py --run runs/rl/s18-priv-lam07
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from gea_agent.rl.ppo import gae
from gea_agent.rl.train import (
    STATE_DIR,
    STATE_FILE,
    RLConfig,
    critic_states,
    load_actor,
    make_envs,
    privileged_width,
    start_episodes,
)

KINDS = ("progress", "none", "regress")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True, type=Path, help="a gea-rl --out directory with a train_state")
    parser.add_argument("--envs-per-task", type=int, default=4)
    parser.add_argument("--rollout", type=int, default=128)
    parser.add_argument("--seed", type=int, default=123, help="episode seeds (not the run's)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    settings = json.loads((args.run / "run.json").read_text())["config"]
    settings.update(envs_per_task=args.envs_per_task, env_workers=0, out=str(args.run))
    config = RLConfig(**settings)
    if not all("BabyAI" in env_id for env_id in config.env_ids):
        raise SystemExit("the progress classes need BabyAI's privileged state: every env id must be a BabyAI level")
    measured = config.critic_state
    width = privileged_width(RLConfig(**{**settings, "critic_state": "privileged"}))  # for the classes
    actor = load_actor(config, width if measured == "privileged" else 0)
    state = torch.load(args.run / STATE_DIR / STATE_FILE, weights_only=False)
    actor.load_state_dict(state["actor"], strict=False)
    actor.eval()
    pool, tasks = make_envs(config)
    specs = pool.specs()
    seeds = np.random.default_rng(args.seed)
    first = start_episodes(pool, actor, specs, tasks, seeds, list(range(len(pool))))
    observations = [first[slot] for slot in range(len(pool))]
    num_envs, steps = len(pool), args.rollout
    ep_length = np.zeros(num_envs, dtype=np.int64)
    rewards, ends = torch.zeros(steps, num_envs), torch.zeros(steps, num_envs)
    values = torch.zeros(steps, num_envs)
    kind = np.full((steps, num_envs), -1)  # index into KINDS; -1: ended without success (no class)
    taken = np.empty((steps, num_envs), dtype=object)
    for t in range(steps):
        before = pool.privileged_states()
        inputs = critic_states(config, ep_length, before if measured == "privileged" else None, width)
        out = actor.act(list(range(num_envs)), [o["rgb"] for o in observations], inputs)
        values[t] = out.values
        results = pool.step(out.actions)
        taken[t] = out.actions
        after = pool.privileged_states()
        ended = []
        for slot, (obs, reward, terminated, truncated, info) in enumerate(results):
            rewards[t, slot], observations[slot] = reward, obs
            ep_length[slot] += 1
            if terminated or truncated:
                ends[t, slot] = 1.0
                ended.append(slot)
                ep_length[slot] = 0
                if info.get("success"):
                    kind[t, slot] = 0
            else:
                change = after[slot][0] - before[slot][0]
                kind[t, slot] = 0 if change < 0 else 1 if change == 0 else 2
        for slot, obs in start_episodes(pool, actor, specs, tasks, seeds, ended).items():
            observations[slot] = obs
    final = critic_states(config, ep_length, pool.privileged_states() if measured == "privileged" else None, width)
    last_values = actor.value(list(range(num_envs)), [o["rgb"] for o in observations], final)
    pool.close()

    names = [env_id.removeprefix("gea/BabyAI-").removesuffix("-v0") for env_id in config.env_ids]
    for task, name in enumerate(names):
        mine = taken[:, [slot for slot in range(num_envs) if tasks[slot] == task]].flatten()
        shares = {a: float(np.mean(mine == a)) for a in sorted(set(mine))}
        print(f"{name}: actions taken " + ", ".join(f"{a} {v:.2f}" for a, v in shares.items()))
    flat_kind = kind.flatten()
    counts = {k: int((flat_kind == i).sum()) for i, k in enumerate(KINDS)}
    print(f"{args.run} (critic: {measured}, gamma {config.gamma}, lambda {config.gae_lambda}): "
          f"{num_envs} envs x {steps} steps; actions " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    for lam in dict.fromkeys([config.gae_lambda, 0.0, 0.3, 0.95, 1.0]):
        advantages, _ = gae(rewards, values, ends, last_values, config.gamma, lam)
        flat = advantages.flatten()
        flat = ((flat - flat.mean()) / (flat.std() + 1e-8)).numpy()
        means = {k: float(flat[flat_kind == i].mean()) for i, k in enumerate(KINDS) if counts[k]}
        gap = means.get("progress", np.nan) - np.mean([means[k] for k in ("none", "regress") if k in means])
        print(f"  lambda {lam}: mean normalised advantage " + ", ".join(f"{k} {v:+.3f}" for k, v in means.items())
              + f"; progress minus the rest {gap:+.3f}")
        if lam == config.gae_lambda:
            flat_taken = taken.flatten()
            for action in sorted(set(flat_taken)):
                for i, k in enumerate(KINDS):
                    mask = (flat_taken == action) & (flat_kind == i)
                    if mask.sum() >= 10:
                        print(f"    {action!r:16} {k:8} n={int(mask.sum()):4d} mean advantage {flat[mask].mean():+.3f}")


if __name__ == "__main__":
    main()
