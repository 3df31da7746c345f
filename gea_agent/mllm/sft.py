"""``gea-sft``: stage 1 of GEA, supervised finetuning on multi-domain expert episodes.

Appendix "SFT Training Additional Details": AdamW, linear warm-up over the first 10% of updates
then cosine decay, context ``c = 3``, loss on action tokens only, datasets weighted equally
(with the paper's up-weights available). The run is ``accelerate``-driven, so the same command
runs on CPU, one GPU (bf16) or a multi-GPU node (``accelerate launch -m gea_agent.mllm.sft``).

Example (the embedded tiny model; see docs/gea.md for the measured run)::

    gea-sft --data runs/data/babyai-train-64 runs/data/metaworld-train-64 \\
        --val-data runs/data/babyai-heldout-64 runs/data/metaworld-heldout-64 \\
        --action-tokenizer runs/tokenizer/metaworld-small --backbone tiny --steps 3000 --out runs/gea/tiny

The output directory is a GEA checkpoint (``--agent gea:DIR``) plus ``train_state/`` (optimizer,
scheduler, step) and ``train_log.jsonl``. ``--init CHECKPOINT`` (a directory or a shipped name such
as ``babyai``) fine-tunes that GEA model instead of building one: its text and action tokenizers,
vocabulary, backbone, context, visual-token mode and frame summary are kept (the paper's "Success
SFT": GEA-Base fine-tuned on its own successful episodes, docs/rl.md); a checkpoint without an
action tokenizer may be given one with ``--action-tokenizer`` (a warm start onto a continuous
domain: its codes get new vocabulary rows). Sample ``i`` of the stream is a pure function of
``(seed, i)``, so an interrupted run resumes exactly where its last checkpoint stopped.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from gea_api.cli import DefaultsHelpFormatter
from gea_envs._deps import extra_imports

with extra_imports("gea-sft"):  # torch, transformers, tokenizers: the 'agent' extra
    import torch

    from gea_agent.data import open_source
    from gea_agent.data.sampler import Span, SpanSampler
    from gea_agent.mllm.model import (
        NORMED_MODES,
        TOKEN_NORM,
        VISUAL_TOKEN_MODES,
        GEAModel,
        apply_visual_token_mode,
        recalibrate_visual_norm,
    )
    from gea_agent.mllm.prompt import prompt_text
    from gea_agent.mllm.text import train_bpe_tokenizer

STATE_DIR = "train_state"
RUN_FILE = "run.json"
LOG_FILE = "train_log.jsonl"


@dataclass
class SFTConfig:
    data: list[str]
    out: str
    val_data: list[str] = field(default_factory=list)
    # A GEA checkpoint to fine-tune (a directory or a shipped name, as gea-rl's --init): the model is
    # loaded, not built; the settings in INIT_FIXED then come from it (see with_init_settings).
    init: str | None = None
    action_tokenizer: str | None = None
    backbone: str = "tiny"  # a config name of gea_agent.mllm.config, or a local LLaVA-OV checkpoint directory
    steps: int = 1000
    batch_size: int = 8
    grad_accum: int = 1
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_fraction: float = 0.1
    max_grad_norm: float = 1.0
    context: int = 3
    # With --init: fine-tune at this context instead of the checkpoint's own (e.g. a context-1 model given a
    # frame history); the architecture does not depend on it, only the prompts do. None keeps the checkpoint's.
    init_context: int | None = None
    # With --init: fine-tune with this visual-token mode instead of the checkpoint's; only "batch" ->
    # "batch_center" (the norm and its statistics kept, each frame then centred) or "batch_domain" (the norm
    # kept, statistics per dataset of --data from the first step on), see INIT_TOKEN_MODES.
    init_visual_tokens: str | None = None
    # With --init: make the checkpoint's text tokenizer split digits one by one (gea_agent.mllm.text.split_digits;
    # tiny checkpoints before session 23 spell a UI tap's " 24" and " 37" differently). Ids stay; the saved
    # checkpoint keeps the splitting tokenizer.
    init_split_digits: bool = False
    # With --init: grow the checkpoint first (gea_agent.mllm.grow: more layers / wider MLPs whose outputs start at
    # zero, so the model computes what it did), e.g. "text_layers=4,text_intermediate=512": room for a new
    # domain without taking the old ones' weights. None keeps the checkpoint's sizes.
    init_grow: str | None = None
    weights: str | None = None  # "paper" or "name=w,name=w"
    span_mode: str = "every_target"
    seed: int = 0
    text_vocab: int = 2048
    image_size: int | None = None  # override the backbone config's (tiny configs only)
    # Per-frame normalisation of the visual tokens at the projector output, for models built from
    # scratch (gea_agent.mllm.model.VISUAL_TOKEN_MODES); a pretrained --backbone keeps LLaVA-OV's "none".
    visual_tokens: str = "batch"
    # "batch" mode: the spans whose frames give the exact normalisation statistics saved with each
    # checkpoint and used for validation (gea_agent.mllm.model.recalibrate_visual_norm).
    calibration_spans: int = 512
    vision_stem: str = "patch"  # "conv": 3x3 convolutions over the patch grid (models built from scratch)
    frame_summary: str = "none"  # "cnn": a small CNN's frame vector at the newline token (built from scratch)
    patch_size: int | None = None
    save_every: int = 500
    val_every: int = 500
    val_samples: int = 256
    log_every: int = 50
    save_dtype: str = "float32"
    # Each batch's LM forward over groups of rows of similar length, each padded to its own longest
    # (GEAModel.token_losses): the same losses up to float rounding, without a long LangR prompt
    # making every short row of its batch as costly (benchmarks/gea_sft_throughput.py).
    group_by_length: bool = True

    def identity(self) -> dict[str, Any]:
        """What must match to resume into ``out`` (the step budget and logging cadence may change)."""
        data = asdict(self)
        for key in ("steps", "save_every", "val_every", "log_every", "out", "save_dtype"):
            data.pop(key)
        return data


# Settings that define the model being built; with --init the checkpoint fixes them instead.
# (checkpoint's, --init-visual-tokens) pairs a fine-tune may make
INIT_TOKEN_MODES = {("batch", "batch_center"), ("batch", "batch_domain")}
INIT_FIXED = ("action_tokenizer", "backbone", "context", "text_vocab", "image_size", "visual_tokens",
              "vision_stem", "frame_summary", "patch_size")


def init_checkpoint(config: SFTConfig) -> Path:
    """The directory ``--init`` names (an existing path, else a shipped checkpoint: ``babyai`` is gea:babyai)."""
    from gea_agent.checkpoints import resolve_checkpoint

    return resolve_checkpoint("gea", config.init)


def with_init_settings(config: SFTConfig) -> SFTConfig:
    """``config`` with the INIT_FIXED settings read from the ``--init`` checkpoint (unchanged without one).

    So ``run.json`` says what is trained (e.g. the checkpoint's context 1, not the default 3) and a
    resume compares like with like. A setting given with a value other than its default and the
    checkpoint's is refused: the checkpoint decides it.
    """
    if not config.init:
        if config.init_split_digits:
            raise ValueError("--init-split-digits needs --init: a model built here already splits digits")
        if config.init_grow:
            raise ValueError("--init-grow needs --init: a model built here takes its sizes from --backbone")
        return config
    if config.init_grow:
        from gea_agent.mllm.grow import parse_growth

        parse_growth(config.init_grow)  # a bad spec fails before any data is opened
    from gea_agent.mllm.model import ACTION_TOKENIZER_DIR, CONFIG_FILE, GEAConfig

    path = init_checkpoint(config)
    if not (path / CONFIG_FILE).is_file():
        raise FileNotFoundError(f"--init {config.init}: {path} is not a GEA checkpoint (no {CONFIG_FILE})")
    model = GEAConfig.from_dict(json.loads((path / CONFIG_FILE).read_text()))
    size = model.backbone
    # A checkpoint without an action tokenizer may be given one (GEAModel.with_action_tokenizer);
    # one that has a tokenizer keeps it, or takes one that extends it with other datasets' statistics
    # (python -m gea_agent.tokenizer.extend: the same codes, so what the model learned stays valid).
    has_tokenizer = (path / ACTION_TOKENIZER_DIR).is_dir()
    tokenizer = config.action_tokenizer
    if has_tokenizer and tokenizer:
        check_extends(tokenizer, path / ACTION_TOKENIZER_DIR, config.init)
    elif has_tokenizer:
        tokenizer = None
    fixed = dict(action_tokenizer=tokenizer, backbone=size.name, context=model.context, text_vocab=None,
                 image_size=size.image_size, visual_tokens=model.visual_tokens, vision_stem=size.vision_stem,
                 frame_summary=size.frame_summary, patch_size=size.patch_size)
    if config.init_context is not None:
        if config.init_context < 1:
            raise ValueError(f"--init-context must be >= 1, got {config.init_context}")
        fixed["context"] = config.init_context
    if config.init_visual_tokens is not None and config.init_visual_tokens != model.visual_tokens:
        if (model.visual_tokens, config.init_visual_tokens) not in INIT_TOKEN_MODES:
            raise ValueError(f"--init-visual-tokens {config.init_visual_tokens}: a checkpoint with visual tokens "
                             f"{model.visual_tokens!r} can be fine-tuned only to "
                             f"{sorted(b for a, b in INIT_TOKEN_MODES if a == model.visual_tokens) or 'none'}")
        fixed["visual_tokens"] = config.init_visual_tokens
    defaults = SFTConfig(data=[], out="")
    for name in INIT_FIXED:
        given = getattr(config, name)
        if given != getattr(defaults, name) and given != fixed[name]:
            raise ValueError(f"--{name.replace('_', '-')} {given} conflicts with --init {config.init}, whose "
                             f"checkpoint fixes it ({fixed[name]}); leave it out")
    return replace(config, **fixed)


def check_extends(tokenizer_dir: str, checkpoint_tokenizer_dir: Path, init: str) -> None:
    """Refuse, saying why, an ``--action-tokenizer`` that is not the ``--init`` checkpoint's own plus statistics."""
    from gea_agent.tokenizer import ActionTokenizer
    from gea_agent.tokenizer.extend import extends

    difference = extends(ActionTokenizer.load(tokenizer_dir), ActionTokenizer.load(checkpoint_tokenizer_dir))
    if difference is not None:
        raise ValueError(f"--action-tokenizer {tokenizer_dir} does not extend the action tokenizer of --init {init} "
                         f"({difference}): the model's codes would change meaning. Leave it out, or make one with "
                         f"python -m gea_agent.tokenizer.extend --tokenizer {checkpoint_tokenizer_dir} --data DIRS "
                         "--out DIR")


def load_init(config: SFTConfig, sources: dict[str, Any]) -> GEAModel:
    """The ``--init`` model, after checking that it can encode every action of the data."""
    model = GEAModel.load(init_checkpoint(config))
    if model.config.context != config.context:  # --init-context (with_init_settings put it in config.context)
        model.config = replace(model.config, context=config.context)
    if model.config.visual_tokens != config.visual_tokens:  # --init-visual-tokens (checked by with_init_settings)
        model.config = replace(model.config, visual_tokens=config.visual_tokens)
        apply_visual_token_mode(model.backbone, config.visual_tokens)  # keeps the checkpoint's VisualTokenNorm
    if config.init_split_digits:
        from gea_agent.mllm.text import split_digits

        split_digits(model.text_tokenizer)  # model.prompts encodes with the same object
    if config.init_grow:
        from gea_agent.mllm.grow import grow, parse_growth

        grow(model, parse_growth(config.init_grow), seed=config.seed)
    if config.action_tokenizer:  # with_init_settings lets one through for a checkpoint without one or one it extends
        from gea_agent.tokenizer import ActionTokenizer

        model = model.with_action_tokenizer(ActionTokenizer.load(config.action_tokenizer),
                                            check_texts=tokenizer_corpus(sources))
    check_encodable(model, sources, config.init)
    return model


def check_encodable(model: GEAModel, sources: dict[str, Any], name: str) -> None:
    """Fail, naming the dataset, where the model cannot turn the data's actions into its tokens.

    Text actions always encode (byte-level BPE); continuous ones need the model's action tokenizer to
    hold normalisation statistics of that benchmark (or benchmark/task) and of the data's action dim.
    """
    from gea_agent.mllm.prompt import check_action_range_free

    tokenizer = model.action_tokenizer
    for source in sources.values():
        for ref in {ref.task: ref for ref in source.refs}.values():
            spec = source.spec_of(ref)
            if spec.action_type == "text":
                continue
            where = f"{source.name} ({spec.benchmark}/{spec.task}, {spec.action_dim}-dim continuous actions)"
            if tokenizer is None:
                raise ValueError(f"--init {name} has no action tokenizer, so it cannot encode the actions of {where}")
            try:
                key = tokenizer.dataset_key(spec)
            except KeyError:
                raise ValueError(f"--init {name}'s action tokenizer has no statistics for {where} (it has: "
                                 f"{sorted(tokenizer.stats)}); fine-tune a checkpoint whose tokenizer was trained "
                                 "with these actions") from None
            if tokenizer.stats[key].dim != spec.action_dim:
                raise ValueError(f"--init {name}'s action tokenizer has {tokenizer.stats[key].dim}-dim statistics "
                                 f"for {key}, the data {where}")
    if tokenizer is not None:
        check_action_range_free(model.text_tokenizer, tokenizer_corpus(sources), tokenizer.vocab_range)


def lr_factor(step: int, total: int, warmup_fraction: float) -> float:
    warmup = max(1, int(total * warmup_fraction))
    if step < warmup:
        return (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def parse_weights(text: str | None) -> dict[str, float] | str | None:
    if text in (None, "", "paper"):
        return text or None
    weights = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--weights wants 'paper' or name=weight,..., got {item!r}")
        weights[name.strip()] = float(value)
    return weights


def open_sources(paths: Sequence[str]) -> dict[str, Any]:
    """Each dataset by its name: the benchmark's, or ``NAME`` of an item ``NAME=PATH`` (so two datasets of
    one benchmark, e.g. expert demonstrations and DAgger labels, can be weighted apart)."""
    sources = {}
    for item in paths:
        name, sep, path = item.partition("=")
        if not sep or not name or Path(item).exists() or "/" in name:
            name, path = None, item
        source = open_source(path, name=name)
        if source.name in sources:
            raise ValueError(f"two datasets are both named {source.name!r} ({path}); pass each benchmark once, "
                             "or name one NAME=PATH")
        sources[source.name] = source
    return sources


def tokenizer_corpus(sources: dict[str, Any]) -> list[str]:
    """Every prompt the model will read in training, and every text action: the BPE's training texts."""
    texts = []
    for source in sources.values():
        specs = {ref.task: source.spec_of(ref) for ref in source.refs}
        for ref in source.refs:
            texts.append(prompt_text(specs[ref.task], ref.instruction))
        for spec in specs.values():
            texts.extend(spec.text_actions)
    return texts


def build_model(config: SFTConfig, sources: dict[str, Any]) -> GEAModel:
    from gea_agent.tokenizer import ActionTokenizer

    action_tokenizer = ActionTokenizer.load(config.action_tokenizer) if config.action_tokenizer else None
    corpus = tokenizer_corpus(sources)
    if Path(config.backbone).is_dir():
        return GEAModel.from_backbone(config.backbone, action_tokenizer, context=config.context, check_texts=corpus)
    text_tokenizer = train_bpe_tokenizer(corpus, vocab_size=config.text_vocab)
    model_config = GEAModel.build_config(config.backbone, vision_stem=config.vision_stem,
                                         frame_summary=config.frame_summary, context=config.context,
                                         visual_tokens=config.visual_tokens,
                                         info={"trained_on": sorted(sources)})
    model_config = replace(model_config, backbone=model_config.backbone.with_(
        image_size=config.image_size, patch_size=config.patch_size))
    return GEAModel.build(model_config, text_tokenizer, action_tokenizer, seed=config.seed, check_texts=corpus)


def make_batch(model: GEAModel, spans: Sequence[Span]) -> tuple[dict[str, torch.Tensor], list[str]]:
    sequences, frames = [], []
    for span in spans:
        sequences.append(model.example(span.spec, span.instruction, span.frames, span.actions))
        frames.extend(span.frames)
    return model.collate(sequences, frames), [span.dataset for span in spans]


def per_dataset(losses: torch.Tensor, rows: torch.Tensor, datasets: Sequence[str]) -> dict[str, list[float]]:
    """Mean action-token loss of each sample, grouped by dataset."""
    out: dict[str, list[float]] = defaultdict(list)
    for row, name in enumerate(datasets):
        values = losses[rows == row]
        if len(values):
            out[name].append(float(values.mean()))
    return out


@torch.no_grad()
def validate(model: GEAModel, sampler: SpanSampler, samples: int, batch_size: int,
             group_by_length: bool = False) -> dict[str, float]:
    model.eval()
    grouped: dict[str, list[float]] = defaultdict(list)
    for first in range(0, samples, batch_size):
        spans = [sampler.sample(i) for i in range(first, min(first + batch_size, samples))]
        batch, names = make_batch(model, spans)
        losses, rows = model.token_losses(batch, group_by_length=group_by_length)
        for name, values in per_dataset(losses, rows, names).items():
            grouped[name].extend(values)
    model.train()
    result = {f"val_loss/{k}": sum(v) / len(v) for k, v in sorted(grouped.items())}
    result["val_loss"] = sum(result.values()) / max(1, len(result))
    return result


def calibrate(model: GEAModel, sampler: SpanSampler, spans: int, batch_size: int) -> None:
    """Exact visual-token norm statistics at the current weights, from the first training spans'
    frames (fixed indices, no random state used: an interrupted run resumes identically). With
    ``"batch_domain"`` tokens, also each dataset's own (its index in ``sampler.names`` its slot)."""
    drawn = [sampler.sample(i) for i in range(spans)]
    if model.config.visual_tokens != "batch_domain":
        frames = [frame for span in drawn for frame in span.frames]
        batches = [model.pixels(frames[k: k + batch_size])[:, 0] for k in range(0, len(frames), batch_size)]
        recalibrate_visual_norm(model, batches)
        return
    by_domain: dict[int, list[Any]] = defaultdict(list)
    for span in drawn:
        by_domain[sampler.names.index(span.dataset)].extend(span.frames)
    batches, domains = [], []
    for domain, frames in sorted(by_domain.items()):
        for k in range(0, len(frames), batch_size):
            batches.append(model.pixels(frames[k: k + batch_size])[:, 0])
            domains.append(domain)
    recalibrate_visual_norm(model, batches, domains)


def save_checkpoint(accelerator: Any, model: GEAModel, optimizer: Any, scheduler: Any, step: int,
                    config: SFTConfig) -> None:
    """The checkpoint (a complete GEA model) and the trainer state, each written then renamed."""
    out = Path(config.out)
    if not accelerator.is_main_process:
        return
    unwrapped = accelerator.unwrap_model(model)
    tmp = out / f".tmp-{step}"
    unwrapped.save(tmp, dtype=getattr(torch, config.save_dtype))
    state = tmp / STATE_DIR
    state.mkdir()
    torch.save({"optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(), "step": step,
                "torch_rng": torch.get_rng_state()}, state / "state.pt")
    for item in tmp.iterdir():  # replace the previous checkpoint's files one by one
        target = out / item.name
        if target.exists():
            backup = out / f".old-{item.name}"
            target.rename(backup)
            item.rename(target)
            _remove(backup)
        else:
            item.rename(target)
    tmp.rmdir()


def truncate_log(path: Path, step: int) -> None:
    """Drop log entries after ``step`` (steps an interrupted run did past its last checkpoint are redone)."""
    if path.exists():
        kept = [line for line in path.read_text().splitlines() if line.strip() and json.loads(line)["step"] <= step]
        path.write_text("".join(line + "\n" for line in kept))


def _remove(path: Path) -> None:
    if path.is_dir():
        for child in path.iterdir():
            _remove(child)
        path.rmdir()
    else:
        path.unlink()


def train(config: SFTConfig, log: Any = print) -> Path:
    from accelerate import Accelerator

    config = with_init_settings(config)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    run_file = out / RUN_FILE
    if run_file.exists():
        previous = json.loads(run_file.read_text())
        # Settings added after a run started are compared at their defaults (they were implied).
        defaults = SFTConfig(data=config.data, out=config.out).identity()
        previous["identity"] = {**{k: v for k, v in defaults.items() if k not in previous["identity"]},
                                **previous["identity"]}
        if previous["identity"] != config.identity():
            changed = sorted(k for k in config.identity() if previous["identity"].get(k) != config.identity()[k])
            raise ValueError(f"{out} holds a run with other settings ({changed}); use another --out")
    run_file.write_text(json.dumps({"identity": config.identity(), "config": asdict(config)}, indent=1))

    accelerator = Accelerator(gradient_accumulation_steps=config.grad_accum, cpu=not torch.cuda.is_available(),
                              mixed_precision="bf16" if torch.cuda.is_available() else "no")
    sources = open_sources(config.data)
    resume = (out / STATE_DIR / "state.pt").is_file()
    if resume:
        model = GEAModel.load(out)
    elif config.init:  # fine-tune: tokenizers, vocabulary and architecture are the checkpoint's
        model = load_init(config, sources)
        from gea_agent.checkpoints import init_provenance

        model.config = replace(model.config, info={**model.config.info, "trained_on": sorted(sources),
                                                   **init_provenance(str(init_checkpoint(config)))})
    else:
        model = build_model(config, sources)
    sampler = SpanSampler(sources, weights=parse_weights(config.weights), context=config.context, seed=config.seed,
                          mode=config.span_mode)
    val_sampler = (SpanSampler(open_sources(config.val_data), context=config.context, seed=config.seed + 1,
                               mode=config.span_mode) if config.val_data else None)
    decay = [p for n, p in model.named_parameters() if p.ndim >= 2 and "embed" not in n]
    no_decay = [p for n, p in model.named_parameters() if p.ndim < 2 or "embed" in n]
    optimizer = torch.optim.AdamW([{"params": decay, "weight_decay": config.weight_decay},
                                   {"params": no_decay, "weight_decay": 0.0}], lr=config.lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: lr_factor(s, config.steps, config.warmup_fraction))
    step = 0
    if resume:
        state = torch.load(out / STATE_DIR / "state.pt", weights_only=False)
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        step = int(state["step"])
        torch.set_rng_state(state["torch_rng"])
        log(f"resuming {out} at step {step}")
        truncate_log(out / LOG_FILE, step)
    model, optimizer, scheduler = accelerator.prepare(model, optimizer, scheduler)
    unwrapped = accelerator.unwrap_model(model)
    params = sum(p.numel() for p in unwrapped.parameters())
    log(f"GEA {unwrapped.config.backbone.name}: {params / 1e6:.2f}M parameters, datasets {sampler.weights}")

    norm = getattr(unwrapped.backbone.model.multi_modal_projector, TOKEN_NORM, None)
    if unwrapped.config.visual_tokens == "batch_domain" and not norm.uses_domains:
        # per-domain statistics before the first update (a "batch" checkpoint fine-tuned into the mode),
        # else the first steps would train on the shared ones and the first save switch to the domains'
        calibrate(unwrapped, sampler, config.calibration_spans, config.batch_size)
    per_step = config.batch_size * config.grad_accum * accelerator.num_processes
    window: dict[str, list[float]] = defaultdict(list)
    t0, samples_done = time.perf_counter(), 0
    model.train()
    with (out / LOG_FILE).open("a") as log_file:
        while step < config.steps:
            for micro in range(config.grad_accum):
                rank = micro * accelerator.num_processes + accelerator.process_index
                first = step * per_step + rank * config.batch_size
                spans = [sampler.sample(i) for i in range(first, first + config.batch_size)]
                batch, names = make_batch(unwrapped, spans)
                with accelerator.accumulate(model):
                    losses, rows = unwrapped.token_losses(batch, group_by_length=config.group_by_length)
                    accelerator.backward(losses.mean())
                    if accelerator.sync_gradients:
                        accelerator.clip_grad_norm_(model.parameters(), config.max_grad_norm)
                    optimizer.step()  # the prepared optimizer and scheduler skip non-sync micro-steps
                    scheduler.step()
                    optimizer.zero_grad()
                for name, values in per_dataset(losses.detach(), rows, names).items():
                    window[name].extend(values)
                samples_done += len(spans)
            step += 1
            entry: dict[str, Any] = {}
            if step % config.log_every == 0 or step == config.steps:
                elapsed = time.perf_counter() - t0
                entry.update({f"loss/{k}": sum(v) / len(v) for k, v in sorted(window.items())})
                entry["loss"] = sum(entry.values()) / max(1, len(entry))
                entry.update(lr=scheduler.get_last_lr()[0], samples_per_s=samples_done / elapsed)
                window.clear()
            saving = step % config.save_every == 0 or step == config.steps
            validating = val_sampler is not None and (step % config.val_every == 0 or step == config.steps)
            if (saving or validating) and unwrapped.config.visual_tokens in NORMED_MODES:
                calibrate(unwrapped, sampler, config.calibration_spans, config.batch_size)
            if validating:
                entry.update(validate(unwrapped, val_sampler, config.val_samples, config.batch_size,
                                      config.group_by_length))
            if entry and accelerator.is_main_process:
                entry = {"step": step, "elapsed_s": round(time.perf_counter() - t0, 1), **entry}
                log_file.write(json.dumps(entry) + "\n")
                log_file.flush()
                log(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in entry.items()))
            if saving:
                save_checkpoint(accelerator, unwrapped, optimizer, scheduler, step, config)
    return out


def parse_args(argv: list[str] | None) -> SFTConfig:
    defaults = SFTConfig(data=[], out="")
    parser = argparse.ArgumentParser(prog="gea-sft", description=__doc__.split("\n\n")[0],
                                     formatter_class=DefaultsHelpFormatter)
    parser.add_argument("--data", nargs="+", required=True, help="training dataset directories (gea-collect, "
                        "RLDS export or LeRobot layouts); NAME=DIR names one for --weights (default: its benchmark)")
    parser.add_argument("--val-data", nargs="*", default=[], help="held-out episodes for the validation loss")
    parser.add_argument("--out", required=True, help="checkpoint directory (an existing run is resumed)")
    parser.add_argument("--init", help="a GEA checkpoint to fine-tune (a directory or a shipped name such as "
                        "babyai) instead of building a model; its tokenizers, vocabulary, backbone, context, "
                        "visual-token mode and frame summary are kept")
    parser.add_argument("--action-tokenizer", help="residual-VQ tokenizer directory (needed for continuous actions)")
    parser.add_argument("--backbone", default=defaults.backbone,
                        help="config name (test, tiny, llava-ov-0.5b) or a local LLaVA-OneVision checkpoint dir")
    parser.add_argument("--init-context", type=int, help="with --init: fine-tune at this context (frames in the "
                        "model's window) instead of the checkpoint's own")
    parser.add_argument("--init-visual-tokens", choices=sorted(VISUAL_TOKEN_MODES),
                        help="with --init: fine-tune with this visual-token mode (batch -> batch_center: centre each "
                             "frame's tokens after the checkpoint's batch norm)")
    parser.add_argument("--init-split-digits", action="store_true",
                        help="with --init: make the checkpoint's text tokenizer give every digit its own token (as "
                        "Qwen2 and tiny models built since session 23 do), so a tap's coordinates are spelled one way")
    parser.add_argument("--init-grow", metavar="SPEC",
                        help="with --init: grow the checkpoint before fine-tuning, its outputs unchanged (new layers "
                        "and MLP units start with zero output), e.g. text_layers=4,text_intermediate=512; sizes: "
                        "text_layers, text_intermediate, vision_layers, vision_intermediate")
    for name in ("steps", "batch_size", "grad_accum", "context", "seed", "text_vocab", "save_every", "val_every",
                 "calibration_spans", "val_samples", "log_every", "image_size", "patch_size"):
        parser.add_argument(f"--{name.replace('_', '-')}", type=int, default=getattr(defaults, name))
    for name in ("lr", "weight_decay", "warmup_fraction", "max_grad_norm"):
        parser.add_argument(f"--{name.replace('_', '-')}", type=float, default=getattr(defaults, name))
    parser.add_argument("--weights", help="dataset weights: 'paper' or name=w,... (default: equal)")
    parser.add_argument("--span-mode", choices=["paper", "every_target"], default=defaults.span_mode)
    parser.add_argument("--visual-tokens", choices=sorted(VISUAL_TOKEN_MODES), default=defaults.visual_tokens,
                        help="normalisation of the visual tokens of a model built from scratch "
                        f"(default {defaults.visual_tokens}; 'none' = LLaVA-OV as published)")
    parser.add_argument("--vision-stem", choices=["patch", "conv"], default=defaults.vision_stem,
                        help="vision stem of a model built from scratch (default: SigLIP's patch embedding)")
    parser.add_argument("--frame-summary", choices=["none", "cnn"], default=defaults.frame_summary,
                        help="'cnn': a small CNN over the [0, 1] frame adds its vector to the frame's newline token "
                        "(models built from scratch; default: none, the patch tokens only)")
    parser.add_argument("--no-group-by-length", dest="group_by_length", action="store_false",
                        help="pad every batch to its longest row in one LM forward (default: rows of similar "
                        "length go through the LM together; the same losses up to float rounding)")
    parser.add_argument("--save-dtype", choices=["float32", "bfloat16", "float16"], default=defaults.save_dtype)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on small shared CPUs)")
    args = vars(parser.parse_args(argv))
    torch.set_num_threads(args.pop("threads"))
    return SFTConfig(**args)


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    try:
        config = parse_args(argv)
        train(config)
    except (ValueError, FileNotFoundError, KeyError) as err:
        print(f"gea-sft: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
