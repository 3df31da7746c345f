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
# SAC experts on dm-control's privileged state (`--observation state`), which then label pixel
# episodes (gea-collect --expert sb3:DIR). Frames are still rendered every step, so they are kept
# tiny: the policy never reads them. Budgets are what this 2-core CPU affords (docs/baselines.md).
dmc-state:
  default:
    n_envs: 1
    n_timesteps: 100000
    render_size: 16
    buffer_size: 300000
    learning_starts: 5000
    batch_size: 256
    learning_rate: 0.0003
    gamma: 0.99
    tau: 0.005
    train_freq: 1
    gradient_steps: 1
    policy_kwargs: {net_arch: [256, 256]}
