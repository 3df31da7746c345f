"""gea-rl update speed: samples/s of the PPO update's scoring forward + backward, each distinct prompt
encoded once (gea-rl's default) against every sample re-encoded whole, side by side.

The samples are a real rollout: ``--checkpoint`` (default ``generalist``) acting on ``--env-ids``
(default: the four BabyAI levels of docs/rl.md) through gea-rl's actor, ``--envs-per-task`` envs
each for ``--steps`` steps. Each round scores one minibatch of ``--minibatch`` of them (gea-rl's is
rollout x envs / 6: 1,365 at 16 envs x 4 levels) with gradients and backpropagates a loss of the
log-probs, entropies and critic features into LoRA, in both modes on the same minibatch; the modes
alternate, so load from other jobs hits both alike, and each reports the median of ``--rounds``.
The largest difference between the two modes' log-probs is printed beside (they compute the same
numbers: tests/test_rl.py).

Usage:
    python benchmarks/gea_rl_update_speed.py
    python benchmarks/gea_rl_update_speed.py --minibatch 512 --rounds 5
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from gea_agent.rl.actor import GEAActorCritic, Sample
from gea_agent.rl.train import RLConfig, load_actor, make_envs, start_episodes

LEVELS = ["GoToLocalS8N7", "GoToRedBlueBall", "PickupDist", "PickupLoc"]


def collect(actor: GEAActorCritic, config: RLConfig, steps: int) -> list[Sample]:
    """A rollout as gea-rl samples it (episodes restart as they end)."""
    pool, tasks = make_envs(config)
    specs, seeds = pool.specs(), np.random.default_rng(config.seed)
    slots = list(range(len(pool)))
    first = start_episodes(pool, actor, specs, tasks, seeds, slots)
    observations = [first[slot] for slot in slots]
    samples: list[Sample] = []
    for _ in range(steps):
        step = actor.act(slots, [o["rgb"] for o in observations])
        samples += step.samples
        ended = []
        for slot, (obs, _reward, terminated, truncated, _info) in enumerate(pool.step(step.actions)):
            observations[slot] = obs
            if terminated or truncated:
                ended.append(slot)
        for slot, obs in start_episodes(pool, actor, specs, tasks, seeds, ended).items():
            observations[slot] = obs
    pool.close()
    return samples


def timed_update(actor: GEAActorCritic, samples: list[Sample], share_prompts: bool) -> tuple[float, torch.Tensor]:
    actor.zero_grad()
    started = time.perf_counter()
    scores = actor.score(samples, share_prompts=share_prompts)
    (scores.log_probs.sum() + scores.entropies.sum() + scores.obs_hidden.pow(2).mean()).backward()
    return time.perf_counter() - started, scores.log_probs.detach()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--checkpoint", default="generalist")
    parser.add_argument("--env-ids", nargs="+", default=[f"gea/BabyAI-{level}-v0" for level in LEVELS])
    parser.add_argument("--envs-per-task", type=int, default=16)
    parser.add_argument("--steps", type=int, default=32, help="rollout steps per env (samples = steps x envs)")
    parser.add_argument("--render-size", type=int, default=128)
    parser.add_argument("--minibatch", type=int, default=1365)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    config = RLConfig(init=args.checkpoint, out="unused", env_ids=args.env_ids, envs_per_task=args.envs_per_task,
                      render_size=args.render_size, lora_r=16, lora_alpha=32, lora_dropout=0.0, value_hidden=256)
    actor = load_actor(config)
    with torch.no_grad():  # LoRA's B starts at 0; give it weights so that the adapters compute something
        for name, parameter in actor.model.named_parameters():
            if "lora_B" in name:
                parameter.normal_(std=0.02)
    samples = collect(actor, config, args.steps)
    rng = np.random.default_rng(0)
    actor.train()
    times: dict[bool, list[float]] = {False: [], True: []}
    largest = 0.0
    for _ in range(args.rounds):
        minibatch = [samples[i] for i in rng.choice(len(samples), size=min(args.minibatch, len(samples)),
                                                   replace=False)]
        (plain_s, plain), (shared_s, shared) = (timed_update(actor, minibatch, share) for share in (False, True))
        times[False].append(plain_s)
        times[True].append(shared_s)
        largest = max(largest, float((plain - shared).abs().max()))
    prompts = len({tuple(s.context_ids[:s.prompt_length]) for s in minibatch})
    tokens = statistics.mean(len(s.context_ids) + len(s.action_ids) for s in minibatch)
    prompt_tokens = statistics.mean(s.prompt_length for s in minibatch)
    print(f"{args.checkpoint} on {len(args.env_ids)} tasks: {len(samples)} samples, minibatch {len(minibatch)} "
          f"({prompts} distinct prompts in the last), {tokens:.0f} tokens a sample of which {prompt_tokens:.0f} "
          f"prompt, {args.threads} thread(s), median of {args.rounds} rounds")
    for share, label in ((False, "every sample re-encoded"), (True, "each prompt encoded once")):
        median = statistics.median(times[share])
        print(f"  {label:<26} {len(minibatch) / median:8.1f} samples/s  ({median:.2f} s a minibatch)")
    print(f"  speed-up {statistics.median(times[False]) / statistics.median(times[True]):.2f}x; "
          f"largest log-prob difference {largest:.1e}")


if __name__ == "__main__":
    main()
