"""GEA Suite leaderboard: run any agent on the zero-shot splits of benchmarks.yaml."""
