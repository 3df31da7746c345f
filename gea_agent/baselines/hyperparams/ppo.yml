# PPO hyperparameters per benchmark, in the spirit of rl-baselines3-zoo.
# `default` applies to every task of the benchmark; a task name overrides it.
# Keys consumed by gea-baselines (the rest go to stable_baselines3.PPO):
#   n_envs, n_timesteps, policy (default: CnnPolicy, or MultiInputPolicy with instructions),
#   frame_stack, render_size (the image size the policy sees; the env renders at it).
babyai:
  default:
    n_envs: 8
    n_timesteps: 200000
    render_size: 56         # 7 px a tile on the 8x8 single-room levels
    n_steps: 128
    batch_size: 256
    n_epochs: 4
    learning_rate: 0.00025
    gamma: 0.99
    gae_lambda: 0.95
    ent_coef: 0.01
    clip_range: 0.2
    # 7x7 stride-7 patches = one embedding per grid cell at 56 px, layer-normed (networks.PatchCNN;
    # docs/baselines.md: the configuration measured to learn GoToRedBallNoDists in 1M steps)
    policy_kwargs: {features_extractor: patch_cnn, features_extractor_kwargs: {patch: 7, features_dim: 128, layer_norm: true}}
metaworld:
  default:
    n_envs: 4
    n_timesteps: 1000000
    render_size: 64
    n_steps: 256
    batch_size: 256
    n_epochs: 10
    learning_rate: 0.0003
    gamma: 0.99
    ent_coef: 0.0
procgen:
  # The Procgen paper's PPO (Cobbe et al. 2020: gamma 0.999, lr 5e-4, 3 epochs, 256-step rollouts,
  # entropy 0.01) scaled down from 64 envs to what 2 CPU cores run; SB3's NatureCNN on 64x64.
  default:
    n_envs: 8
    n_timesteps: 500000
    render_size: 64
    n_steps: 256
    batch_size: 512
    n_epochs: 3
    learning_rate: 0.0005
    gamma: 0.999
    gae_lambda: 0.95
    ent_coef: 0.01
    clip_range: 0.2
atari:
  # rl-baselines3-zoo's Atari PPO; the env already repeats actions 4 frames and max-pools (Dopamine
  # preprocessing, gea_envs/domains/atari.py), so only the 4-frame stack is added here.
  default:
    n_envs: 8
    n_timesteps: 1000000
    render_size: 84
    frame_stack: 4
    n_steps: 128
    batch_size: 256
    n_epochs: 4
    learning_rate: 0.00025
    clip_range: 0.1
    vf_coef: 0.5
    ent_coef: 0.01
