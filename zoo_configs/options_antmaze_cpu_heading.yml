# MO2 on AntMaze large-diverse at CPU scale, with the low-level settings beyond the paper that give options which walk
# and hold a heading (docs/antmaze_options.md; measurements in benchmarks/RESULTS.md, "AntMaze: options that walk, hold
# a heading and stay off the walls"):
# - pi^L: one (128, 128) network in each option's heading frame (the ant walker's own observation: yaw-free
#   proprioception and option k's compass direction 2 pi k / 4 in the ant's frame; it never sees x, y), fixed std 0.1
#   (the collector's action noise), executed with its mean action;
# - hindsight heading labels (the compass sector of the x, y displacement over the next 25 steps): 1000 warm-start
#   steps on them, then kept at weight 1 for pi^L, pi^C (which headings the data takes where: use OptionEnv's
#   availability "controller:0.2" with these options) and beta (fire where the data's heading changes);
# - pi^C, beta and p~T at (64, 64) on the full state, O_pred estimated on a quarter of the (b, t) of each batch.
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
net_arch: [64, 64]
controller_component_size: 32
transition_net_arch: [64, 64]
low_level_net_arch: [128, 128]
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
checkpoint_dir: checkpoints/antmaze_cpu_heading
tensorboard_log: runs/options_antmaze_cpu_heading
device: cpu
seed: 0
