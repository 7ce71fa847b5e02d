# Ant walker: SAC on the directional walking task (sb3_mo2.ant.walker_env.AntDirectionEnv).
#   python -m sb3_mo2.ant.train_walker --config zoo_configs/ant_walker.yml --run-dir ant_walker_run
# Re-running the same command resumes from the latest checkpoint in the run directory.

seed: 0
device: cpu
total_timesteps: 1000000
checkpoint_freq: 20000      # atomic checkpoint (model + replay buffer + step + RNG) every N env steps
keep_checkpoints: 2         # older checkpoints are deleted
export_freq: 50000          # also write <run-dir>/exports/walker_step{N}.pt every N env steps

env:
  direction_resample_steps: 100   # a new uniformly random direction every 100 steps (5 s)
  max_episode_steps: 1000         # as AntMaze_Large_Diverse_GR-v5
  healthy_reward: 1.0             # Ant-v5 default
  ctrl_cost_weight: 0.5           # Ant-v5 default
  healthy_z_range: [0.2, 1.0]     # Ant-v5 default
  min_up_z: 0.0                   # torso tilted past horizontal = fallen
  reset_noise_scale: 0.1          # Ant-v5 default (AntMaze uses 0.0: a subset of these starts)

# rl-zoo3 hyperparams/sac.yml, Ant-v4 entry (= mujoco defaults: SB3 SAC defaults, learning_starts 10000)
sac:
  learning_rate: 3.0e-4
  buffer_size: 1000000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch: [256, 256]
