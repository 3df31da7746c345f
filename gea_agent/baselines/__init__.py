"""Stable-Baselines3 baselines on the common interface: adapters, zoo-style training, leaderboard agent."""
