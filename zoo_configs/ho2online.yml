# rl-zoo3 hyperparameters for sb3_mo2's online HO2 (HO2Online, the MO2 paper's "HO2 scratch" baseline).
# Run with:  python -m sb3_mo2.zoo train --algo ho2online --env Pendulum-v1 --seed 0   (this file is the default
# --conf-file for --algo ho2online)
#
# HO2Online's defaults (docs/ho2_online.md lists each value and its source): B = 32 snippets of T = 10 steps per
# gradient step, K = 2 actions per option, one gradient step every 2 env steps, 5-step critic targets, a target copy
# every 25 gradient steps. Measured at these defaults (docs/ho2_online.md, benchmarks/RESULTS.md "HO2 from scratch at
# SAC's speed"): HO2Online("MlpPolicy", "Pendulum-v1", seed=0).learn(20_000) reaches a greedy return of -230 at 20k
# steps (above -400 from 16k), 9.5 minutes of CPU time.
Pendulum-v1:
  n_timesteps: !!float 2e4
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  learning_starts: 1000
  batch_size: 32
  trajectory_length: 10
  train_freq: 2
  gradient_steps: 1
  target_update_interval: 25
  n_steps: 5
  gamma: 0.99
  policy_kwargs: "dict(num_options=4, net_arch=[256, 256])"
