"""gea-rl (GEA stage 2): PPO arithmetic by hand, PopArt, normalised entropy, constrained scoring, prefix cache,
frozen weights, exact resume and an end-to-end BabyAI run whose checkpoint plays a leaderboard episode."""

from __future__ import annotations

import csv
import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("peft", reason="needs the agent extra: pip install -e '.[agent]'")
pytest.importorskip("minigrid", reason="needs the babyai extra")

import gymnasium as gym  # noqa: E402

import gea_envs  # noqa: E402
from gea_agent.constrained import ContinuousConstraint, TokenTrie  # noqa: E402
from gea_agent.mllm import GEAModel, GEAPolicy  # noqa: E402
from gea_agent.mllm.prompt import prompt_text  # noqa: E402
from gea_agent.mllm.text import train_bpe_tokenizer  # noqa: E402
from gea_agent.rl.actor import GEAActorCritic, Sample  # noqa: E402
from gea_agent.rl.popart import PopArt  # noqa: E402
from gea_agent.rl.ppo import (  # noqa: E402
    constrained_token_stats,
    gae,
    log_num_actions,
    normalized_entropy,
    ppo_policy_loss,
)
from gea_agent.rl.train import RLConfig, critic_states, train  # noqa: E402

torch.set_num_threads(1)
LEVEL = "GoToRedBallNoDists"
PROCGEN_ACTIONS = ("left", "down left", "up left", "down", "up", "down right", "up right", "right", "fire",
                   "noop", "special 1", "special 2", "special 3", "special 4", "special 5")


# -- PPO arithmetic --------------------------------------------------------------------------------------------
def test_gae_matches_a_hand_computed_example():
    # gamma = lam = 0.5; the episode ends at step 1, so step 0 does not see step 2's reward.
    # t=2: delta = 2 + 0.5*3 - 0 = 3.5 = A2;  t=1 (end): delta = 0 - 1 = -1 = A1;
    # t=0: delta = 1 + 0.5*1 - 0.5 = 1, A0 = 1 + 0.25*(-1) = 0.75;  returns = A + V.
    rewards = torch.tensor([[1.0], [0.0], [2.0]])
    values = torch.tensor([[0.5], [1.0], [0.0]])
    ends = torch.tensor([[0.0], [1.0], [0.0]])
    advantages, returns = gae(rewards, values, ends, torch.tensor([3.0]), gamma=0.5, lam=0.5)
    assert advantages[:, 0].tolist() == pytest.approx([0.75, -1.0, 3.5])
    assert returns[:, 0].tolist() == pytest.approx([1.25, 0.0, 3.5])
    with pytest.raises(ValueError, match="shapes differ"):
        gae(rewards, values[:2], ends, torch.tensor([3.0]), 0.5, 0.5)


def test_ppo_loss_and_clipping_on_a_known_batch():
    # ratios 1.5, 0.5, 1.1 with advantages 1, 1, -1 and clip 0.2: per-sample losses
    # max(-1.5, -1.2) = -1.2 (clipped), max(-0.5, -0.8) = -0.5, max(1.1, 1.1) = 1.1; mean -0.2.
    new_logp = torch.log(torch.tensor([1.5, 0.5, 1.1])).requires_grad_()
    loss, stats = ppo_policy_loss(new_logp, torch.zeros(3), torch.tensor([1.0, 1.0, -1.0]), clip=0.2)
    assert float(loss.detach()) == pytest.approx(-0.2)
    assert stats.clip_fraction == pytest.approx(2 / 3)  # 1.5 and 0.5 lie outside [0.8, 1.2]
    kl = np.mean([0.5 - math.log(1.5), -0.5 - math.log(0.5), 0.1 - math.log(1.1)])  # (r - 1) - log r
    assert stats.approx_kl == pytest.approx(kl)
    loss.backward()
    # d/dlogp of -A r / 3 is -A r / 3 where the unclipped term is taken; the clipped sample has none.
    assert new_logp.grad.tolist() == pytest.approx([0.0, -0.5 / 3, 1.1 / 3])


def test_popart_keeps_unnormalised_outputs_across_a_statistics_update():
    torch.manual_seed(0)
    popart = PopArt(8, num_tasks=2, beta=0.25).double()
    features, tasks = torch.randn(6, 8, dtype=torch.float64), torch.tensor([0, 1, 0, 1, 0, 1])
    before = popart.unnormalize(popart(features, tasks), tasks)
    popart.update(torch.tensor([10.0, -1.0, 30.0, -3.0, 20.0, -2.0]), tasks)  # task 0 ~ 20, task 1 ~ -2
    assert popart.mean.tolist() == pytest.approx([20.0, -2.0])  # a task's first update takes its batch moments
    assert popart.std.tolist() == pytest.approx([math.sqrt(200 / 3), math.sqrt(2 / 3)])
    after = popart.unnormalize(popart(features, tasks), tasks)
    assert torch.allclose(before, after, atol=1e-10)
    popart.update(torch.tensor([40.0, 40.0]), torch.tensor([0, 0]))  # later updates: EMA with beta 0.25
    assert float(popart.mean[0]) == pytest.approx(0.75 * 20 + 0.25 * 40)
    assert float(popart.mean[1]) == pytest.approx(-2.0)  # a task without returns in the batch does not move
    assert torch.allclose(after, popart.unnormalize(popart(features, tasks), tasks), atol=1e-10)
    targets = torch.tensor([25.0, -2.0], dtype=torch.float64)
    assert torch.allclose(popart.unnormalize(popart.normalize(targets, tasks[:2]), tasks[:2]), targets)


def trie_leaves(trie: TokenTrie, prefix: tuple[int, ...]) -> int:
    return sum(1 for ids in trie.sequences.values() if ids[:len(prefix)] == prefix)


def expected_path_entropy_of_uniform(trie: TokenTrie) -> float:
    """E over actions uniform on the trie of the summed token entropies along the path, / log |A|.

    The uniform policy over actions puts on each trie edge the share of the actions below it."""
    total = 0.0
    for ids in trie.sequences.values():
        for k in range(len(ids)):
            below = trie_leaves(trie, ids[:k])
            for token in trie.allowed_next(list(ids[:k])):
                share = trie_leaves(trie, ids[:k] + (token,)) / below
                total -= share * math.log(share)
    return total / len(trie.sequences) / log_num_actions(trie)


@pytest.mark.parametrize("count", [2, 7, 15, 44])
def test_normalised_entropy_of_a_uniform_policy_is_one_whatever_the_number_of_actions(count, tokenizer):
    assert float(normalized_entropy(torch.full((count,), -math.log(count)))) == pytest.approx(1.0)
    assert float(normalized_entropy(torch.log(torch.tensor([0.97] + [0.03 / (count - 1)] * (count - 1))))) < 0.5
    # The trainer's estimator (token entropies summed along the path): its expectation under the
    # uniform policy is exactly 1 on real tries of BabyAI's 7 / Procgen's 15 actions (uneven depths).
    words = [f"action number {k}" if k % 3 else f"act {k}" for k in range(count)]
    trie = TokenTrie.from_strings(words, lambda s: tokenizer.encode(s, add_special_tokens=False), eos_id=0)
    assert expected_path_entropy_of_uniform(trie) == pytest.approx(1.0)
    # Continuous: M positions of V ids each; uniform logits give exactly M log V = log |A|.
    constraint = ContinuousConstraint([range(10, 10 + count), range(10, 10 + count)])
    allowed = torch.zeros(2, 64, dtype=torch.bool)
    allowed[:, 10:10 + count] = True
    _, entropy = constrained_token_stats(torch.zeros(2, 64), allowed, torch.tensor([10, 11]))
    assert float(entropy.sum()) / log_num_actions(constraint) == pytest.approx(1.0)


def test_babyai_and_procgen_tries_give_path_entropy_one_under_the_uniform_policy(tokenizer):
    babyai = gea_envs.spec_of(gym.make(f"gea/BabyAI-{LEVEL}-v0", render_size=32))
    for actions in (babyai.text_actions, PROCGEN_ACTIONS):
        trie = TokenTrie.from_strings(actions, lambda s: tokenizer.encode(s, add_special_tokens=False), eos_id=0)
        assert expected_path_entropy_of_uniform(trie) == pytest.approx(1.0)


# -- the model ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def babyai_spec():
    return gea_envs.spec_of(gym.make(f"gea/BabyAI-{LEVEL}-v0", render_size=32))


@pytest.fixture(scope="module")
def tokenizer(babyai_spec):
    corpus = [prompt_text(babyai_spec, "go to the red ball"), *babyai_spec.text_actions, *PROCGEN_ACTIONS]
    return train_bpe_tokenizer(corpus, vocab_size=300)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, babyai_spec, tokenizer):
    """A tiny GEA checkpoint built here (``test`` backbone, random weights: nothing here needs it to see)."""
    corpus = [prompt_text(babyai_spec, "go to the red ball"), *babyai_spec.text_actions]
    model = GEAModel.build(GEAModel.build_config("test"), tokenizer, check_texts=corpus, seed=1)
    return model.save(tmp_path_factory.mktemp("rl") / "init")


def make_actor(checkpoint: Path, **changes) -> GEAActorCritic:
    torch.manual_seed(0)
    settings = dict(num_tasks=1, lora_r=4, lora_alpha=8, lora_dropout=0.0, value_hidden=16)
    settings.update(changes)
    return GEAActorCritic(GEAModel.load(checkpoint), **settings).eval()


def frames(n: int, seed: int) -> list[np.ndarray]:
    return list(np.random.default_rng(seed).integers(0, 255, (n, 32, 32, 3), dtype=np.uint8))


def perturb_lora(actor: GEAActorCritic) -> None:
    """LoRA's B starts at zero (the adapter is a no-op); give it weights so that it matters in a check."""
    with torch.no_grad():
        for name, p in actor.model.named_parameters():
            if "lora_B" in name:
                p.normal_(std=0.05)


def test_constrained_log_probs_sum_to_one_over_every_valid_text_action(checkpoint, babyai_spec):
    actor = make_actor(checkpoint)
    perturb_lora(actor)
    actor.start(0, babyai_spec, "go to the red ball", task=0, seed=3)
    step = None
    for k in range(3):  # a filled window: prompt, two earlier frames + actions, the new frame
        step = actor.act([0], frames(1, k))
    sample = step.samples[0]
    trie = sample.constraint
    assert len(trie.sequences) == 7
    every = [Sample(sample.context_ids, sample.pixels, ids, trie, 0) for ids in trie.sequences.values()]
    with torch.no_grad():
        log_probs, entropy, _ = actor.evaluate(every)
    assert float(torch.logsumexp(log_probs, 0)) == pytest.approx(0.0, abs=1e-5)
    assert float(log_probs.exp().min()) > 0
    # The update scores the sampled action exactly as the rollout did (the PPO ratio starts at 1).
    sampled = list(trie.sequences.values()).index(sample.action_ids)
    assert float(log_probs[sampled]) == pytest.approx(float(step.log_probs[0]), abs=1e-4)
    assert float(entropy[sampled]) == pytest.approx(float(step.entropies[0]), abs=1e-4)
    with pytest.raises(ValueError, match="not allowed"):  # an id outside the trie cannot be scored
        actor.evaluate([Sample(sample.context_ids, sample.pixels, (actor.model.eos_id,), trie, 0)])


def test_open_text_actions_are_refused_by_gea_rl_with_the_reason(checkpoint):
    from gea_envs.ui_actions import UIActionGrammar

    ui = gea_envs.EmbodimentSpec("miniwob", "enter-text", "ui", "agent", "text", "ui", "a", 'tap X Y, type "TEXT"',
                                 "Chromium", "screen", text_actions=UIActionGrammar(grid=(5, 5)).closed_vocabulary())
    with pytest.raises(ValueError, match="cannot train on open-text actions"):
        make_actor(checkpoint).constraint(ui)


def test_the_update_scores_with_the_frozen_model_as_it_acted_batch_normalised_visual_tokens_included(
        babyai_spec, tokenizer):
    # gea-sft's visual_tokens="batch" normalises with the minibatch's statistics in train mode: the
    # update must not (the PPO ratio would compare two encoders) nor move the running statistics.
    corpus = [prompt_text(babyai_spec, "go to the red ball"), *babyai_spec.text_actions]
    model = GEAModel.build(GEAModel.build_config("test", visual_tokens="batch"), tokenizer, check_texts=corpus,
                           seed=1)
    torch.manual_seed(0)
    actor = GEAActorCritic(model, num_tasks=1, lora_r=4, lora_alpha=8, lora_dropout=0.0, value_hidden=16).eval()
    perturb_lora(actor)
    buffers = {k: v.clone() for k, v in actor.model.backbone.named_buffers() if "norm" in k}
    assert buffers  # the norm's running mean / var / count
    actor.start(0, babyai_spec, "go to the red ball", task=0, seed=3)
    actor.act([0], frames(1, 0))
    steps = [actor.act([0], frames(1, k)) for k in (1, 2)]
    actor.train()
    log_probs, _, _ = actor.evaluate([s.samples[0] for s in steps])
    log_probs.sum().backward()  # gradients on, as in the update
    assert torch.allclose(log_probs.detach(), torch.cat([s.log_probs for s in steps]), atol=1e-4)
    assert all(torch.equal(v, dict(actor.model.backbone.named_buffers())[k]) for k, v in buffers.items())
    assert actor.value_mlp.training and not actor.model.training  # what trains is in train mode


def test_lora_on_the_vision_side_scores_as_it_acted_gets_gradients_and_drops_stale_frames(checkpoint, babyai_spec):
    # --lora-target vision (not the paper's: it freezes vision): the update must reach the vision side's
    # adapters through the frames, score as the rollout acted, and never act on frame features of old weights.
    actor = make_actor(checkpoint, lora_target="vision")
    assert actor.vision_trains and not make_actor(checkpoint).vision_trains
    perturb_lora(actor)
    actor.start(0, babyai_spec, "go to the red ball", task=0, seed=3)
    steps = [actor.act([0], frames(1, k)) for k in range(3)]
    actor.train()
    log_probs, _, _ = actor.evaluate([s.samples[0] for s in steps])
    assert torch.allclose(log_probs.detach(), torch.cat([s.log_probs for s in steps]), atol=1e-4)
    log_probs.sum().backward()
    grads = {n: p.grad for n, p in actor.model.named_parameters() if p.requires_grad and "lora_" in n}
    vision = [n for n in grads if "vision_tower" in n or "multi_modal_projector" in n]
    assert vision and all(grads[n] is not None and float(grads[n].abs().sum()) > 0 for n in vision), vision
    actor.eval()
    cached = len(actor._frame_cache)
    assert cached > 0
    perturb_lora(actor)  # an update moved the adapters: the windows' frames must be encoded again
    actor.refresh_prefixes()
    assert not actor._frame_cache
    step = actor.act([0], frames(1, 9))
    with torch.no_grad():
        again, _, _ = actor.evaluate(step.samples)
    assert float(again[0]) == pytest.approx(float(step.log_probs[0]), abs=1e-4)


def test_prefix_cached_rollout_equals_re_encoding_and_the_leaderboard_policy(checkpoint, babyai_spec):
    actor = make_actor(checkpoint)
    reference = GEAPolicy(GEAModel.load(checkpoint))  # LoRA's B = 0: the actor is still the base model
    instructions = ["go to the red ball", "go to the red ball, please, the one behind the green door"]
    for slot, text in enumerate(instructions):  # prompts of different lengths: rows need padding
        actor.start(slot, babyai_spec, text, task=0, seed=slot)
        actor.start(slot + 10, babyai_spec, text, task=0, seed=slot)
        reference.start(slot, babyai_spec, text)
    for k in range(4):  # the window grows, then rolls
        batch = frames(2, 10 + k)
        cached = actor.act([0, 1], batch, greedy=True, prefix_cache=True)
        cached_logits = actor.last_logits
        plain = actor.act([10, 11], batch, greedy=True, prefix_cache=False)
        assert len(cached_logits) == len(actor.last_logits)
        for x, y in zip(cached_logits, actor.last_logits, strict=True):
            finite = torch.isfinite(x)
            assert torch.equal(finite, torch.isfinite(y)) and torch.allclose(x[finite], y[finite], atol=1e-4)
        assert cached.actions == plain.actions == reference.act([0, 1], batch)
        assert torch.allclose(cached.values, plain.values, atol=1e-4)
        assert torch.allclose(cached.log_probs, plain.log_probs, atol=1e-4)



def test_the_update_encodes_each_prompt_once_with_the_numbers_and_gradients_of_re_encoding(checkpoint, babyai_spec):
    # score() shares each distinct prompt's keys and values among the samples that start with it: the
    # log-probs, entropies, critic features and LoRA gradients must be re-encoding's, with rows of two
    # prompt lengths, windows of 1-3 frames and two episodes on one prompt.
    actor = make_actor(checkpoint, record_logits=False)
    perturb_lora(actor)
    instructions = ["go to the red ball", "go to the red ball, please, the one behind the green door",
                    "go to the red ball"]
    for slot, text in enumerate(instructions):
        actor.start(slot, babyai_spec, text, task=0, seed=slot)
    samples = [s for k in range(4) for s in actor.act([0, 1, 2], frames(3, 30 + k)).samples]
    assert {len(s.pixels) for s in samples} == {1, 2, 3} and len({s.prompt_length for s in samples}) == 2
    actor.train()
    lora = [p for p in actor.model.parameters() if p.requires_grad]
    results = []
    for share in (False, True):
        actor.zero_grad()
        scores = actor.score(samples, share_prompts=share)
        (scores.log_probs.sum() + scores.entropies.sum() + scores.obs_hidden.pow(2).sum()).backward()
        results.append((scores, [p.grad.clone() for p in lora]))
    (plain, plain_grads), (shared, shared_grads) = results
    for name in ("log_probs", "entropies", "frame_means", "obs_hidden", "action_hidden"):
        assert torch.allclose(getattr(plain, name), getattr(shared, name), atol=1e-5), name
    assert all(torch.allclose(x, y, atol=1e-5, rtol=1e-4) for x, y in zip(plain_grads, shared_grads, strict=True))
    assert any(float(g.abs().max()) > 0 for g in shared_grads)


def test_a_tempered_policy_acts_and_scores_at_its_temperature(checkpoint, babyai_spec):
    # gea-rl --temperature: the rollout's log-probs and the update's scores are the same tempered policy's
    # (ratio 1 before a step), in both acting modes, and not the temperature-1 policy's.
    actors = {t: make_actor(checkpoint, record_logits=False, temperature=t) for t in (0.3, 1.0)}
    for actor in actors.values():
        torch.manual_seed(1)  # the same adapters in both: only the temperature differs
        perturb_lora(actor)
    cold = actors[0.3]
    for slot in (0, 1):
        cold.start(slot, babyai_spec, "go to the red ball", task=0, seed=5)
    for k in range(3):
        fast, plain = cold.act([0], frames(1, 40 + k)), cold.act([1], frames(1, 40 + k), prefix_cache=False)
        assert fast.actions == plain.actions and torch.allclose(fast.log_probs, plain.log_probs, atol=1e-5)
        scored = {t: actor.score(fast.samples).log_probs.detach() for t, actor in actors.items()}
        assert torch.allclose(scored[0.3], fast.log_probs, atol=1e-5)
        assert not torch.allclose(scored[1.0], fast.log_probs, atol=1e-3)
    with pytest.raises(ValueError, match="temperature must be > 0"):
        make_actor(checkpoint, temperature=0.0)


@pytest.mark.parametrize("actions", ["babyai", "procgen"])
def test_gea_rl_rollout_samples_as_the_re_encoding_one_with_folded_lora_and_no_forced_token_logits(
        checkpoint, babyai_spec, actions):
    # gea-rl's settings (record_logits off): the window's forward reads only the action tree's prefixes
    # with a choice at or after them, forced tokens get no logits (Procgen's set has forced tokens
    # before a choice); acting folds LoRA into the weights (perturbed here, so that it matters);
    # sampling, so the per-env generators must stay in step.
    import dataclasses

    from peft.tuners.lora import LoraLayer

    from gea_agent.rl.actor import ActionTree

    if actions == "procgen":
        babyai_spec = dataclasses.replace(babyai_spec, task="procgen-actions", text_actions=PROCGEN_ACTIONS)
    actor = make_actor(checkpoint, record_logits=False)
    perturb_lora(actor)
    trained = actor.trainable_state()
    lora_layers = sum(isinstance(m, LoraLayer) for m in actor.model.modules())
    trie = actor.constraint(babyai_spec)
    assert 0 < len(actor.tree(trie).prefixes) < len(ActionTree.build(trie).prefixes)
    instructions = ["go to the red ball", "go to the red ball, please, the one behind the green door"]
    for slot, text in enumerate(instructions):
        actor.start(slot, babyai_spec, text, task=0, seed=slot)
        actor.start(slot + 10, babyai_spec, text, task=0, seed=slot)
    for k in range(8):  # the window grows, then rolls
        batch = frames(2, 20 + k)
        fast = actor.act([0, 1], batch)
        assert actor.last_logits == []
        plain = actor.act([10, 11], batch, prefix_cache=False)
        assert fast.actions == plain.actions
        for x, y in ((fast.log_probs, plain.log_probs), (fast.entropies, plain.entropies), (fast.values, plain.values)):
            assert torch.allclose(x, y, atol=1e-4)
    assert all(torch.equal(v, actor.trainable_state()[k]) for k, v in trained.items())  # live weights untouched
    assert sum(isinstance(m, LoraLayer) for m in actor.model.modules()) == lora_layers  # the adapters are back

# -- the trainer ----------------------------------------------------------------------------------------------
def rl_config(checkpoint: Path, out: Path, **changes) -> RLConfig:
    settings = dict(init=str(checkpoint), out=str(out), env_ids=[f"gea/BabyAI-{LEVEL}-v0"], envs_per_task=2,
                    render_size=32, updates=2, rollout=8, minibatches=2, lora_r=4, lora_alpha=8,
                    lora_dropout=0.1, value_hidden=16, seed=0)
    settings.update(changes)
    return RLConfig(**settings)


@pytest.fixture(scope="module")
def two_updates(checkpoint, tmp_path_factory):
    out = tmp_path_factory.mktemp("rl-run") / "run"
    return train(rl_config(checkpoint, out, lr=1e-2), log=lambda *a: None), out


def test_only_lora_and_value_parameters_change(two_updates, checkpoint):
    model_dir, out = two_updates
    before, after = GEAModel.load(checkpoint).backbone.state_dict(), GEAModel.load(model_dir).backbone.state_dict()
    assert before.keys() == after.keys()  # merged: no LoRA names left, loads as a plain GEA checkpoint
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    lora_targets = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")
    assert changed and all("language_model" in k and k.split(".")[-2] in lora_targets for k in changed), changed
    assert {k.split(".")[-2] for k in changed} == set(lora_targets)  # every targeted kind of projection moved
    state = torch.load(out / "train_state" / "state.pt", weights_only=False)["actor"]
    assert all("lora_" in k or k.startswith(("value_mlp.", "popart.")) for k in state)
    fresh = make_actor(checkpoint, value_hidden=16)
    assert any(not torch.equal(state[k], fresh.state_dict()[k]) for k in state if k.startswith("value_mlp."))


def test_two_update_babyai_run_logs_and_its_checkpoint_plays_a_leaderboard_episode(two_updates, tmp_path):
    from leaderboard.cli import main as leaderboard

    model_dir, out = two_updates
    rows = list(csv.DictReader((out / "log.csv").open()))
    assert [r["update"] for r in rows] == ["1", "2"]
    for key in ("entropy", "approx_kl", "clip_fraction", "value_loss", "explained_variance", "steps_per_s",
                f"popart_mean/BabyAI-{LEVEL}", f"popart_std/BabyAI-{LEVEL}"):
        assert math.isfinite(float(rows[-1][key])), key
    assert 0 < float(rows[0]["entropy"]) < 1.5  # the path estimate of a near-uniform random model is ~1
    assert leaderboard(["run", "--agent", f"gea:{model_dir}", "--benchmark", "babyai", "--tasks", LEVEL,
                        "--episodes", "1", "--workers", "1", "--out", str(tmp_path / "lb")]) == 0
    records = [json.loads(line) for line in (tmp_path / "lb" / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == 1 and records[0]["status"] == "ok" and records[0]["length"] >= 1
    training = json.loads((tmp_path / "lb" / "manifest.json").read_text())["training"]  # the Agents table's budget
    assert training.startswith("RL (PPO) 32 env steps, 2 updates, ") and f"on BabyAI-{LEVEL} (train)" in training
    assert training.endswith("from a checkpoint whose budget is not stated")  # the fixture is built, not gea-sft


def test_describe_reports_rl_on_top_of_the_sft_budget(tmp_path):
    from gea_agent.mllm.agent import describe

    model = tmp_path / "rl" / "model"
    model.mkdir(parents=True)
    record = {"format": "gea-rl/1", "init": "x", "init_training": "SFT 3 updates x 4 spans, test backbone, on babyai "
              "expert data", "env_ids": ["gea/LangR-train-v0", "gea/HomePick-red-ball-v0"], "split": "train",
              "envs_per_task": 2, "updates": 120, "env_steps": 61_440, "wall_s": 4_000.0, "sft_data": ["d"],
              "sft_coef": 0.1, "lora_r": 4}
    (model / "rl_run.json").write_text(json.dumps(record))
    assert describe(str(model)) == ("RL (PPO + 0.1 SFT) 61,440 env steps, 120 updates, 67 min, on LangR-train, "
                                    "HomePick-red-ball (train); from SFT 3 updates x 4 spans, test backbone, on "
                                    "babyai expert data")
    (model / "rl_run.json").write_text(json.dumps(dict(record, wall_s=42.0, sft_coef=0.0, init_training=None)))
    assert describe(str(model)).startswith("RL (PPO) 61,440 env steps, 120 updates, 42 s, on")
    (model / "rl_run.json").write_text(json.dumps(dict(record, env_options={"progress_reward": 0.1})))
    assert describe(str(model)).startswith("RL (PPO + 0.1 SFT, envs with progress_reward=0.1) 61,440 env steps")


def test_describe_reports_offline_arms_on_top_of_the_base_budget(tmp_path):
    from gea_agent.mllm.agent import describe

    base = "SFT 3 updates x 4 spans, test backbone, on babyai expert data"
    iql = tmp_path / "iql" / "model"
    iql.mkdir(parents=True)
    (iql / "iql_run.json").write_text(json.dumps({
        "format": "gea-iql/1", "init": "x", "init_training": base, "tasks": ["babyai/GoToLocalS8N7"], "updates": 500,
        "batch_size": 32, "episodes": 200, "successes": 120, "failures": 80, "wall_s": 600.0}))
    assert describe(str(iql)) == ("offline RL (IQL) 500 updates x 32 on 200 episodes (120 successes, 80 failures) "
                                  f"of babyai/GoToLocalS8N7, 10 min; from {base}")
    fine_tune = tmp_path / "success-sft"  # gea-sft --init: its own budget, then the base's
    fine_tune.mkdir()
    (fine_tune / "run.json").write_text(json.dumps({"config": {
        "steps": 2000, "batch_size": 16, "grad_accum": 1, "backbone": "tiny", "init": "babyai",
        "data": ["runs/data/successes"]}}))
    (fine_tune / "gea.json").write_text(json.dumps({"info": {"init_training": base, "trained_on": ["babyai"]}}))
    assert describe(str(fine_tune)) == f"SFT fine-tune 2,000 updates x 16 spans on runs/data/successes; from {base}"


@pytest.mark.parametrize("critic_state", ["none", "step", "privileged"])
def test_an_interrupted_run_resumes_to_bit_identical_weights(checkpoint, tmp_path, critic_state):
    # Joint SFT off and LoRA dropout on: the dropout masks draw from the saved torch RNG. With the
    # critic reading the episode step, the steps of the episodes under way resume too.
    config = functools.partial(rl_config, critic_state=critic_state)
    full = train(config(checkpoint, tmp_path / "full", updates=3), log=lambda *a: None)

    class Interrupt(Exception):
        pass

    def cut_at_update_3(line: str) -> None:
        if line.startswith("update=3"):
            raise Interrupt  # after update 3's optimisation, before its checkpoint: update 2's is the latest

    with pytest.raises(Interrupt):
        train(config(checkpoint, tmp_path / "cut", updates=3), log=cut_at_update_3)
    messages: list[str] = []
    resumed = train(config(checkpoint, tmp_path / "cut", updates=3), log=messages.append)
    assert any("resuming" in m and "after update 2" in m for m in messages)
    a = torch.load(tmp_path / "full" / "train_state" / "state.pt", weights_only=False)["actor"]
    b = torch.load(tmp_path / "cut" / "train_state" / "state.pt", weights_only=False)["actor"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    for x, y in zip(GEAModel.load(full).backbone.state_dict().values(),
                    GEAModel.load(resumed).backbone.state_dict().values(), strict=True):
        assert torch.equal(x, y)
    def rows(run: str) -> list[dict[str, str]]:  # every logged number but the timings
        timing = {"steps_per_s", "rollout_steps_per_s"}
        with (tmp_path / run / "log.csv").open() as f:
            return [{k: v for k, v in r.items() if k not in timing} for r in csv.DictReader(f)]

    assert rows("full") == rows("cut") and len(rows("full")) == 3
    with pytest.raises(ValueError, match="other settings"):
        train(config(checkpoint, tmp_path / "cut", updates=3, lr=1e-4), log=lambda *a: None)


def test_the_critic_reads_the_episode_step_when_asked_and_the_policy_does_not(checkpoint, tmp_path):
    assert critic_states(rl_config(checkpoint, tmp_path), np.array([0, 50])) is None
    steps = critic_states(rl_config(checkpoint, tmp_path, critic_state="step"), np.array([0, 50, 250]))
    assert torch.equal(steps, torch.tensor([[0.0], [0.5], [2.5]]))
    plain = train(rl_config(checkpoint, tmp_path / "plain", updates=1), log=lambda *a: None)
    timed = train(rl_config(checkpoint, tmp_path / "timed", updates=1, critic_state="step"), log=lambda *a: None)
    widths = [torch.load(run.parent / "train_state" / "state.pt", weights_only=False)["actor"]["value_mlp.0.weight"]
              .shape[1] for run in (plain, timed)]
    assert widths[1] == widths[0] + 1  # one more critic input
    for a, b in zip(GEAModel.load(plain).backbone.state_dict().values(),
                    GEAModel.load(timed).backbone.state_dict().values(), strict=True):
        assert a.shape == b.shape  # the policy is the same network (the step changes its training, not its input)
    with pytest.raises(ValueError, match="unknown --critic-state 'clock'; choose one of"):
        train(rl_config(checkpoint, tmp_path / "bad", critic_state="clock"), log=lambda *a: None)


def test_the_critic_can_read_the_envs_privileged_state_beside_the_step(checkpoint, tmp_path):
    states = [np.array([0.25, 0.5, 1.0, 0.0], np.float32), np.array([0.75], np.float32)]  # widths 4 and 1
    inputs = critic_states(rl_config(checkpoint, tmp_path, critic_state="privileged"), np.array([10, 20]), states, 4)
    assert torch.equal(inputs, torch.tensor([[0.1, 0.25, 0.5, 1.0, 0.0], [0.2, 0.75, 0.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="needs each env's privileged state"):
        critic_states(rl_config(checkpoint, tmp_path, critic_state="privileged"), np.array([10, 20]), None, 4)
    plain = train(rl_config(checkpoint, tmp_path / "plain", updates=1), log=lambda *a: None)
    told = train(rl_config(checkpoint, tmp_path / "told", updates=1, critic_state="privileged"), log=lambda *a: None)
    widths = [torch.load(run.parent / "train_state" / "state.pt", weights_only=False)["actor"]["value_mlp.0.weight"]
              .shape[1] for run in (plain, told)]
    assert widths[1] == widths[0] + 1 + 4  # the step and BabyAI's four privileged values
    with pytest.raises(ValueError, match="Procgen-bigfish-v0 has no privileged state .* use --critic-state step"):
        train(rl_config(checkpoint, tmp_path / "procgen", env_ids=["gea/Procgen-bigfish-v0"],
                        critic_state="privileged"), log=lambda *a: None)


def test_env_options_reach_every_env_and_bad_ones_are_named(checkpoint, tmp_path):
    from gea_agent.rl.train import make_envs

    config = rl_config(checkpoint, tmp_path, env_options=["progress_reward=0.05"])
    pool, _ = make_envs(config)
    try:
        assert [env.unwrapped.progress_reward for env in pool._envs.envs] == [0.05, 0.05]
    finally:
        pool.close()
    with pytest.raises(ValueError, match="KEY=VALUE items"):
        make_envs(rl_config(checkpoint, tmp_path, env_options=["progress_reward"]))
    with pytest.raises(ValueError, match=r"does not take the env option\(s\) \['speed'\]"):
        make_envs(rl_config(checkpoint, tmp_path, env_options=["speed=2"]))
    model = train(rl_config(checkpoint, tmp_path / "dense", updates=1, env_options=["progress_reward=0.05"]),
                  log=lambda *a: None)
    assert json.loads((model / "rl_run.json").read_text())["env_options"] == {"progress_reward": 0.05}


def test_worker_envs_report_the_in_process_envs_privileged_states():
    from gea_agent.rl.envs import EnvPool, ProcessEnvPool

    ids = [f"gea/BabyAI-{LEVEL}-v0", "gea/BabyAI-PickupDist-v0", "gea/BabyAI-GoToLocalS8N7-v0"]
    local, workers = EnvPool(ids, "train", 32), ProcessEnvPool(ids, "train", 32, workers=2)
    try:
        for pool in (local, workers):
            pool.reset({0: 3, 1: 4, 2: 5})
            pool.step(["turn left", "move forward", "turn right"])
        a, b = local.privileged_states(), workers.privileged_states()
        assert len(a) == 3 and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
        assert all(x[1] > 0 for x in a)  # one step taken
    finally:
        local.close()
        workers.close()


def test_a_run_from_before_a_new_setting_resumes_with_that_setting_at_its_default(checkpoint, tmp_path):
    out = tmp_path / "old"
    train(rl_config(checkpoint, out, updates=1), log=lambda *a: None)
    run = json.loads((out / "run.json").read_text())
    del run["identity"]["critic_state"]  # as gea-rl wrote it before the setting existed
    (out / "run.json").write_text(json.dumps(run))
    messages: list[str] = []
    train(rl_config(checkpoint, out, updates=2), log=messages.append)
    assert any("resuming" in m and "after update 1" in m for m in messages)
    run = json.loads((out / "run.json").read_text())
    del run["identity"]["critic_state"]
    (out / "run.json").write_text(json.dumps(run))
    with pytest.raises(ValueError, match=r"other settings \(\['critic_state'\]\)"):
        train(rl_config(checkpoint, out, updates=3, critic_state="step"), log=lambda *a: None)


def test_env_pool_restores_an_episode_by_replay_and_refuses_one_it_cannot_reproduce():
    from gea_agent.rl.envs import EnvPool

    ids = [f"gea/BabyAI-{LEVEL}-v0", "gea/BabyAI-GoToLocalS8N7-v0"]
    pool = EnvPool(ids, render_size=32)
    observations = pool.reset({0: 11, 1: 12})
    for action in ("turn left", "move forward", "turn right"):
        for slot, (obs, *_rest) in enumerate(pool.step([action, "move forward"])):
            observations[slot] = obs
    records = pool.records()
    assert records == [{"seed": 11, "actions": ["turn left", "move forward", "turn right"]},
                       {"seed": 12, "actions": ["move forward"] * 3}]
    saved = [observations[0], observations[1]]
    fresh = EnvPool(ids, render_size=32)
    fresh.restore(records, saved)  # replays, and checks the frame and instruction bit for bit
    assert fresh.records() == records
    after = [r[0]["rgb"] for r in fresh.step(["move forward", "turn left"])]
    expected = [r[0]["rgb"] for r in pool.step(["move forward", "turn left"])]
    assert all(np.array_equal(x, y) for x, y in zip(after, expected, strict=True))
    wrong = [dict(saved[0], rgb=saved[0]["rgb"] ^ 1), saved[1]]  # a frame the replay does not reach
    with pytest.raises(ValueError, match="not deterministic"):
        EnvPool(ids, render_size=32).restore(records, wrong)
    with pytest.raises(ValueError, match="2 env records"):
        EnvPool(ids[:1], render_size=32).restore(records, saved)


# -- the joint SFT term ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sft_data(tmp_path_factory) -> Path:
    from gea_agent.data.collect import main as collect

    data = tmp_path_factory.mktemp("rl-sft") / "babyai"
    assert collect(["--benchmark", "babyai", "--tasks", LEVEL, "--split", "train", "--episodes", "3",
                    "--render-size", "32", "--out", str(data), "--quiet"]) == 0
    return data


@pytest.fixture(scope="module")
def sft_runs(checkpoint, sft_data, tmp_path_factory) -> dict[str, Path]:
    """The same PPO run three ways: without SFT data, with it at weight 0 (logged only), at weight 1."""
    root = tmp_path_factory.mktemp("rl-joint")
    settings = dict(lr=1e-2, sft_batch_size=4)
    return {"plain": train(rl_config(checkpoint, root / "plain", **settings), log=lambda *a: None),
            "weight0": train(rl_config(checkpoint, root / "weight0", sft_data=[str(sft_data)], sft_coef=0.0,
                                       **settings), log=lambda *a: None),
            "joint": train(rl_config(checkpoint, root / "joint", sft_data=[str(sft_data)], sft_coef=1.0, **settings),
                           log=lambda *a: None)}


def sft_loss_of(model_dir: Path, data: Path, spans: int = 16) -> float:
    """Mean action-token loss of the first ``spans`` SFT spans of ``data`` (the trainer's sampler), eval mode."""
    from gea_agent.data.sampler import SpanSampler
    from gea_agent.mllm.sft import make_batch, open_sources

    model = GEAModel.load(model_dir).eval()
    sampler = SpanSampler(open_sources([str(data)]), context=model.config.context, seed=0, mode="every_target")
    with torch.no_grad():
        return float(model(make_batch(model, [sampler.sample(i) for i in range(spans)])[0]))


@pytest.mark.slow  # collects expert episodes and trains three runs
def test_joint_sft_at_weight_zero_is_plain_ppo(sft_runs):
    plain, weight0 = (GEAModel.load(sft_runs[k]).backbone.state_dict() for k in ("plain", "weight0"))
    assert all(torch.equal(plain[k], weight0[k]) for k in plain)  # its own dropout stream: PPO's draws unchanged
    logs = {k: list(csv.DictReader((sft_runs[k].parent / "log.csv").open())) for k in ("plain", "weight0")}
    timing = {"steps_per_s", "rollout_steps_per_s", "sft_loss"}
    assert [{k: v for k, v in r.items() if k not in timing} for r in logs["plain"]] == \
           [{k: v for k, v in r.items() if k not in timing} for r in logs["weight0"]]
    assert logs["plain"][-1]["sft_loss"] == "nan" and math.isfinite(float(logs["weight0"][-1]["sft_loss"]))


@pytest.mark.slow  # collects expert episodes and trains three runs
def test_joint_sft_lowers_the_sft_loss_on_its_data_against_ppo_alone(sft_runs, sft_data, checkpoint):
    start, ppo, joint = (sft_loss_of(path, sft_data) for path in (checkpoint, sft_runs["weight0"], sft_runs["joint"]))
    assert joint < ppo and joint < start, (start, ppo, joint)
    joint_log = list(csv.DictReader((sft_runs["joint"].parent / "log.csv").open()))
    assert float(joint_log[-1]["sft_loss"]) < float(joint_log[0]["sft_loss"])  # it also falls as it trains
    record = json.loads((sft_runs["joint"] / "rl_run.json").read_text())
    assert record["sft_coef"] == 1.0 and record["sft_data"] == [str(sft_data)]


@pytest.mark.slow
def test_envs_in_worker_processes_give_the_in_process_run_and_resume_across_modes(checkpoint, tmp_path):
    ids = [f"gea/BabyAI-{LEVEL}-v0", "gea/BabyAI-GoToLocalS8N7-v0"]  # two tasks: slots spread over the workers
    local = train(rl_config(checkpoint, tmp_path / "local", env_ids=ids, updates=2), log=lambda *a: None)
    workers = train(rl_config(checkpoint, tmp_path / "workers", env_ids=ids, updates=2, env_workers=3),
                    log=lambda *a: None)
    a = torch.load(tmp_path / "local" / "train_state" / "state.pt", weights_only=False)
    b = torch.load(tmp_path / "workers" / "train_state" / "state.pt", weights_only=False)
    assert all(torch.equal(a["actor"][k], b["actor"][k]) for k in a["actor"]) and a["envs"] == b["envs"]
    for x, y in zip(GEAModel.load(local).backbone.state_dict().values(),
                    GEAModel.load(workers).backbone.state_dict().values(), strict=True):
        assert torch.equal(x, y)
    # The worker count is bookkeeping, not identity: a run checkpointed in process resumes in workers.
    train(rl_config(checkpoint, tmp_path / "local", env_ids=ids, updates=3, env_workers=2), log=lambda *a: None)
    train(rl_config(checkpoint, tmp_path / "workers", env_ids=ids, updates=3), log=lambda *a: None)
    a = torch.load(tmp_path / "local" / "train_state" / "state.pt", weights_only=False)["actor"]
    b = torch.load(tmp_path / "workers" / "train_state" / "state.pt", weights_only=False)["actor"]
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow  # a spawned worker imports gymnasium and minigrid: seconds on a busy machine
def test_env_worker_errors_come_back_with_the_workers_traceback():
    from gea_agent.rl.envs import ProcessEnvPool

    pool = ProcessEnvPool([f"gea/BabyAI-{LEVEL}-v0"], render_size=32, workers=1)
    try:
        pool.reset({0: 1})
        with pytest.raises(RuntimeError, match=r"env worker 0 failed:(.|\n)*InvalidActionError"):
            pool.step(["fly"])
        assert len(pool.step(["turn left"])) == 1  # the worker survives an error
    finally:
        pool.close()
    assert not any(p.is_alive() for p in pool.processes)


@pytest.mark.slow
def test_procgen_trains_and_resumes_bit_identically_in_a_worker(checkpoint, tmp_path):
    pytest.importorskip("procgen", reason="needs the procgen extra")
    settings = dict(env_ids=["gea/Procgen-coinrun-v0"], render_size=None, updates=2)  # its native 64x64 frames
    full = train(rl_config(checkpoint, tmp_path / "full", **settings), log=lambda *a: None)

    class Interrupt(Exception):
        pass

    def cut_at_update_2(line: str) -> None:
        if line.startswith("update=2"):
            raise Interrupt

    with pytest.raises(Interrupt):
        train(rl_config(checkpoint, tmp_path / "cut", **settings), log=cut_at_update_2)
    saved = torch.load(tmp_path / "cut" / "train_state" / "state.pt", weights_only=False)
    assert saved["update"] == 1 and any(len(r["actions"]) for r in saved["envs"])  # resumed mid-episode
    resumed = train(rl_config(checkpoint, tmp_path / "cut", env_workers=1, **settings), log=lambda *a: None)
    for x, y in zip(GEAModel.load(full).backbone.state_dict().values(),
                    GEAModel.load(resumed).backbone.state_dict().values(), strict=True):
        assert torch.equal(x, y)
