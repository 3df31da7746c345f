"""What did PPO change in the policy, state by state? Two checkpoints on the same BabyAI states, measured.

``gea-rl`` runs on BabyAI move the policy (approx-KL ~0.01 an update, the entropy falls) and leave its
success where it was (docs/rl.md). This asks where the moved probability went. The ``--base``
checkpoint plays ``--episodes`` train episodes of each level, sampled at T=1; at every state both
checkpoints score every valid text action, and each action is classed by what it would do to the
level's shortest-path length to the subgoal (BabyAI's privileged state; the env is copied and stepped
once per action): *progress* (shorter, or the episode won), *none*, *regress*. Printed per level:

- P(progress action) under each checkpoint, and the share of states where the argmax is a progress action;
- the mean KL(base || other) over the states;
- the change of each action's probability averaged over the states, and the share of the
  per-state change that this state-independent part explains (1: PPO shifted the same mass
  everywhere, a change of the action prior; 0: every state's change is its own).

    python benchmarks/gea_rl_policy_shift.py --base gea_agent/checkpoints/gea-generalist \
        --other runs/rl/s25-one-level-ep4/model --levels GoToLocalS8N7

``--fit-progress N`` asks instead how far plain supervision gets: a fresh LoRA as gea-rl builds it is
trained for N steps of cross-entropy on one progress action a state (of the base's ``--episodes``
episodes), and P(progress) is printed on those states and on the states of ``--episodes // 2`` others.
That bounds what PPO's credit can buy from the frozen visual tokens: the classes come from a
breadth-first search on the full grid, which BabyAI's top-down frame shows whole.

    python benchmarks/gea_rl_policy_shift.py --base gea_agent/checkpoints/gea-generalist --fit-progress 120 \
        --episodes 20
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np
import torch

import gea_envs
from gea_agent.rl.actor import Sample, all_text_actions_log_probs
from gea_agent.rl.envs import make_env
from gea_agent.rl.train import RLConfig, load_actor

KINDS = ("progress", "none", "regress")


def actor_of(checkpoint: str, env_id: str, lora_r: int = 1, lora_alpha: int = 1, lora_target: str = "llm"):
    config = RLConfig(init=checkpoint, out="", env_ids=[env_id], envs_per_task=1, lora_r=lora_r, lora_alpha=lora_alpha,
                      lora_dropout=0.0, lora_target=lora_target, value_hidden=8, value_layers=2)
    actor = load_actor(config)  # LoRA's B starts at 0: the policy is the checkpoint's
    actor.eval()
    return actor


def classify(env, action, before: float) -> int:
    """``action``'s class in ``env``'s state (0 progress, 1 none, 2 regress), stepped on a copy."""
    trial = copy.deepcopy(env)
    try:
        _, _, terminated, truncated, info = trial.step(action)
        if info.get("success"):
            return 0
        if terminated or truncated:
            return 1
        change = float(gea_envs.privileged_state(trial)[0]) - before
        return 0 if change < 0 else 1 if change == 0 else 2
    finally:
        trial.close()


def base_states(actor, env, spec, episodes: int, rng: np.random.Generator) -> list[tuple[Sample, np.ndarray]]:
    """The states of ``episodes`` episodes ``actor`` plays at T=1, each with its actions' progress classes."""
    states = []
    for _ in range(episodes):
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        actor.start(0, spec, obs["instruction"], 0, int(rng.integers(2**31)))
        while True:
            before = float(gea_envs.privileged_state(env)[0])
            step = actor.act([0], [obs["rgb"]])
            sample = step.samples[0]
            actions = [actor.to_action(actor.slots[0], ids) for ids in sample.constraint.sequences.values()]
            states.append((sample, np.array([classify(env, action, before) for action in actions])))
            obs, _, terminated, truncated, _ = env.step(step.actions[0])
            if terminated or truncated:
                break
    return states


def p_progress(actor, states: list[tuple[Sample, np.ndarray]]) -> float:
    with torch.no_grad():
        return float(np.mean([(all_text_actions_log_probs(actor, s).exp().numpy() * (k == 0)).sum()
                              for s, k in states]))


def level_report(level: str, base_path: str, other_path: str, episodes: int, seed: int) -> None:
    env_id = f"gea/BabyAI-{level}-v0"
    actors = [actor_of(base_path, env_id), actor_of(other_path, env_id)]
    env = make_env(env_id, "train", 128)
    states = base_states(actors[0], env, gea_envs.spec_of(env), episodes, np.random.default_rng(seed))
    env.close()
    names = list(states[0][0].constraint.sequences)
    with torch.no_grad():  # the checkpoints share the base's tokenizer (gea-rl keeps it), so one context fits both
        probs = [[all_text_actions_log_probs(a, s).exp().numpy() for s, _ in states] for a in actors]
    kind = np.stack([k for _, k in states])
    base, other = np.stack(probs[0]), np.stack(probs[1])
    progress = kind == 0
    kl = (base * (np.log(base + 1e-12) - np.log(other + 1e-12))).sum(1)
    delta = other - base
    prior = delta.mean(0)
    explained = float((prior ** 2).sum() * len(delta) / max((delta ** 2).sum(), 1e-12))
    print(f"{level}: {episodes} episodes of the base at T=1, {len(base)} states; "
          f"progress actions a state {progress.sum(1).mean():.2f} of {kind.shape[1]}")
    for label, p in (("base", base), ("other", other)):
        argmax_progress = progress[np.arange(len(p)), p.argmax(1)].mean()
        print(f"  {label:5} P(progress) {float((p * progress).sum(1).mean()):.3f}; argmax is progress "
              f"{float(argmax_progress):.3f}")
    print(f"  mean KL(base || other) {float(kl.mean()):.4f}; the state-independent part explains "
          f"{explained:.2f} of the per-state change")
    print("  mean change per action: " + ", ".join(f"{n} {d:+.3f}" for n, d in zip(names, prior, strict=True)))
    for i, k in enumerate(KINDS):
        mask = kind == i
        if mask.any():
            print(f"  {k:8} actions: mean P base {float(base[mask].mean()):.3f}, other {float(other[mask].mean()):.3f}")


def fit_progress(level: str, base_path: str, steps: int, episodes: int, seed: int, lora_target: str = "llm") -> None:
    """Supervised LoRA (gea-rl's r 16, alpha 32, AdamW lr 2e-3, clip 0.5) on one progress action a state."""
    env_id = f"gea/BabyAI-{level}-v0"
    actor = actor_of(base_path, env_id, lora_r=16, lora_alpha=32, lora_target=lora_target)
    env = make_env(env_id, "train", 128)
    spec = gea_envs.spec_of(env)
    rng = np.random.default_rng(seed)
    train_states = base_states(actor, env, spec, episodes, rng)
    other_states = base_states(actor, env, spec, max(1, episodes // 2), rng)
    env.close()
    print(f"{level}: {len(train_states)} training states, {len(other_states)} states of other episodes; "
          f"P(progress) before {p_progress(actor, train_states):.3f} / {p_progress(actor, other_states):.3f}")
    labelled = [(s, k) for s, k in train_states if (k == 0).any()]
    sequences = list(labelled[0][0].constraint.sequences.values())
    lora = [p for p in actor.model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(lora, lr=2e-3, weight_decay=0.01)
    draw = np.random.default_rng(seed + 1)
    actor.train()
    for step in range(1, steps + 1):
        batch = [labelled[i] for i in draw.choice(len(labelled), 64)]
        samples = [Sample(s.context_ids, s.pixels, sequences[int(draw.choice(np.flatnonzero(k == 0)))], s.constraint,
                          s.task, s.state, s.prompt_length) for s, k in batch]
        loss = -actor.evaluate(samples)[0].mean()
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(lora, 0.5)
        optimizer.step()
        if step % 30 == 0 or step == steps:
            print(f"  step {step}: loss {float(loss.detach()):.3f}; P(progress) on the training states "
                  f"{p_progress(actor, train_states):.3f}, on the other episodes' "
                  f"{p_progress(actor, other_states):.3f}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base", required=True, help="GEA checkpoint that plays the episodes")
    parser.add_argument("--other", type=Path, help="GEA checkpoint scored on the same states")
    parser.add_argument("--fit-progress", type=int, default=0, metavar="STEPS",
                        help="instead: supervised LoRA steps on the base's progress actions")
    parser.add_argument("--levels", default="GoToLocalS8N7", help="comma-separated BabyAI levels")
    parser.add_argument("--lora-target", default="llm",
                        help="--fit-progress's LoRA: 'llm' (gea-rl's default), 'vision' (vision side too), a regex")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if not args.fit_progress and args.other is None:
        parser.error("--other is required unless --fit-progress is given")
    for level in args.levels.split(","):
        if args.fit_progress:
            fit_progress(level, args.base, args.fit_progress, args.episodes, args.seed, args.lora_target)
            continue
        level_report(level, args.base, str(args.other), args.episodes, args.seed)


if __name__ == "__main__":
    main()
