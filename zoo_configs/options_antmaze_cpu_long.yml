# MO2 on AntMaze large-diverse, CPU-long setting: the ant CPU setting (options_antmaze_cpu.yml) with 5x the gradient
# steps (20,000 at B = 32, T = 100, hidden (128, 128)): HO2 54 min, MO2 79 min on one core of the 2-core reference
# machine. Why 5x: plain Gaussian BC of the same size, given the walker's own heading command, keeps the ant upright
# (flip rate 0.05, as the walker) and reaches 0.60 of the goals only at 24k steps of 3,200 states; at 2-8k, the CPU
# setting's compute, it flips the ant in 65-80% of trips (benchmarks/ant_bc_gait.py; benchmarks/RESULTS.md, "AntMaze
# with the paper's pi^L"). Still ~2% of the paper's 1e6 steps at B = 128.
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
net_arch: [128, 128]
controller_component_size: 64
transition_net_arch: [128, 128]
n_components: 4
transition_dims: [0, 1]
sigma_min: 0.001
censored_targets: drop
likelihood: auto      # pi^L: censored Gaussian when > 1% of the steps have an action at a bound (Maze2D: 82%), else the paper's Gaussian
eval_interval: 2000
n_eval_batches: 4
log_interval: 100
checkpoint_interval: 1000
checkpoint_dir: checkpoints/antmaze_cpu_long
tensorboard_log: runs/options_antmaze_cpu_long
device: cpu
seed: 0
