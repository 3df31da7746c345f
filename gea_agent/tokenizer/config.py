"""Configurations of the residual-VQ action tokenizer.

``paper`` is appendix "Continuous Multi-Embodiment Tokenizer Details": actions padded to 21
dims, 4-layer MLP encoder and decoder with 4096 hidden units, 1024-dim latent, 2 codebooks of
512 codes, commitment weight 1.0, AdamW with 10% linear warm-up then cosine decay to 0, 15k
updates of batch 256 x 8 GPUs, tokens 30000.. of the LLM vocabulary. The paper does not give the
learning rate, weight decay, activation or EMA settings: those are ours (marked below).
``small`` trains in a few minutes on 2 CPU cores; ``compact`` is ``small`` at a quarter of the
parameters (the repo's embedded GEA model); ``tiny`` is for tests.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal

TokenLayout = Literal["shared", "per_codebook"]
Normalization = Literal["minmax", "zscore", "mulaw"]
NORMALIZATIONS: tuple[str, ...] = ("minmax", "zscore", "mulaw")
# The kinds whose training actions normalise into [-1, 1]: decoding and noise augmentation clip to it.
BOUNDED_NORMALIZATIONS: tuple[str, ...] = ("minmax", "mulaw")


@dataclass(frozen=True)
class TokenizerConfig:
    name: str
    max_action_dim: int | None = None  # pad to this; None: the largest action dim of the training data
    hidden_dim: int = 4096
    num_layers: int = 4  # Linear layers of the encoder (and of the decoder)
    latent_dim: int = 1024  # the codebook vector dimension
    num_codebooks: int = 2
    codebook_size: int = 512
    commitment_weight: float = 1.0
    # Codebooks: EMA k-means (vector_quantize_pytorch). Defaults there collapse (platform notes):
    # k-means init, EMA decay 0.99 and re-seeding codes used < 10% of the mean are ours.
    kmeans_init: bool = True
    ema_decay: float = 0.99
    dead_code_threshold: float = 0.1
    activation: str = "gelu"  # ours
    lr: float = 3e-4  # ours
    weight_decay: float = 0.01  # ours (AdamW's default)
    updates: int = 15_000
    batch_size: int = 2048  # 256 per GPU x 8
    warmup_fraction: float = 0.1
    normalization: Normalization = "minmax"  # per dataset and dimension, to [-1, 1] (ours)
    # "mulaw" (ours): x / max|x| per dimension, then mu-law companding sign(z) ln(1 + mu |z|) / ln(1 + mu),
    # so a code's reach grows with the action's size: small actions (a closed loop's fine corrections,
    # ManiSkill's insertions) decode finer, large ones coarser. mulaw_mu is used by it alone.
    mulaw_mu: float = 100.0
    balance: Literal["dataset", "action"] = "dataset"  # batches: datasets equally, or actions equally
    # Gaussian noise (std, normalised units) added to a random half of each batch's actions, input
    # and target alike (ours): the codes then also cover the neighbourhood of the expert's actions,
    # which a closed loop visits once a reconstruction error moves the state off the expert's path.
    augment_noise: float = 0.0
    token_base: int = 30_000
    token_layout: TokenLayout = "shared"  # paper: both codebooks share tokens base .. base + 511

    def __post_init__(self) -> None:
        if self.token_layout not in ("shared", "per_codebook"):
            raise ValueError(f"token_layout must be 'shared' or 'per_codebook', got {self.token_layout!r}")
        if self.normalization not in NORMALIZATIONS:
            raise ValueError(f"normalization must be 'minmax', 'zscore' or 'mulaw', got {self.normalization!r}")
        if self.mulaw_mu <= 0:
            raise ValueError(f"mulaw_mu must be > 0, got {self.mulaw_mu}")
        if self.augment_noise < 0:
            raise ValueError(f"augment_noise must be >= 0, got {self.augment_noise}")
        if self.num_layers < 1 or self.num_codebooks < 1 or self.codebook_size < 2:
            raise ValueError("num_layers, num_codebooks >= 1 and codebook_size >= 2 required")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TokenizerConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})

    def with_(self, **changes: Any) -> TokenizerConfig:
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


PAPER = TokenizerConfig(name="paper", max_action_dim=21)
# ~2 minutes on one CPU thread (35 ms an update); 2 threads were 5.7x slower on 2 busy cores.
SMALL = TokenizerConfig(name="small", hidden_dim=512, num_layers=4, latent_dim=128, lr=1e-3, updates=3000,
                        batch_size=256)
# For checkpoints shipped in the repo (~1 MB): the embedded GEA model's tokenizer.
COMPACT = TokenizerConfig(name="compact", hidden_dim=256, num_layers=3, latent_dim=64, lr=1e-3, updates=3000,
                          batch_size=256)
TINY = TokenizerConfig(name="tiny", hidden_dim=64, num_layers=2, latent_dim=16, codebook_size=64, lr=3e-3,
                       updates=300, batch_size=128)
CONFIGS = {c.name: c for c in (PAPER, SMALL, COMPACT, TINY)}


def get_config(name: str) -> TokenizerConfig:
    if name not in CONFIGS:
        raise KeyError(f"unknown tokenizer config {name!r}; known: {sorted(CONFIGS)}")
    return CONFIGS[name]
