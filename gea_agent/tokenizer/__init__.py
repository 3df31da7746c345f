"""The continuous multi-embodiment action tokenizer (residual VQ-VAE), as in the GEA paper."""

from gea_agent.tokenizer.config import CONFIGS, PAPER, SMALL, TINY, TokenizerConfig, get_config
from gea_agent.tokenizer.tokenizer import ActionStats, ActionTokenizer

__all__ = ["CONFIGS", "PAPER", "SMALL", "TINY", "ActionStats", "ActionTokenizer", "TokenizerConfig", "get_config"]
