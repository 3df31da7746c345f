"""The residual VQ-VAE over padded, normalised action vectors (MLP encoder -> ResidualVQ -> MLP decoder)."""

from __future__ import annotations

import torch
from torch import nn

from gea_agent.tokenizer.config import TokenizerConfig

ACTIVATIONS = {"gelu": nn.GELU, "relu": nn.ReLU, "silu": nn.SiLU}


def mlp(in_dim: int, hidden: int, out_dim: int, layers: int, activation: str) -> nn.Sequential:
    """``layers`` Linear layers: in -> hidden -> ... -> hidden -> out, an activation between each."""
    dims = [in_dim] + [hidden] * (layers - 1) + [out_dim]
    modules: list[nn.Module] = []
    for i in range(layers):
        modules.append(nn.Linear(dims[i], dims[i + 1]))
        if i < layers - 1:
            modules.append(ACTIVATIONS[activation]())
    return nn.Sequential(*modules)


class RVQAutoencoder(nn.Module):
    def __init__(self, config: TokenizerConfig, action_dim: int):
        super().__init__()
        from vector_quantize_pytorch import ResidualVQ

        self.action_dim = action_dim
        self.encoder = mlp(action_dim, config.hidden_dim, config.latent_dim, config.num_layers, config.activation)
        self.decoder = mlp(config.latent_dim, config.hidden_dim, action_dim, config.num_layers, config.activation)
        self.rvq = ResidualVQ(
            dim=config.latent_dim,
            num_quantizers=config.num_codebooks,
            codebook_size=config.codebook_size,
            kmeans_init=config.kmeans_init,
            kmeans_iters=10,
            decay=config.ema_decay,
            dead_code_threshold_ratio=config.dead_code_threshold,
            commitment_weight=config.commitment_weight,
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(reconstruction, codes (B, M), commitment loss)`` of padded, normalised actions ``(B, D)``."""
        quantized, codes, commit = self.rvq(self.encoder(x)[:, None, :])
        return self.decoder(quantized[:, 0]), codes[:, 0], commit.sum()

    @torch.no_grad()
    def encode(self, x: torch.Tensor) -> torch.Tensor:
        _, codes, _ = self.rvq(self.encoder(x)[:, None, :])
        return codes[:, 0]

    @torch.no_grad()
    def decode(self, codes: torch.Tensor) -> torch.Tensor:
        return self.decoder(self.rvq.get_output_from_indices(codes[:, None, :])[:, 0])
