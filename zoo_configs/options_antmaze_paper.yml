# MO2 on AntMaze large-diverse, the paper's setting (appendix A-B, Table 2): batch 128, alpha 0.2, m 103.
# State: concat(achieved_goal, observation) = 29 dims (docs/design.md); p~T predicts the terminal xy.
dataset: sb3_mo2/antmaze-large-diverse-v0
observation: ant  # the D4RL AntMaze state: achieved_goal (x, y) + observation[0:27] (proprioception)
method: mo2
total_steps: 1000000
alpha: 0.2
m: 103                # paper value; for the xy target m auto = 11.98 bounds log p~T (103 ~ a 17-dim target)
num_options: 4
batch_size: 128
seq_len: 100
learning_rate: 0.0003
transition_learning_rate: 0.0003
net_arch: [256, 256]
controller_component_size: 128
transition_net_arch: [256, 256]
n_components: 4
transition_dims: [0, 1]
sigma_min: 0.001
censored_targets: drop
likelihood: auto      # pi^L: censored Gaussian when > 1% of the steps have an action at a bound (Maze2D: 82%), else the paper's Gaussian
eval_interval: 10000
log_interval: 1000
checkpoint_interval: 50000
checkpoint_dir: checkpoints/antmaze_paper
tensorboard_log: runs/options_antmaze_paper
device: auto
seed: 0
