# rl-zoo3 hyperparameters for sb3_mo2's categorical MPO.
# Run with:  python -m sb3_mo2.zoo train --env CartPole-v1 --seed 0   (this file is the default --conf-file)

# Sanity check on a plain env (no options; the replay buffer falls back to gamma for every transition).
# DQN-like schedule (rl-zoo3's tuned DQN: bursts of 128 updates every 256 steps, batch 64, (256, 256) ReLU, a hard
# target copy per burst) with MPO's E-step and trust region loosened (epsilon 0.5, epsilon_kl 0.1) so that the
# policy becomes decisive: with the defaults (0.1, 0.01) its argmax kept drifting in near-tie states and the
# deterministic return oscillated between ~200 and 500. lin_ decays both learning rates to 0.
# Measured: 20 deterministic episodes -> mean 500 for seeds 0, 1 and 2, ~130 s each (see benchmarks/RESULTS.md).
CartPole-v1:
  n_timesteps: !!float 5e4
  policy: 'MlpPolicy'
  learning_rate: lin_2e-3
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 64
  gamma: 0.99
  tau: 1.0
  target_update_interval: 128
  train_freq: 256
  gradient_steps: 128
  critic_loss: huber
  epsilon: 0.5
  epsilon_kl: 0.1
  policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ReLU)"

# Transfer (paper appendix B.2, table "Online Transfer Learning Setup"): a new categorical controller over frozen
# options. `options` is an options file saved by `OptionPolicy.save` / the offline trainer (a path relative to the
# working directory) or "pretrained:<name>" for the options shipped with the package: pointmaze_mo2, pointmaze_ho2,
# pointmaze_ho2-lim, antmaze_mo2, antmaze_ho2, antmaze_ho2-lim (CPU-scale offline runs, see
# sb3_mo2/options/pretrained/README.md).
# The paper's "data-grad ratio" (5000 Maze2D, 50 AntMaze) belongs to its asynchronous actor/learner setup; here the
# ratio of option-level env steps to gradient steps is train_freq / gradient_steps (1 below).
# MDP value learning instead of semi-MDP: add `value_learning: mdp`.
sb3_mo2/PointMazeTransfer-v0:
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  env_wrapper:
    - sb3_mo2.envs.option_env.OptionEnv:
        options: pretrained:pointmaze_mo2   # packaged MO2 options (sb3_mo2/options/pretrained/README.md)
        gamma: 0.99
        max_option_steps: 100
  learning_rate: !!float 1e-4       # pi^C learning rate (paper)
  critic_learning_rate: !!float 1e-4  # Q learning rate (paper)
  buffer_size: 1000000
  learning_starts: 1000
  batch_size: 256                   # paper
  gamma: 0.99
  epsilon: 1.0                      # paper
  epsilon_kl: 1.0                   # paper
  target_update_interval: 100
  train_freq: 1
  gradient_steps: 1
  value_learning: smdp
  policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ELU)"

sb3_mo2/AntMazeTransfer-v0:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  env_wrapper:
    - sb3_mo2.envs.option_env.OptionEnv:
        options: pretrained:antmaze_mo2     # packaged MO2 options (sb3_mo2/options/pretrained/README.md)
        gamma: 0.99
        max_option_steps: 100
  learning_rate: !!float 1e-4
  critic_learning_rate: !!float 1e-4
  buffer_size: 1000000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  epsilon: 1.0
  epsilon_kl: 1.0
  target_update_interval: 100
  train_freq: 1
  gradient_steps: 1
  value_learning: smdp
  policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ELU)"
