# MO2 on Maze2D-large, the paper's setting (appendix A-B, Table 2). Sized for a GPU: 1e6 gradient steps of 256 x 100.
# HO2 (offline): method: ho2, alpha: 0.   HO2-lim (offline): method: ho2-lim, max_switches: 1 (paper sweep 1, 5, 10).
dataset: sb3_mo2/pointmaze-large-v0
observation: point  # the paper's Maze2D state: obs["observation"] = (x, y, vx, vy)
method: mo2
total_steps: 1000000
alpha: 1.0            # predictability weight (grid 0.1, 0.2, 0.4, 0.6, 0.8, 1.0)
m: 13                 # log p~T offset (paper value; "auto" = -(d/2) log(2 pi sigma_min^2) = 11.98 for d = 2)
num_options: 4
batch_size: 256
seq_len: 100
learning_rate: 0.0003             # pi^C, pi^L, beta
transition_learning_rate: 0.0003  # p~T
net_arch: [256, 256]
controller_component_size: 128
transition_net_arch: [256, 256]
n_components: 4
transition_dims: [0, 1]           # p~T predicts the terminal xy
sigma_min: 0.001
censored_targets: drop
likelihood: auto      # pi^L: censored Gaussian when > 1% of the steps have an action at a bound (Maze2D: 82%), else the paper's Gaussian
eval_interval: 10000
log_interval: 1000
checkpoint_interval: 50000
checkpoint_dir: checkpoints/pointmaze_paper
tensorboard_log: runs/options_pointmaze_paper
device: auto
seed: 0
