# options_antmaze_cpu_heading.yml with smaller networks and the option networks compiled: a step 4.06-4.11x cheaper
# than the earlier paper-pi^L ant CPU step (options_antmaze_cpu as it was until 2026-12-21) on one core, where
# options_antmaze_cpu_heading is about 2.4x (benchmarks/RESULTS.md, "Speed of the offline step", three bench runs of
# 2026-12-24; 3.7-3.8x on 2026-12-22, before the posterior's numba loops and p~T's compiled pass):
# - pi^L: the same heading-frame network (yaw-free proprioception and option k's compass direction in the ant's frame,
#   fixed std 0.1, mean execution) at (64, 64) instead of (128, 128);
# - pi^C, beta and p~T at (32, 32) instead of (64, 64);
# - torch_compile: pi^L, pi^C, beta and p~T's network pass compiled for the step (seconds at the first step; eager
#   fallback).
# Measured on AntMaze large-diverse, 20k steps, offline seeds 0 and 1: MI(option; heading) 0.82 / 0.88 nats; with the
# "support+controller:0.1" availability and terminate_unavailable the random controller flips the ant in 0.10 / 0.13 of
# 30 episodes of 1000 steps, depth 7.8 / 8.7 cells; MPO over them on AntMazeTransfer: benchmarks/RESULTS.md,
# "AntMaze transfer".
#   sb3-mo2 train-options --config options_antmaze_cpu_heading_fast --save-path ant_options.pt
dataset: sb3_mo2/antmaze-large-diverse-v0
observation: ant  # the D4RL AntMaze state: achieved_goal (x, y) + observation[0:27] (proprioception)
method: mo2
total_steps: 20000
alpha: 0.2
m: auto
num_options: 4
batch_size: 32
seq_len: 100
learning_rate: 0.0003
transition_learning_rate: 0.0003
net_arch: [32, 32]
controller_component_size: 32
transition_net_arch: [32, 32]
low_level_net_arch: [64, 64]
low_level_torso: heading_frame
low_level_std: fixed
low_level_fixed_std: 0.1
execute_mean: true
heading_warm_start_steps: 1000
heading_weight: 1.0
heading_horizon: 25
heading_controller_weight: 1.0
heading_termination_weight: 1.0
pred_fraction: 0.25
n_components: 4
transition_dims: [0, 1]
sigma_min: 0.001
censored_targets: drop
likelihood: gaussian
eval_interval: 2000
n_eval_batches: 4
log_interval: 200
checkpoint_interval: 2000
checkpoint_dir: checkpoints/antmaze_cpu_heading_fast
tensorboard_log: runs/options_antmaze_cpu_heading_fast
device: cpu
torch_compile: true
seed: 0
