"""The GEA MLLM agent: prompt and loss masks, action vocabulary, constrained decoding, KV cache, SFT, leaderboard."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("transformers", reason="needs the agent extra: pip install -e '.[agent]'")

from gea_agent.constrained import TokenTrie  # noqa: E402
from gea_agent.mllm import GEAModel, GEAPolicy  # noqa: E402
from gea_agent.mllm.agent import GEAAgent  # noqa: E402
from gea_agent.mllm.prompt import IGNORE, check_action_range_free, prompt_text  # noqa: E402
from gea_agent.mllm.sft import SFTConfig, lr_factor, train  # noqa: E402
from gea_agent.mllm.text import train_bpe_tokenizer  # noqa: E402
from gea_agent.tokenizer import ActionTokenizer  # noqa: E402
from gea_agent.tokenizer.config import get_config  # noqa: E402
from gea_agent.tokenizer.train import load_actions  # noqa: E402
from gea_agent.tokenizer.train import train as train_tokenizer  # noqa: E402
from gea_api.datasets.native import RecordedEpisode, shard_name, write_shard  # noqa: E402
from gea_envs import EmbodimentSpec  # noqa: E402

TEXT_SPEC = EmbodimentSpec("grid", "go", "navigation", "agent", "text", "discrete", "a grid agent",
                           "one of: turn left, turn right, pick up, pick up all", "MiniGrid", "top-down",
                           text_actions=("turn left", "turn right", "pick up", "pick up all"))
ARM_SPEC = EmbodimentSpec("arm", "reach", "manipulation", "arm", "continuous", "delta ee", "a robot arm",
                          "3-dim end-effector delta", "MuJoCo", "third-person", action_dim=3)


def write_arm_dataset(root: Path, episodes: int = 12, length: int = 20, size: int = 16) -> np.ndarray:
    rng = np.random.default_rng(0)
    records, all_actions = [], []
    for e in range(episodes):
        actions = np.tanh(rng.normal(size=(length, 3))).astype(np.float32)
        frames = [rng.integers(0, 255, (size, size, 3), dtype=np.uint8) for _ in range(length + 1)]
        records.append(RecordedEpisode(e, e, e, "reach the red goal", frames, list(actions), [0.0] * length, True))
        all_actions.append(actions)
    write_shard(root / "data" / "reach" / shard_name(0, episodes), ARM_SPEC, records, 0, episodes)
    return np.concatenate(all_actions)


def write_grid_dataset(root: Path, episodes: int = 12, length: int = 6, size: int = 16) -> None:
    rng = np.random.default_rng(1)
    records = []
    for e in range(episodes):
        actions = [TEXT_SPEC.text_actions[int(i)] for i in rng.integers(0, 4, length)]
        frames = [rng.integers(0, 255, (size, size, 3), dtype=np.uint8) for _ in range(length + 1)]
        records.append(RecordedEpisode(e, e, e, "go to the ball", frames, actions, [0.0] * length, True))
    write_shard(root / "data" / "go" / shard_name(0, episodes), TEXT_SPEC, records, 0, episodes)


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("gea-data")
    write_arm_dataset(root / "arm")
    write_grid_dataset(root / "grid")
    tokenizer, _ = train_tokenizer(load_actions([root / "arm"], val_fraction=0.1, log=lambda *a: None),
                                   get_config("tiny").with_(updates=40), log_every=1000, log=lambda *a: None)
    tokenizer.save(root / "tok")
    return root


@pytest.fixture(scope="module")
def model(datasets):
    torch.manual_seed(0)
    corpus = [prompt_text(TEXT_SPEC, "go to the ball"), prompt_text(ARM_SPEC, "reach the red goal"),
              *TEXT_SPEC.text_actions]
    text = train_bpe_tokenizer(corpus, vocab_size=400)
    return GEAModel.build(GEAModel.build_config("test"), text, ActionTokenizer.load(datasets / "tok"),
                          check_texts=corpus).eval()


def frames(n: int, seed: int = 0, size: int = 16) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (n, size, size, 3), dtype=np.uint8)


def test_prompt_follows_the_paper_and_only_action_tokens_carry_labels(model):
    text = prompt_text(TEXT_SPEC, "go to the ball")
    assert text.startswith("User:\nAgent: a grid agent.\nActions: one of:") and text.endswith(
        "Instruction: go to the ball\n\nAgent: ")
    seq = model.prompts.build(TEXT_SPEC, "go to the ball", 3, ["turn left", "pick up all", "pick up"])
    ids, labels = np.asarray(seq.input_ids), np.asarray(seq.labels)
    assert len(ids) == len(labels)
    assert (ids == model.video_id).sum() == 3 * model.config.backbone.tokens_per_frame
    supervised = ids[labels != IGNORE]
    expected = sum((model.prompts.text_action_ids(a) for a in ["turn left", "pick up all", "pick up"]), [])
    assert supervised.tolist() == expected  # every action's words and its EOS, nothing else
    assert np.all(labels[labels != IGNORE] == ids[labels != IGNORE])
    assert model.video_id not in supervised
    last = model.prompts.build(TEXT_SPEC, "go to the ball", 3, ["turn left", "pick up all", "pick up"], loss_on="last")
    assert np.asarray(last.input_ids)[np.asarray(last.labels) != IGNORE].tolist() == model.prompts.text_action_ids(
        "pick up")
    inference = model.prompts.build(TEXT_SPEC, "go to the ball", 2, ["turn left"])
    assert inference.input_ids[-1] == model.video_id
    with pytest.raises(ValueError, match="frames need"):
        model.prompts.build(TEXT_SPEC, "x", 3, ["turn left"])


def test_continuous_actions_become_exactly_two_action_tokens_and_round_trip(model, datasets):
    actions = np.asarray([[0.5, -0.2, 0.1], [-0.9, 0.9, 0.0]], np.float32)
    seq = model.prompts.build(ARM_SPEC, "reach the red goal", 2, actions)
    supervised = np.asarray(seq.input_ids)[np.asarray(seq.labels) != IGNORE]
    vocab = model.action_tokenizer.vocab_range
    assert len(supervised) == 2 * model.action_tokenizer.num_codebooks and all(i in vocab for i in supervised)
    assert vocab.start == len(model.text_tokenizer) and vocab.stop <= model.backbone.config.text_config.vocab_size
    codes = model.action_tokenizer.codes_from_token_ids(supervised.reshape(2, -1))
    direct = ActionTokenizer.load(datasets / "tok").encode(actions, "arm")
    assert np.array_equal(codes, direct)  # the re-based ids map back to the tokenizer's own codes
    policy = GEAPolicy(model)
    policy.start(0, ARM_SPEC, "reach the red goal")
    decoded = policy.to_action(policy.slots[0], supervised[:2])
    assert np.allclose(decoded, model.action_tokenizer.decode(codes[:1], "arm")[0], atol=1e-6)


def test_action_range_must_be_free_of_prompt_tokens(model):
    check_action_range_free(model.text_tokenizer, [prompt_text(TEXT_SPEC, "go")], model.action_tokenizer.vocab_range)
    used = model.text_tokenizer.encode("go to the ball", add_special_tokens=False)
    with pytest.raises(ValueError, match="inside the action token range"):
        check_action_range_free(model.text_tokenizer, ["go to the ball"], range(min(used), min(used) + 512))


def assert_action_token_ids(ids: list[int], tokenizer: ActionTokenizer) -> None:
    """One id per codebook, each in its codebook's range: what the constraint guarantees (the
    decoded vector is clipped to the action box anyway, so its range proves nothing)."""
    assert len(ids) == tokenizer.num_codebooks
    assert all(i in tokenizer.allowed_token_ids(m) for m, i in enumerate(ids)), (ids, tokenizer.vocab_range)


@pytest.mark.parametrize("seed", range(6))
def test_constrained_decoding_never_yields_an_invalid_action(model, seed):
    """Random logits (random weights, sampled at a high temperature): every output is a valid action."""
    built = {name: p.clone() for name, p in model.backbone.state_dict().items()}
    noisy = copy.deepcopy(model)  # perturbed here only: the module's other tests use the model as built
    torch.manual_seed(seed)
    with torch.no_grad():
        for p in noisy.backbone.parameters():
            p.add_(torch.randn_like(p) * 0.5)
    policy = GEAPolicy(noisy, temperature=5.0)
    for slot, spec in enumerate([TEXT_SPEC, ARM_SPEC, TEXT_SPEC]):
        policy.start(slot, spec, "go to the ball", seed=seed * 10 + slot)
    seen = set()
    for step in range(4):
        batch = list(frames(3, seed * 100 + step))
        assert_action_token_ids(policy.decode([0, 1, 2], batch)[1], noisy.action_tokenizer)
        actions = policy.act([0, 1, 2], batch)
        assert_action_token_ids(list(policy.slots[1].history[-1][1]), noisy.action_tokenizer)  # the ids acted on
        for action, spec in zip(actions, [TEXT_SPEC, ARM_SPEC, TEXT_SPEC], strict=True):
            if spec.action_type == "text":
                assert action in TEXT_SPEC.text_actions
                seen.add(action)
            else:
                assert action.shape == (3,) and action.dtype == np.float32
    assert seen  # something was decoded
    trie = policy.constraint(TEXT_SPEC)
    rng = np.random.default_rng(seed)
    for _ in range(200):  # the trie walk itself, against pure random logits
        prefix: list[int] = []
        while not trie.is_complete(prefix):
            logits = torch.from_numpy(rng.normal(size=model.backbone.config.text_config.vocab_size) * 10)
            prefix.append(policy._choose(logits, policy.slots[0], prefix))
        assert trie.action(prefix) in TEXT_SPEC.text_actions
    assert all(torch.equal(p, built[name]) for name, p in model.backbone.state_dict().items())


def test_ui_actions_decode_typed_text_that_parses(model):
    """A UI spec (MiniWoB's language) decodes through the open-text constraint: every sampled action
    parses as the env would parse it, typed text included, and a typed action's label keeps its case."""
    from gea_agent.constrained import OpenTextConstraint
    from gea_envs.ui_actions import UIActionGrammar

    grammar = UIActionGrammar(grid=(5, 5))
    ui = EmbodimentSpec("ui", "enter-text", "ui", "agent", "text", "ui", "a web agent", 'tap X Y, type "TEXT"',
                        "Chromium", "screen", text_actions=grammar.closed_vocabulary())
    policy = GEAPolicy(model, temperature=3.0)
    assert isinstance(policy.constraint(ui), OpenTextConstraint)
    verbs = set()
    for slot in range(4):
        policy.start(slot, ui, 'Enter "Kasie" into the field', seed=slot)
    for step in range(6):
        for action in policy.act([0, 1, 2, 3], list(frames(4, step))):
            verbs.add(grammar.parse(action).verb)
    assert "tap" in verbs
    eos = model.eos_id
    assert model.prompts.text_action_ids('Type "Kasie"') == model.prompts.encode_text('type "Kasie"') + [eos]


def test_sampling_is_seeded_per_slot(model):
    """temperature > 0: the same seed gives the same actions, another seed other actions (6 steps,
    each a text action of 4 and two action tokens of 512 ids: an accidental match is negligible)."""
    def episode(seed: int, temperature: float = 1.0) -> list:
        policy = GEAPolicy(model, temperature=temperature)
        policy.start(0, TEXT_SPEC, "go to the ball", seed=seed)
        policy.start(1, ARM_SPEC, "reach the red goal", seed=seed + 1)
        return [(a, tuple(v.tolist())) for a, v in (policy.act([0, 1], list(frames(2, step))) for step in range(6))]

    assert episode(5) == episode(5)
    assert episode(5) != episode(6)
    assert len({a for a, _ in episode(5)}) > 1  # sampled, where greedy decoding repeats one action


def test_prefix_actions_are_told_apart_by_eos(model):
    trie = TokenTrie.for_spec(TEXT_SPEC, model.prompts.encode_text, model.eos_id)
    up = list(trie.sequences["pick up"])
    assert trie.action(up) == "pick up" and trie.action(list(trie.sequences["pick up all"])) == "pick up all"
    assert not trie.is_complete(up[:-1])  # "pick up" without EOS is still open


@pytest.mark.parametrize("spec", [TEXT_SPEC, ARM_SPEC], ids=["text", "continuous"])
def test_kv_cache_inference_equals_recomputing_everything(model, spec):
    cached, plain = GEAPolicy(model, use_cache=True), GEAPolicy(model, use_cache=False)
    for policy in (cached, plain):
        policy.start(0, spec, "go to the ball")
        policy.start(1, spec, "a longer instruction, so the two rows need padding")
    for step in range(3):  # the rolling context fills up over the steps
        batch = list(frames(2, step))
        a, b = cached.act([0, 1], batch), plain.act([0, 1], batch)
        assert len(cached.last_logits) == len(plain.last_logits)
        for x, y in zip(cached.last_logits, plain.last_logits, strict=True):
            finite = torch.isfinite(x)
            assert torch.equal(finite, torch.isfinite(y)) and torch.allclose(x[finite], y[finite], atol=1e-4)
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(np.asarray(x), np.asarray(y))
    assert len(cached.slots[0].history) == model.config.context - 1


def test_batched_decoding_equals_one_env_at_a_time(model):
    batched, single = GEAPolicy(model), GEAPolicy(model)
    specs = [TEXT_SPEC, ARM_SPEC]
    for slot, spec in enumerate(specs):
        batched.start(slot, spec, "go to the ball")
        single.start(slot, spec, "go to the ball")
    batch = list(frames(2, 7))
    together = batched.act([0, 1], batch)
    alone = [single.act([slot], [batch[slot]])[0] for slot in range(2)]
    assert together[0] == alone[0] and np.allclose(together[1], alone[1])


def test_save_load_round_trip_and_bf16_storage(model, tmp_path):
    model.save(tmp_path / "fp32")
    loaded = GEAModel.load(tmp_path / "fp32")
    for (name, a), (_, b) in zip(model.backbone.state_dict().items(), loaded.backbone.state_dict().items(),
                                 strict=True):
        assert torch.equal(a, b), name
    assert loaded.config == model.config and len(loaded.text_tokenizer) == len(model.text_tokenizer)
    model.save(tmp_path / "bf16", dtype=torch.bfloat16)
    size = (tmp_path / "bf16" / "backbone" / "model.safetensors").stat().st_size
    assert size < 0.6 * (tmp_path / "fp32" / "backbone" / "model.safetensors").stat().st_size
    assert next(GEAModel.load(tmp_path / "bf16").backbone.parameters()).dtype == torch.float32
    with pytest.raises(FileNotFoundError, match="not a GEA checkpoint"):
        GEAModel.load(tmp_path)


def test_a_pretrained_llava_onevision_directory_loads_through_from_pretrained(model, datasets, tmp_path):
    """The real-checkpoint path (LLaVA-OV weights + its tokenizer in a local dir), on a checkpoint made here."""
    model.backbone.save_pretrained(str(tmp_path / "llava"))
    model.text_tokenizer.save_pretrained(str(tmp_path / "llava"))
    base = len(model.text_tokenizer)
    loaded = GEAModel.from_backbone(tmp_path / "llava", ActionTokenizer.load(datasets / "tok"), action_token_base=base,
                                    check_texts=[prompt_text(TEXT_SPEC, "go")])
    assert loaded.config.backbone.image_size == model.config.backbone.image_size
    assert loaded.action_tokenizer.vocab_range == model.action_tokenizer.vocab_range
    with pytest.raises(ValueError, match="exceed the LLM vocabulary"):
        GEAModel.from_backbone(tmp_path / "llava", ActionTokenizer.load(datasets / "tok"), action_token_base=30_000)


def test_lr_schedule_warms_up_then_decays():
    values = [lr_factor(s, 100, 0.1) for s in range(100)]
    assert values[0] == pytest.approx(0.1) and values[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(values[9:], values[10:], strict=False)) and values[-1] < 0.01


def sft_config(datasets: Path, out: Path, **changes) -> SFTConfig:
    base = dict(data=[str(datasets / "grid"), str(datasets / "arm")], val_data=[str(datasets / "grid")],
                out=str(out), action_tokenizer=str(datasets / "tok"), backbone="test", steps=6, batch_size=4,
                lr=3e-3, save_every=2, val_every=3, val_samples=8, log_every=1, text_vocab=400, calibration_spans=8)
    base.update(changes)
    return SFTConfig(**base)


def test_sft_lowers_the_loss_logs_per_dataset_and_resumes_exactly(datasets, tmp_path):
    full = train(sft_config(datasets, tmp_path / "full", steps=6), log=lambda *a: None)
    log = [json.loads(line) for line in (full / "train_log.jsonl").read_text().splitlines()]
    assert [e["step"] for e in log] == [1, 2, 3, 4, 5, 6]
    assert {"loss/grid", "loss/arm", "samples_per_s"} <= set(log[0]) and "val_loss/grid" in log[2]
    # Seeded, so the same every run: training loss 6.08 -> 5.35 and held-out 5.05 -> 4.75 when written.
    # A model that does not learn (no optimiser step, a detached loss) stays within noise of its start.
    assert log[-1]["loss"] < 0.95 * log[0]["loss"]
    assert log[5]["val_loss"] < log[2]["val_loss"]

    class Interrupt(Exception):
        pass

    def interrupt_at_step_5(line: str) -> None:
        if line.startswith("step=5"):
            raise Interrupt  # after step 5's update, before its checkpoint: step 4's is the latest

    with pytest.raises(Interrupt):
        train(sft_config(datasets, tmp_path / "cut"), log=interrupt_at_step_5)
    messages: list[str] = []
    train(sft_config(datasets, tmp_path / "cut"), log=messages.append)
    assert any("resuming" in m and "step 4" in m for m in messages)
    a, b = GEAModel.load(full), GEAModel.load(tmp_path / "cut")
    for (name, x), (_, y) in zip(a.backbone.state_dict().items(), b.backbone.state_dict().items(), strict=True):
        assert torch.allclose(x, y, atol=1e-6), name
    resumed_log = [json.loads(line) for line in (tmp_path / "cut" / "train_log.jsonl").read_text().splitlines()]
    assert [e["step"] for e in resumed_log] == [1, 2, 3, 4, 5, 6]
    assert resumed_log[-1]["loss"] == pytest.approx(log[-1]["loss"], rel=1e-4)
    with pytest.raises(ValueError, match="other settings"):
        train(sft_config(datasets, tmp_path / "cut", lr=1e-4), log=lambda *a: None)


def test_sft_checkpoint_runs_a_leaderboard_episode(tmp_path):
    from gea_agent.data.collect import main as collect
    from leaderboard.cli import main as leaderboard

    data = tmp_path / "babyai"
    assert collect(["--benchmark", "babyai", "--tasks", "GoToRedBallNoDists", "--episodes", "3", "--render-size",
                    "32", "--out", str(data), "--quiet"]) == 0
    out = train(SFTConfig(data=[str(data)], out=str(tmp_path / "gea"), backbone="test", steps=3, batch_size=4,
                          save_every=3, log_every=3, val_every=100, text_vocab=400, calibration_spans=8),
                log=lambda *a: None)
    assert leaderboard(["run", "--agent", f"gea:{out}", "--benchmark", "babyai", "--tasks", "GoToRedBallNoDists",
                        "--episodes", "1", "--workers", "1", "--out", str(tmp_path / "lb")]) == 0
    records = [json.loads(line) for line in (tmp_path / "lb" / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == 1 and records[0]["status"] == "ok" and records[0]["length"] >= 1
    training = json.loads((tmp_path / "lb" / "manifest.json").read_text())["training"]
    assert training.startswith("SFT 3 updates x 4 spans, test backbone, on babyai expert data")


def test_agent_errors_name_the_problem(tmp_path, model):
    with pytest.raises(ValueError, match="needs a checkpoint"):
        GEAAgent(None)
    model.save(tmp_path / "m")
    with pytest.raises(ValueError, match="unknown GEA agent option"):
        GEAAgent(f"{tmp_path / 'm'},topk=3")
    agent = GEAAgent(f"{tmp_path / 'm'},temperature=0.5")
    other = EmbodimentSpec("dmc", "walk", "control", "walker", "continuous", "torque", "a walker", "6-dim torques",
                           "MuJoCo", "side", action_dim=6)
    with pytest.raises(ValueError, match="no statistics for 'dmc'"):
        agent.reset(0, other, None, 0)


def test_the_embedded_checkpoint_acts_validly_in_babyai_and_metaworld(make_env):
    """gea:tiny (gea_agent/checkpoints/gea-tiny, scripts/reproduce_gea_tiny.sh) only ever emits valid actions."""
    import gea_envs

    agent = GEAAgent("tiny")
    env = make_env("gea/BabyAI-GoToRedBall-v0", render_size=64)
    obs, _ = env.reset(seed=3)
    spec = gea_envs.spec_of(env)
    agent.reset(0, spec, env, 3)
    for _ in range(5):
        action = agent.act([obs], [0])[0]
        assert action in spec.text_actions
        obs, *_ = env.step(action)
    arm = EmbodimentSpec("metaworld", "reach", "manipulation", "Sawyer arm", "continuous", "ee delta",
                         "a Sawyer robot arm", "4-dim end-effector delta and gripper", "Meta-World (MuJoCo)",
                         "corner3", action_dim=4)
    agent.reset(1, arm, None, 0)
    actions = [agent.act([{"rgb": f, "instruction": "reach the goal"}], [1])[0] for f in frames(3, 1, 64)]
    assert all(a.shape == (4,) and a.dtype == np.float32 for a in actions)
    for f in frames(3, 2, 64):
        assert_action_token_ids(agent.policy.decode([1], [f])[0], agent.policy.model.action_tokenizer)


def test_the_shipped_babyai_model_sees_its_frames(make_env):
    """gea:babyai (scripts/reproduce_gea_grounding.sh summary) reads the frame: its visual tokens are
    not one vector, and on GoToObj (random: 5%, docs/baselines.md) it finds the object."""
    import gea_envs
    from gea_agent.mllm.diagnostics import visual_token_stats, visual_tokens

    agent = GEAAgent("babyai")
    env = make_env("gea/BabyAI-GoToObj-v0")
    spec = gea_envs.spec_of(env)
    successes, observed = 0, []
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        agent.reset(0, spec, env, seed)
        observed.append(obs["rgb"])
        done, info = False, {}
        while not done:
            obs, _, terminated, truncated, info = env.step(agent.act([obs], [0])[0])
            done = terminated or truncated
        successes += bool(info["success"])
    assert visual_token_stats(visual_tokens(agent.policy.model, observed)).within_frame_cosine < 0.5
    assert successes >= 6  # measured 10/10 (session 6); the leaderboard's 20 test episodes: 90%


def test_the_shipped_generalist_sees_in_babyai_acts_in_metaworld_and_home_and_plays_langr(tmp_path):
    """gea:generalist (scripts/reproduce_gea_grounding.sh warm, dart, domains, home-visual, home-all): gea:babyai
    given Meta-World's tokenizer, trained on both, then on BabyAI, Meta-World, highway and LangR, then with
    HomePick's visual-servo episodes, then with HomePlace's and HomeNav's. On GoToObj (random: 5%) it finds the
    object; on button-press-wall, which random never solves (docs/gea.md), it presses the button; on LangR's
    new_scenes, where random solves none of 20, it opens and closes the cabinet; on HomePick's blue-key, where
    random picks it up in none of the 10 test episodes of the leaderboard run, it does in most of the first 6;
    on HomePlace's table, where random places in none of 10, it places in 4 of the first 6 (session 20's model)."""
    pytest.importorskip("metaworld", reason="needs the metaworld extra: pip install -e '.[metaworld]'")
    # Through the domain: it sets pyglet headless before miniworld loads pyglet.window.
    pytest.importorskip("gea_envs.domains.home.world", reason="needs the home extra: pip install -e '.[home]'")
    from leaderboard.cli import main as leaderboard

    def successes(benchmark: str, task: str, episodes: int) -> list[bool]:
        out = tmp_path / task
        assert leaderboard(["run", "--agent", "gea:generalist", "--benchmarks", benchmark, "--tasks", task,
                            "--episodes", str(episodes), "--split", "test", "--workers", "1", "--batch-size",
                            str(episodes), "--video-episodes", "0", "--out", str(out)]) == 0
        records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
        assert [r["status"] for r in records] == ["ok"] * episodes
        return [bool(r["success"]) for r in records]

    assert sum(successes("babyai", "GoToObj", 10)) >= 6  # the leaderboard's 100 test episodes: 98%
    assert sum(successes("metaworld", "button-press-wall", 2)) >= 1
    assert sum(successes("langr", "new_scenes", 8)) >= 2
    assert sum(successes("home_pick", "blue-key", 6)) >= 3
    assert sum(successes("home_place", "table", 6)) >= 2
