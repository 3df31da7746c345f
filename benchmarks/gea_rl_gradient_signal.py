"""Is gea-rl's policy gradient signal or noise at a given batch? Cosines between independent rollouts' gradients.

gea-rl's PPO moves the policy by the gradient of one rollout (``envs x rollout`` samples). If two
independent rollouts of the same policy give gradients pointing different ways, an update is mostly
noise and many updates are needed before the greedy policy changes. This script measures that
directly: it builds gea-rl's actor from ``--init`` (LoRA as ``gea-rl``'s, dropout off), runs
``--rollouts`` independent rollouts of the same frozen policy, and for each computes the REINFORCE
gradient on the LoRA parameters, ``-mean(A * log pi(a|s))`` with ``A`` the discounted return
normalised over the rollout (no critic: the signal the critic's baseline would only reduce).

It prints each rollout's episodes, success and gradient norm, the cosine of its update direction
(``-g``) with the gradient of the policy's mean normalised entropy on the same states (> 0: the
update flattens the policy, < 0: sharpens it), the pairwise cosines, their mean
off the diagonal (1: every rollout agrees, 0: noise) and ``|mean g| / mean |g|`` (1: agreement,
1/sqrt(k) for k rollouts of pure noise).

LoRA's B matrices start at zero, which leaves its A matrices without a gradient; they are
perturbed by ``--b-noise`` (the same for every rollout) so that both have one.

With ``--sft-data`` it also prints, per rollout, the norm of the joint loss's SFT term as gea-rl adds it to
one minibatch (``--sft-coef`` x the gradient of the SFT loss of ``--sft-spans`` spans, a fresh draw each
rollout) and its cosine with the rollout's policy gradient, scaled to gea-rl's minibatch (the policy
gradient of a minibatch of ``--minibatch`` samples is noisier: its norm is about ``|g| sqrt(n / minibatch)``
when noise dominates, which the printed ``|g| at minibatch`` assumes).

Usage:
    python benchmarks/gea_rl_gradient_signal.py                       # gea:babyai, 4 BabyAI levels x 4 envs
    python benchmarks/gea_rl_gradient_signal.py --tasks PickupDist --envs-per-task 16
    python benchmarks/gea_rl_gradient_signal.py --init generalist --rollouts 2 \
        --sft-data runs/data/babyai-train-128-5k runs/data/metaworld-train-128-5
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from gea_agent.rl.ppo import gae
from gea_agent.rl.train import RLConfig, load_actor, make_envs, start_episodes

LEVELS = ["GoToLocalS8N7", "GoToRedBlueBall", "PickupDist", "PickupLoc"]


def rollout_gradient(actor, pool, specs, tasks, seeds, observations, steps: int, gamma: float,
                     lora: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, int, float]:
    """One rollout of ``steps`` steps in every env.

    Returns (REINFORCE gradient, gradient of the mean normalised entropy, episodes, success).
    """
    num_envs = len(pool)
    actor.eval()
    samples, finished = [], []
    rewards, ends = torch.zeros(steps, num_envs), torch.zeros(steps, num_envs)
    for t in range(steps):
        step = actor.act(list(range(num_envs)), [o["rgb"] for o in observations])
        samples += step.samples
        ended = []
        for slot, (obs, reward, terminated, truncated, info) in enumerate(pool.step(step.actions)):
            rewards[t, slot], observations[slot] = reward, obs
            if terminated or truncated:
                ends[t, slot] = 1.0
                ended.append(slot)
                finished.append(float(info.get("success", False)))
        for slot, obs in start_episodes(pool, actor, specs, tasks, seeds, ended).items():
            observations[slot] = obs
    # lambda 1 and V = 0: the advantage is the discounted return (unfinished episodes bootstrap 0)
    advantages, _ = gae(rewards, torch.zeros(steps, num_envs), ends, torch.zeros(num_envs), gamma, 1.0)
    advantages = advantages.flatten()
    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    actor.train()
    gradients = []
    for objective in ("reinforce", "entropy"):
        for p in lora:
            p.grad = None
        for chunk in torch.arange(len(samples)).chunk(8):
            log_probs, entropies, _ = actor.evaluate([samples[i] for i in chunk.tolist()])
            if objective == "reinforce":
                (-(advantages[chunk] * log_probs).sum() / len(samples)).backward()
            else:  # the direction that raises the policy's entropy on these states (flattens it)
                (entropies.sum() / len(samples)).backward()
        gradients.append(torch.cat([p.grad.flatten() for p in lora]))
    return gradients[0], gradients[1], len(finished), float(np.mean(finished)) if finished else float("nan")


def sft_gradient(actor, sampler, start: int, spans: int, lora: list[torch.Tensor]) -> torch.Tensor:
    """The gradient of the SFT loss of ``spans`` spans from ``start`` on the LoRA parameters."""
    from gea_agent.mllm.sft import make_batch

    for p in lora:
        p.grad = None
    batch = make_batch(actor.model, [sampler.sample(start + k) for k in range(spans)])[0]
    actor.model(batch).backward()
    return torch.cat([p.grad.flatten() for p in lora])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--init", default="babyai", help="GEA checkpoint (directory or shipped name)")
    parser.add_argument("--tasks", nargs="+", default=LEVELS, help="BabyAI levels")
    parser.add_argument("--envs-per-task", type=int, default=4)
    parser.add_argument("--rollout", type=int, default=128, help="steps per env per rollout (gea-rl's --rollout)")
    parser.add_argument("--rollouts", type=int, default=4)
    parser.add_argument("--gamma", type=float, default=0.999)
    parser.add_argument("--lora-r", type=int, default=16)
    parser.add_argument("--lora-alpha", type=int, default=32)
    parser.add_argument("--b-noise", type=float, default=1e-3, help="std of the perturbation of LoRA's B")
    parser.add_argument("--render-size", type=int, default=128)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--sft-data", nargs="+", default=[], help="stage-1 datasets (gea-rl's --sft-data)")
    parser.add_argument("--sft-spans", type=int, default=2, help="gea-rl's --sft-batch-size")
    parser.add_argument("--sft-coef", type=float, default=0.1, help="gea-rl's --sft-coef")
    parser.add_argument("--minibatch", type=int, default=1365, help="gea-rl's samples a minibatch (8,192 / 6)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    config = RLConfig(init=args.init, out="unused", env_ids=[f"gea/BabyAI-{t}-v0" for t in args.tasks],
                      envs_per_task=args.envs_per_task, render_size=args.render_size, lora_r=args.lora_r,
                      lora_alpha=args.lora_alpha, lora_dropout=0.0, value_hidden=64)
    actor = load_actor(config)
    generator = torch.Generator().manual_seed(0)
    for name, p in actor.model.named_parameters():
        if p.requires_grad and "lora_B" in name:
            with torch.no_grad():
                p.add_(torch.randn(p.shape, generator=generator) * args.b_noise)
    lora = [p for p in actor.model.parameters() if p.requires_grad]
    pool, tasks = make_envs(config)
    specs = pool.specs()
    seeds = np.random.default_rng(args.seed)
    first = start_episodes(pool, actor, specs, tasks, seeds, list(range(len(pool))))
    observations = [first[slot] for slot in range(len(pool))]

    print(f"{args.init} on {', '.join(args.tasks)}: {len(pool)} envs x {args.rollout} steps = "
          f"{len(pool) * args.rollout} samples a rollout, LoRA r {args.lora_r} ({sum(p.numel() for p in lora):,} "
          "parameters)")
    sampler = None
    if args.sft_data:
        from gea_agent.data.sampler import SpanSampler
        from gea_agent.mllm.sft import open_sources

        sampler = SpanSampler(open_sources(args.sft_data), context=actor.model.config.context, seed=args.seed,
                              mode="every_target")
    gradients = []
    for k in range(args.rollouts):
        started = time.perf_counter()
        gradient, flatten, episodes, success = rollout_gradient(actor, pool, specs, tasks, seeds, observations,
                                                                args.rollout, args.gamma, lora)
        gradients.append(gradient)
        # > 0: this rollout's policy gradient flattens the policy (more entropy), < 0: sharpens it
        along = float(torch.nn.functional.cosine_similarity(gradient, -flatten, dim=0))
        print(f"rollout {k}: {episodes} episodes, success {success:.2f}, |g| {gradient.norm():.4g}, "
              f"cosine of the update direction with the entropy gradient {along:+.3f}, "
              f"{time.perf_counter() - started:.0f} s", flush=True)
        if sampler is not None:
            actor.train()
            sft = args.sft_coef * sft_gradient(actor, sampler, 1000 * k, args.sft_spans, lora)
            at_minibatch = float(gradient.norm()) * np.sqrt(len(pool) * args.rollout / args.minibatch)
            ratio = float(sft.norm()) / at_minibatch
            cosine = float(torch.nn.functional.cosine_similarity(gradient, sft, dim=0))
            print(f"  SFT term ({args.sft_coef:g} x {args.sft_spans} spans): |g_sft| {sft.norm():.4g}; "
                  f"|g| at minibatch {args.minibatch} ~{at_minibatch:.4g}; ratio {ratio:.2f}; "
                  f"cosine with the policy gradient {cosine:+.3f}", flush=True)
    stacked = torch.stack(gradients)
    unit = stacked / stacked.norm(dim=1, keepdim=True)
    cosines = unit @ unit.T
    off = cosines[~torch.eye(len(stacked), dtype=torch.bool)]
    print("pairwise cosines:")
    for row in cosines.tolist():
        print("  " + " ".join(f"{c:+.3f}" for c in row))
    print(f"mean cosine off the diagonal {off.mean():+.3f}; |mean g| / mean |g| "
          f"{stacked.mean(0).norm() / stacked.norm(dim=1).mean():.3f} (pure noise: {1 / np.sqrt(len(stacked)):.3f})")


if __name__ == "__main__":
    main()
