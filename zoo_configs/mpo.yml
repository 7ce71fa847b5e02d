# rl-zoo3 hyperparameters for sb3_mo2's categorical MPO.
# Run with:  python -m sb3_mo2.zoo train --env CartPole-v1 --seed 0   (this file is the default --conf-file)

# Sanity check on a plain env (no options; the replay buffer falls back to gamma for every transition).
# DQN-like schedule (rl-zoo3's tuned DQN: bursts of 128 updates every 256 steps, batch 64, (256, 256) ReLU, a hard
# target copy per burst) with MPO's E-step and trust region loosened (epsilon 0.5, epsilon_kl 0.1) so that the
# policy becomes decisive: with the defaults (0.1, 0.01) its argmax kept drifting in near-tie states and the
# deterministic return oscillated between ~200 and 500. lin_ decays both learning rates to 0.
# Measured: 20 deterministic episodes -> mean 500 for seeds 0, 1 and 2, ~130 s each (benchmarks/RESULTS.md, "Speed of
# MPO and OptionEnv").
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
# working directory), "pretrained:<name>" for the options shipped with the package (pointmaze_mo2, pointmaze_ho2,
# pointmaze_ho2-lim, antmaze_mo2, antmaze_ho2, antmaze_ho2-lim, and the heading sets antmaze_mo2_heading,
# antmaze_mo2_heading_fast, antmaze_ho2_heading, antmaze_ho2-lim_heading; sb3_mo2/options/pretrained/README.md) or
# "scripted:corridor" for the hand-made corridor options (sb3_mo2/options/corridor.py: the reference upper bound of
# ideal bottleneck options). For learnt options add to the OptionEnv kwargs `availability: continuation` (options whose
# termination would fire at once, beta(s, o) >= 0.5, are masked; sb3_mo2/options/availability.py),
# and `stall_termination: [50, 0.05]` (an execution that moves < 5 cm in 50 steps ends): the best measured so far with
# the packaged point options. With the paper's trust region (epsilon 1 / epsilon_kl 1) the controllers were unstable
# (mean greedy success over the last 5 evaluations at 800 steps, 3 seeds each: MO2 0.13 +- 0.07, HO2-lim 0.27 +- 0.05,
# HO2 0.08 +- 0.06; 2026-12-17); with this entry's 0.1 / 0.01 see the trust-region note below. Learnt options need more
# decisions than the corridor ones: `-n 60000` for MO2's.
# `decision_cost: 0.01` (a deliberation cost per execution) made no measurable difference for MO2 (0.15 +- 0.05;
# benchmarks/RESULTS.md, "What makes MPO learn on the transfer mazes").
#
# What makes MPO learn here (benchmarks/RESULTS.md, "What makes MPO learn on the transfer mazes";
# benchmarks/transfer_experiment.py):
# - option availability: the corridor options define available(state) (no wall ahead); MPO masks unavailable options
#   in acting, the E-step and V(s'). Without the mask the controller collapses onto options that end after 1-2 steps.
# - gamma 0.999 per primitive step: at 0.99 the goal is worth gamma^~470 ~ 0.009 from the spawn, the size of the
#   critic's noise, and greedy evaluations flipped between 100% and 0%.
# - a 5000-step training time limit (env_kwargs below) with 5000 uniformly random decisions first: a random controller
#   over the corridor options reaches G in ~0% of 800-step episodes but ~30% of 5000-step ones. rl-zoo3 evaluates
#   with the same env_kwargs unless told otherwise: pass `--eval-env-kwargs max_episode_steps:800` (point) /
#   `max_episode_steps:1000` (ant) to evaluate at the task's registered limit.
# Measured with these entries' settings (benchmarks/transfer_experiment.py; benchmarks/RESULTS.md, "What makes MPO
# learn on the transfer mazes"): PointMazeTransfer, 30k decisions: greedy and sampled success 1.00 at every evaluation
# from 7.5k decisions on, seeds 0-2, ~5 min a run; AntMazeTransfer over scripted:corridor (max_option_steps 300,
# epsilon 1 / epsilon_kl 1), 20k decisions: greedy 0.75-1.00 over the last 5 evaluations, seeds 0-1, 30-40 min a run
# (the entry's own settings: the support-rule note below). With the packaged learnt options (pretrained:*) and the
# additions above, greedy success at 800 steps stays at 0-0.5 (PointMazeTransfer); their greedy routes take a median of
# 800-2900 steps (with the paper's trust region; see the trust-region note below).
# The paper's "data-grad ratio" (5000 Maze2D, 50 AntMaze, swept over [50, 500, 5000]) is MPO's `data_grad_ratio`
# (option decisions per gradient step; here 1, i.e. train_freq 1, gradient_steps 1).
# The trust region (2026-12-18): the paper's epsilon 1 / epsilon_kl 1 comes with data-grad ratios of 50-5000 decisions
# per gradient step; at one gradient step per decision it lets the policy become an argmax of the critic's latest Q
# within a few target periods, and over the learnt options the greedy evaluations flipped between 0.3-0.7 and 0.
# MPO's defaults (acme's), epsilon 0.1 / epsilon_kl 0.01, move the policy by at most 0.01 nats per target period.
# PointMazeTransfer, learnt options as above, mean greedy success over the last 5 evaluations (3 seeds each), 1 / 1
# -> 0.1 / 0.01: MO2 0.13 +- 0.07 -> 0.41 +- 0.15, HO2 0.08 +- 0.06 -> 0.25 +- 0.17, HO2-lim 0.27 +- 0.05 -> 0.41 +- 0.21;
# with MO2's options and 60k decisions (~800k primitive steps): 0.97 +- 0.02, median greedy routes 456-592 steps;
# the corridor options stay at 1.00 at every evaluation from 7.5k decisions on (3 seeds). The point entry uses it.
# MDP value learning instead of semi-MDP: add `value_learning: mdp` (with these settings it reached G at 1 of the 102
# greedy evaluations of 9 runs over the corridor and the learnt options: HO2-lim's, 0.2 once; with epsilon 0.1 /
# epsilon_kl 0.01, 0 at every evaluation over MO2's, HO2's and HO2-lim's options, 2 seeds each, 2026-12-18).
# AntMazeTransfer with the packaged learnt options (pretrained:antmaze_*) earns nothing: they flip the ant over in
# two thirds of 1000-step random-controller episodes (it almost never gets up); with MO2's and a FlipTermination
# training env (sb3_mo2.FlipTermination, wrapped inside OptionEnv) 872 of 873 training episodes ended in a flip.
# Before the support rule (2026-12-21): MO2 with a heading-frame pi^L and hindsight heading labels
# (options_antmaze_cpu_heading.yml, pretrained:antmaze_mo2_heading) walks and holds a heading; with availability
# controller:0.1, terminate_unavailable, max_option_steps 100, epsilon 0.1 / epsilon_kl 0.01 and flip termination in
# training, 20k decisions: 29-31% of the training episodes reach G, greedy success 0.22 / 0.16 over the last 5
# evaluations (seeds 0 / 1); ~70% of training episodes still end in a flip at a wall.
# With the support rule (the AntMaze entry below, 2026-12-21): the same options with availability
# "support+controller:0.1" (an option may run only while the point 1.5 m ahead along its heading lies where the offline
# data went, sb3_mo2/options/support.py, and pi^C gives it >= 0.1) and terminate_unavailable: the random controller
# flips the ant in 0.03-0.07 of 1000-step episodes (0.40 before); MPO, 20k decisions: greedy success 0.48 / 0.46 over
# the last 5 evaluations (seeds 0 / 1), 67-70% of training episodes reach G, ~50 min a run on one core
# (benchmarks/RESULTS.md, "AntMaze transfer"); HO2's options with the same settings (pretrained:antmaze_ho2_heading):
# 0.64 / 0.50, HO2-lim's (antmaze_ho2-lim_heading): 0.58 / 0.74; the second MO2 offline seed's options: 0.22 / 0.02. So
# these settings, not O_pred, make the difference on AntMaze at CPU scale (the paper's pi^L sets earn nothing either
# way). FlipTermination (listed first, so it wraps the maze inside OptionEnv) ends an episode whose ant lies on its
# back; it also wraps rl-zoo3's evaluation env, where a flipped ant scores 0 either way.
# The fast set (2026-12-22): pretrained:antmaze_mo2_heading_fast (options_antmaze_cpu_heading_fast: pi^L (64, 64), pi^C
# / beta / p~T (32, 32), compiled; an offline step 3.7-3.8x cheaper then, 4.1x since 2026-12-24) with these settings:
# greedy 0.36 / 0.34 (seeds 0 / 1), and 0.48 / 0.42 over its other offline seed's options; 21-25 min a run here.
# The scripted corridor options (options: scripted:corridor, max_option_steps: 300, epsilon 1 / epsilon_kl 1, no
# availability or FlipTermination) reach 0.75-1.00 greedy over the last 5 evaluations (seeds 0-1, 30-40 min a run): the
# upper bound of ideal corridor options.
sb3_mo2/PointMazeTransfer-v0:
  n_timesteps: !!float 3e4
  policy: 'MlpPolicy'
  env_kwargs:
    max_episode_steps: 5000         # training time limit (the task's own is 800)
  env_wrapper:
    - sb3_mo2.envs.option_env.OptionEnv:
        options: scripted:corridor  # or pretrained:pointmaze_mo2 (+ availability: controller), or an options file
        gamma: 0.999
        max_option_steps: 100
  learning_rate: !!float 1e-4       # pi^C learning rate (paper)
  critic_learning_rate: !!float 1e-4  # Q learning rate (paper)
  buffer_size: 1000000
  learning_starts: 5000
  batch_size: 256                   # paper
  gamma: 0.999
  epsilon: 0.1                      # paper: 1 (see the trust-region note above)
  epsilon_kl: 0.01                  # paper: 1
  target_update_interval: 100
  train_freq: 1
  gradient_steps: 1
  value_learning: smdp
  policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ELU)"

sb3_mo2/AntMazeTransfer-v0:
  n_timesteps: !!float 2e4
  policy: 'MlpPolicy'
  env_kwargs:
    max_episode_steps: 5000         # training time limit (the task's own is 1000)
  env_wrapper:
    - sb3_mo2.ant.FlipTermination   # an episode ends when the ant flips (no kwargs)
    - sb3_mo2.envs.option_env.OptionEnv:
        options: pretrained:antmaze_mo2_heading  # learnt MO2 options; scripted:corridor for the corridor walker
        gamma: 0.999
        max_option_steps: 100
        availability: support+controller:0.1
        terminate_unavailable: true
  learning_rate: !!float 1e-4
  critic_learning_rate: !!float 1e-4
  buffer_size: 1000000
  learning_starts: 5000
  batch_size: 256
  gamma: 0.999
  epsilon: 0.1                      # paper: 1 (see the trust-region note above)
  epsilon_kl: 0.01                  # paper: 1
  target_update_interval: 100
  train_freq: 1
  gradient_steps: 1
  value_learning: smdp
  policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ELU)"
