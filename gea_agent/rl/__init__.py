"""GEA stage 2: online PPO (+ optional joint SFT) with LoRA, PopArt and constrained decoding (``gea-rl``).

* :mod:`gea_agent.rl.ppo` -- GAE, the clipped PPO loss, normalised entropy, constrained token statistics.
* :mod:`gea_agent.rl.popart` -- per-task PopArt return normalisation that preserves the critic's outputs.
* :mod:`gea_agent.rl.actor` -- the LoRA-wrapped GEA model as actor, the value MLP, prefix-KV-cached rollouts
  and the teacher-forced scoring of stored actions under the same constraints.
* :mod:`gea_agent.rl.envs` -- the env pool (in process or worker processes) and the episode records that
  a resume replays (an env's reset seed and its actions since).
* :mod:`gea_agent.rl.train` -- the trainer, top to bottom (``gea-rl``).
"""
