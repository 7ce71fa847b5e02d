# MO2 on Maze2D-large at CPU scale (calibration runs, benchmarks/RESULTS.md): B = 32, T = 100, hidden (128, 128), 4000 steps.
# alpha = 1.0 over-compresses at this compute (switch rate ~0.01, lower BC); alpha = 0.2 reaches the paper's rate.
# Measured with this file (likelihood auto -> censored) on the 1M-step dataset (noise 0.5, seed 0), one shared CPU core,
# held-out snippets, mean over seeds (2026-12-17; benchmarks/RESULTS_HISTORY.md, "Options that travel"; all three
# methods at 3 seeds: benchmarks/RESULTS.md, "Maze2D: switch rates and imitation of MO2 / HO2 / HO2-lim"):
#   HO2 (method: ho2, seeds 0-1):      switch rate 0.265, turn lift 0.80   (24 min)
#   HO2-lim (ho2-lim, N 1, seeds 0-1): switch rate 0.018, turn lift 1.24   (27 min)
#   MO2 (alpha 0.2, seeds 0-2):        switch rate 0.029, turn lift 0.73   (38 min)
# (paper, Table 1a: HO2 0.48, HO2-lim 0.15, MO2 0.03). The paper also sweeps HO2-lim's max_switches over 1, 5, 10.
dataset: sb3_mo2/pointmaze-large-v0
observation: point  # the paper's Maze2D state: obs["observation"] = (x, y, vx, vy)
method: mo2
total_steps: 4000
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
eval_interval: 500
n_eval_batches: 4
log_interval: 100
checkpoint_interval: 1000
checkpoint_dir: checkpoints/pointmaze_cpu
tensorboard_log: runs/options_pointmaze_cpu
device: cpu
seed: 0
