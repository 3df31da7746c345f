"""Why does a fresh GEA not learn BabyAI's "side" relation when a CNN does? A bisection (issue #15).

The same small CNN (8x8/8 conv, 3x3 conv, flatten, MLP -> a 128-d vector) reads the frame in
both setups; its vector is the last input position of a 2-layer, 128-d Qwen2 built from scratch,
and the answer ("left" / "right" / "ahead" of where the agent faces) is predicted there:

- ``--setup qwen``: a plain ``Qwen2ForCausalLM`` on ``inputs_embeds`` (random prompt token ids,
  optionally 16 random "visual" tokens before the CNN vector; pixels in [0, 1]).
- ``--setup gea``: the GEA model's own LM inside LLaVA-OV (tiny config, ``batch`` visual tokens),
  its real prompt and frame tokens scattered by hand; ``--zero-visual`` zeroes the 16 pooled
  visual tokens, the CNN vector replaces the newline token, ``--short`` keeps only the last 20
  positions (pixels as GEA normalises them, [-1, 1]).

Session 5 (2026-12-15), 2,000 GoToRedBallNoDists frames, 16 frames a step, lr 1e-3, greedy
held-out accuracy on 200 frames (majority 0.49):

    python benchmarks/gea_relation_bisect.py --setup qwen --prompt 80          # 0.855 at 800 updates (~1 min)
    python benchmarks/gea_relation_bisect.py --setup qwen --prompt 80 --visual # 0.855 at 800
    python benchmarks/gea_relation_bisect.py --setup gea --zero-visual --short --updates 600  # 0.41-0.51
    python benchmarks/gea_relation_bisect.py --setup gea --zero-visual --short --updates 600 --unit-pixels  # 0.775
    python benchmarks/gea_relation_bisect.py --setup gea --updates 600 --unit-pixels  # 0.730, full prompt + tokens

so the Qwen2 LM and a long prompt are not the cause: the pixel range is. In [-1, 1] (SigLIP's
normalisation, GEA's default) the black background is a large constant input to every conv
window, and the frame-specific part of the CNN's output is a sliver of it (0.2% across frames).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from gea_agent.mllm.diagnostics import babyai_probe_frames, babyai_probe_spec, reference_cnn, unit_pixels


def qwen_setup(args: argparse.Namespace, frames: list, labels: torch.Tensor):
    from transformers import Qwen2Config, Qwen2ForCausalLM

    x = unit_pixels(frames)
    lm = Qwen2ForCausalLM(Qwen2Config(vocab_size=2048, hidden_size=128, intermediate_size=256, num_hidden_layers=2,
                                      num_attention_heads=4, num_key_value_heads=2, tie_word_embeddings=True))
    cnn = reference_cnn(128)
    answers = torch.tensor([100, 101, 102])
    prompt = torch.randint(200, 2048, (args.prompt,))

    def logits(rows: torch.Tensor) -> torch.Tensor:
        parts = [lm.get_input_embeddings()(prompt)[None].expand(len(rows), -1, -1)]
        if args.visual:
            parts.append(torch.randn(len(rows), 16, 128))
        parts.append(cnn(x[rows])[:, None])
        return lm(inputs_embeds=torch.cat(parts, 1)).logits[:, -1]

    return logits, answers, [*lm.parameters(), *cnn.parameters()]


def gea_setup(args: argparse.Namespace, frames: list, labels: torch.Tensor):
    from gea_agent.mllm.model import GEAModel
    from gea_agent.mllm.prompt import prompt_text
    from gea_agent.mllm.text import train_bpe_tokenizer

    spec = babyai_probe_spec("side")
    text = train_bpe_tokenizer([prompt_text(spec, "which way"), *spec.text_actions], 300)
    model = GEAModel.build(GEAModel.build_config("tiny", vision_stem="conv", context=1, visual_tokens="batch"),
                           text, seed=0)
    cnn = reference_cnn(model.backbone.config.text_config.hidden_size)
    core = model.backbone.model
    answers = torch.tensor([model.prompts.text_action_ids(a)[0] for a in spec.text_actions])
    empty = np.zeros((1, 1, 1, 3), np.uint8)
    first = model.example(spec, "which way", empty, [spec.text_actions[0]])
    position = first.labels.index(next(label for label in first.labels if label != -100)) - 1  # the newline

    def logits(rows: torch.Tensor) -> torch.Tensor:
        sequences = [model.example(spec, "which way", empty, [spec.text_actions[int(labels[k])]]) for k in rows]
        batch = model.collate(sequences, [frames[int(k)] for k in rows])
        pixels, ids = batch["pixel_values_videos"], batch["input_ids"]
        video = type(core).get_video_features(core, pixels).pooler_output  # (N, 16 + newline, d)
        head = torch.zeros_like(video[:, :-1]) if args.zero_visual else video[:, :-1]
        frame = (pixels[:, 0] + 1) / 2 if args.unit_pixels else pixels[:, 0]  # SigLIP's [-1, 1] or [0, 1]
        video = torch.cat([head, cnn(frame)[:, None]], 1)
        embeds = core.get_input_embeddings()(ids)
        mask = (ids == model.video_id)[..., None].expand_as(embeds)
        embeds = embeds.masked_scatter(mask, video.reshape(-1, video.shape[-1]))
        if args.short:
            hidden = core.language_model(inputs_embeds=embeds[:, position - 19: position + 1]).last_hidden_state[:, -1]
        else:
            hidden = core.language_model(inputs_embeds=embeds, attention_mask=batch["attention_mask"],
                                         position_ids=batch["position_ids"]).last_hidden_state[:, position]
        return model.backbone.lm_head(hidden)

    return logits, answers, [*model.parameters(), *cnn.parameters()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--setup", choices=["qwen", "gea"], required=True)
    parser.add_argument("--prompt", type=int, default=80, help="qwen: random prompt tokens before the frame")
    parser.add_argument("--visual", action="store_true", help="qwen: 16 random unit-variance tokens before it")
    parser.add_argument("--zero-visual", action="store_true", help="gea: zero the 16 pooled visual tokens")
    parser.add_argument("--short", action="store_true", help="gea: only the last 20 positions reach the LM")
    parser.add_argument("--unit-pixels", action="store_true", help="gea: the CNN reads [0, 1] pixels, not [-1, 1]")
    parser.add_argument("--updates", type=int, default=800)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    frames, labels = babyai_probe_frames("side", 2000, 0)
    labels = torch.as_tensor(labels)
    logits, answers, params = (qwen_setup if args.setup == "qwen" else gea_setup)(args, frames, labels)
    optimizer = torch.optim.AdamW(params, lr=1e-3)
    test = torch.arange(1800, 2000)
    for step in range(1, args.updates + 1):
        rows = torch.randint(0, 1800, (16,))
        loss = torch.nn.functional.cross_entropy(logits(rows), answers[labels[rows]])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % 200 == 0 or step == args.updates:
            with torch.no_grad():
                accuracy = float((logits(test)[:, answers].argmax(1) == labels[test]).float().mean())
            print(f"{args.setup} step {step}: loss {loss.item():.3f}, held-out accuracy {accuracy:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
