# SAC hyperparameters per benchmark (continuous actions), rl-baselines3-zoo style.
# gea-baselines keys: n_envs, n_timesteps, policy, frame_stack, render_size; the rest go to SAC.
metaworld:
  default:
    n_envs: 1
    n_timesteps: 500000
    render_size: 64
    buffer_size: 100000     # 64x64x3 uint8 images: ~2.5 GB of replay at 100k
    learning_starts: 1000
    batch_size: 256
    learning_rate: 0.0003
    train_freq: 1
    gradient_steps: 1
    optimize_memory_usage: false
