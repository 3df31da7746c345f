"""gea-rl rollout speed: env steps/s of the actor with and without the prompt-prefix KV cache, side by side.

``--batch`` envs (default 8 BabyAI) are stepped in-process, the actor samples one constrained
action per env per step (LoRA attached, as in ``gea-rl``). The two modes alternate in rounds of
``--steps`` steps on the same envs and model, so load from other jobs hits both alike; each mode
reports the median of its rounds. The model is a random ``--backbone`` (speed does not depend on
the weights) or ``--checkpoint``. ``--env-workers N`` times a third mode: the prefix-cached actor
with its envs in N worker processes (``gea-rl --env-workers``; its own copy of the envs).
``--breakdown`` also prints where a step's time goes in each mode (wall-clock timers around the
env step, frame preprocessing, vision tower, LLaVA forwards, prompt prefix and decoding).

The prefix-cached mode is gea-rl's actor as gea-rl builds it (``record_logits=False``): prompt KV
cache, each frame through the vision tower once, LoRA folded into the weights while acting, and
the action trie decoded from the window's one forward. The re-encoding mode is the reference
(the policy before the prefix cache): prompt and window re-encoded with every frame, one forward
per action token.

Usage:
    python benchmarks/gea_rollout_speed.py                        # tiny backbone, batch 8, 1 thread
    python benchmarks/gea_rollout_speed.py --backbone small --rounds 5
    python benchmarks/gea_rollout_speed.py --env gea/LangR-train-v0 --env-workers 2
    python benchmarks/gea_rollout_speed.py --rounds 5 --breakdown
"""

from __future__ import annotations

import argparse
import collections
import functools
import statistics
import sys
import time
from typing import Any

import torch

from gea_agent.mllm import GEAModel
from gea_agent.mllm.prompt import prompt_text
from gea_agent.mllm.text import train_bpe_tokenizer
from gea_agent.rl.actor import GEAActorCritic
from gea_agent.rl.envs import EnvPool, ProcessEnvPool


class StepTimer:
    """Wall-clock seconds spent in wrapped callables (instance attributes), summed per label until :meth:`reset`."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = collections.defaultdict(float)

    def wrap(self, owner: Any, name: str, label: str) -> None:
        inner = getattr(owner, name)

        @functools.wraps(inner)
        def timed(*args: Any, **kwargs: Any) -> Any:
            started = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds[label] += time.perf_counter() - started

        setattr(owner, name, timed)

    def reset(self) -> None:
        self.seconds.clear()


BREAKDOWN = ("env step + reset", "frame preprocessing (model.pixels: resize, normalise)",
             "vision tower", "LLaVA forwards (incl. the vision tower when given pixels)", "prompt prefix (per episode)",
             "decoding (reference: incl. its per-token forwards)", "actor.act")


def add_timers(timer: StepTimer, actor: GEAActorCritic, pool: EnvPool) -> None:
    core = actor.model.backbone.model
    timer.wrap(pool, "step", BREAKDOWN[0])
    timer.wrap(pool, "reset", BREAKDOWN[0])
    timer.wrap(actor.model, "pixels", BREAKDOWN[1])
    timer.wrap(core.vision_tower, "forward", BREAKDOWN[2])
    timer.wrap(core, "forward", BREAKDOWN[3])
    timer.wrap(actor, "_prefix", BREAKDOWN[4])
    for name in ("_decode_tree", "_decode_fast", "_decode_reference"):
        if hasattr(actor, name):  # (the actor of before this benchmark's 2x had its decoding inside act)
            timer.wrap(actor, name, BREAKDOWN[5])
    timer.wrap(actor, "act", BREAKDOWN[6])


class Rollout:
    """One mode's envs (a pool) and their slots in the shared actor."""

    def __init__(self, actor: GEAActorCritic, pool: EnvPool | ProcessEnvPool, first_slot: int):
        self.actor, self.pool = actor, pool
        self.slots = list(range(first_slot, first_slot + len(pool)))
        self.specs = pool.specs()
        first = pool.reset({index: index for index in range(len(pool))})
        self.observations = [first[index] for index in range(len(pool))]
        self.episodes = len(pool)
        for index, slot in enumerate(self.slots):
            actor.start(slot, self.specs[index], self.observations[index]["instruction"], task=0, seed=index)

    def run(self, steps: int, prefix_cache: bool) -> float:
        started = time.perf_counter()
        for _ in range(steps):
            step = self.actor.act(self.slots, [o["rgb"] for o in self.observations], prefix_cache=prefix_cache)
            ended = {}
            for index, (obs, _, terminated, truncated, _) in enumerate(self.pool.step(step.actions)):
                self.observations[index] = obs
                if terminated or truncated:
                    ended[index] = self.episodes
                    self.episodes += 1
            for index, obs in self.pool.reset(ended).items():
                self.observations[index] = obs
                self.actor.start(self.slots[index], self.specs[index], obs["instruction"], task=0, seed=ended[index])
        return steps * len(self.slots) / (time.perf_counter() - started)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--backbone", default="tiny")
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--env", default="gea/BabyAI-GoToLocalS8N7-v0")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--steps", type=int, default=16, help="env steps per env per round")
    parser.add_argument("--rounds", type=int, default=3, help="rounds per mode (alternating)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--render-size", type=int, default=None, help="default: the env's")
    parser.add_argument("--env-workers", type=int, default=0, help="also time the envs in N worker processes")
    parser.add_argument("--breakdown", action="store_true", help="time the parts of a step in each in-process mode")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    local = EnvPool([args.env] * args.batch, render_size=args.render_size)
    spec = local.specs()[0]
    if args.checkpoint:
        model = GEAModel.load(args.checkpoint)
    else:
        corpus = [prompt_text(spec, "go to the red ball"), *spec.text_actions]
        model = GEAModel.build(GEAModel.build_config(args.backbone), train_bpe_tokenizer(corpus, 400),
                               check_texts=corpus)
    actor = GEAActorCritic(model, num_tasks=1, lora_r=8, lora_alpha=16, lora_dropout=0.0, value_hidden=64,
                           record_logits=False).eval()  # as gea-rl builds it
    # Both in-process modes share the envs (as before); the worker mode has its own copies.
    in_process = Rollout(actor, local, 0)
    modes = {"prefix cache": (in_process, True), "re-encoding": (in_process, False)}
    if args.env_workers:
        workers = ProcessEnvPool([args.env] * args.batch, render_size=args.render_size, workers=args.env_workers)
        modes[f"{args.env_workers} env workers"] = (Rollout(actor, workers, args.batch), True)
    for rollout, cached in modes.values():
        rollout.run(1, cached)  # warm-up (allocations, first prompt caches)
    timer = StepTimer()
    if args.breakdown:
        add_timers(timer, actor, local)
    rates: dict[str, list[float]] = {name: [] for name in modes}
    parts: dict[str, list[dict[str, float]]] = {name: [] for name in modes}
    for _ in range(args.rounds):
        for name, (rollout, cached) in modes.items():
            timer.reset()
            rates[name].append(rollout.run(args.steps, cached))
            parts[name].append({**timer.seconds, "total": args.steps * args.batch / rates[name][-1]})
    median = {name: statistics.median(r) for name, r in rates.items()}
    prompt = len(actor.slots[0].prompt_ids)
    window = model.config.context * model.config.backbone.tokens_per_frame
    print(f"{args.env} x {args.batch} envs, {model.config.backbone.name} backbone "
          f"({sum(p.numel() for p in model.parameters()) / 1e6:.2f}M parameters), {args.threads} thread(s); "
          f"prompt {prompt} tokens, window up to {window} frame tokens + actions")
    for name, rate in median.items():
        print(f"{name + ':':18s} {rate:7.1f} env steps/s  (rounds: {', '.join(f'{r:.1f}' for r in rates[name])})")
    print(f"speed-up of the prefix cache: {median['prefix cache'] / median['re-encoding']:.2f}x")
    if args.breakdown:
        print(f"ms per step of {args.batch} envs (median over rounds; nested: the vision tower is inside the LLaVA "
              "forward in re-encoding, the forwards inside actor.act):")
        names = ["prefix cache", "re-encoding"]
        print(f"  {'':58s}" + "".join(f"{n:>14s}" for n in names))
        for label in (*BREAKDOWN, "total"):
            cells = [1000 * statistics.median(r.get(label, 0.0) for r in parts[n]) / args.steps for n in names]
            print(f"  {label:58s}" + "".join(f"{c:14.2f}" for c in cells))
    if args.env_workers:
        worker_rate = median[f"{args.env_workers} env workers"]
        print(f"env workers vs in process (both prefix-cached): {worker_rate / median['prefix cache']:.2f}x")
        modes[f"{args.env_workers} env workers"][0].pool.close()
    local.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
