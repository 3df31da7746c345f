# DQN hyperparameters per benchmark (text-action domains), rl-baselines3-zoo style.
# gea-baselines keys: n_envs, n_timesteps, policy, frame_stack, render_size; the rest go to DQN.
babyai:
  default:
    n_envs: 1
    n_timesteps: 200000
    render_size: 56
    buffer_size: 50000
    learning_starts: 2000
    batch_size: 64
    learning_rate: 0.0001
    target_update_interval: 1000
    train_freq: 4
    exploration_fraction: 0.2
    exploration_final_eps: 0.05
