# MO2 on Maze2D-large, CPU-long setting: the CPU setting (options_pointmaze_cpu.yml) with 3x the gradient steps
# (12,000 at B = 32, T = 100, hidden (128, 128)), about 45-60 CPU-minutes a run on one core of this project's 2-core
# reference machine (4.5 steps/s alone, benchmarks/bench_offline.py --settings cpu). Still ~0.15% of the paper's
# 1e6 steps at B = 256. Measured: benchmarks/RESULTS.md, "Junction lift: the terminations are not at the junctions".
dataset: sb3_mo2/pointmaze-large-v0
observation: point  # the paper's Maze2D state: obs["observation"] = (x, y, vx, vy)
method: mo2
total_steps: 12000
alpha: 0.2
m: auto               # 11.98: log p~T - m <= 0 exactly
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
eval_interval: 1000
n_eval_batches: 4
log_interval: 100
checkpoint_interval: 1000
checkpoint_dir: checkpoints/pointmaze_cpu_long
tensorboard_log: runs/options_pointmaze_cpu_long
device: cpu
seed: 0
