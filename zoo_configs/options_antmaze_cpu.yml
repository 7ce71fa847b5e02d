# MO2 on AntMaze large-diverse at CPU scale: the CPU Maze2D setting with the ant's 29-dim states and 8-dim actions.
# alpha 0.2 as in the paper; m auto (11.98 for the xy target: the paper's 103 belongs to its own, larger target).
dataset: sb3_mo2/antmaze-large-diverse-v0
observation: ant  # the D4RL AntMaze state: achieved_goal (x, y) + observation[0:27] (proprioception)
method: mo2
total_steps: 4000
alpha: 0.2
m: auto
num_options: 4
batch_size: 32
seq_len: 100
learning_rate: 0.0003
transition_learning_rate: 0.0003
net_arch: [128, 128]
controller_component_size: 64
transition_net_arch: [128, 128]
n_components: 4
transition_dims: [0, 1]
sigma_min: 0.001
censored_targets: drop
likelihood: auto      # pi^L: censored Gaussian when > 1% of the steps have an action at a bound (Maze2D: 82%), else the paper's Gaussian
eval_interval: 500
n_eval_batches: 4
log_interval: 100
checkpoint_interval: 1000
checkpoint_dir: checkpoints/antmaze_cpu
tensorboard_log: runs/options_antmaze_cpu
device: cpu
seed: 0
