"""The GEA agent (multi-embodiment action tokenizer, MLLM policy, SFT and online RL)."""
