# Loaded beside gea-suite's own benchmarks.yaml (same schema); ids gea/Corridor-<task>-v0.
version: 1
benchmarks:
  corridor:
    name: Corridor
    entry_point: gea_plugin_demo.corridor:CorridorEnv
    extra: dev
    category: Navigation
    generalisation: seeds
    render_size: 16
    episodes: 4
    max_steps: 20
    splits:
      train: [0, 1000]
      test: [1000, 2000]
    tasks:
      short: {}
      long: {}
suites:
  corridor-smoke:
    description: both corridor tasks, two episodes each
    split: test
    episodes: 2
    benchmarks:
      corridor: all
