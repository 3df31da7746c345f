"""The GEA agent: a LLaVA-OneVision MLLM with the multi-embodiment action vocabulary (paper, "GEA Architecture").

- :mod:`~gea_agent.mllm.config`: backbone sizes (``test``, ``tiny``, ``llava-ov-0.5b``)
- :mod:`~gea_agent.mllm.text`: the offline byte-level BPE text tokenizer
- :mod:`~gea_agent.mllm.prompt`: the paper's prompt and the interleaved frame/action sequence with loss masks
- :mod:`~gea_agent.mllm.model`: :class:`GEAModel` (build, load, save, action-token loss)
- :mod:`~gea_agent.mllm.policy`: :class:`GEAPolicy`, batched constrained decoding with a KV cache
- :mod:`~gea_agent.mllm.sft`: ``gea-sft``, stage-1 supervised finetuning
- :mod:`~gea_agent.mllm.agent`: ``--agent gea:PATH`` for the leaderboard
"""

from gea_agent.mllm.model import GEAConfig, GEAModel
from gea_agent.mllm.policy import GEAPolicy

__all__ = ["GEAConfig", "GEAModel", "GEAPolicy"]
