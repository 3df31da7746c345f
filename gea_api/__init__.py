"""The neutral layer of GEA Suite, between the environments and everything that uses them.

Layers (enforced by import-linter, ``make lint``): ``gea_envs`` <- ``gea_api`` <- (``gea_agent`` |
``leaderboard``). The agents and the harness never import each other; what both need lives here:

- :mod:`gea_api.agents`: the agent protocol, ``make_agent`` and the agent registry (built-in
  schemes and third-party plugins both come through the ``gea_suite.agents`` entry-point group)
- :mod:`gea_api.seeding`: the per-episode seed every tool derives from a run seed
- :mod:`gea_api.pool`: the worker pool (spawned processes, restart, env cache) that runs the
  leaderboard's episodes and ``gea-collect``'s expert attempts
- :mod:`gea_api.provenance`: what a resumable run or dataset records (commit, package versions)
  and how a rerun checks it is the same (its resume identity)
"""
