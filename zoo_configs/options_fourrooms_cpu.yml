# Four rooms (sb3_mo2/FourRooms-v0), the CPU setting: MO2 (alpha 0.03) over a categorical pi^L (3 actions), the option state
# x, y and the direction one-hot (observation: fourrooms), 4 options, B = 32 snippets of T = 100, (64, 64) networks.
#   sb3-mo2 collect fourrooms --steps 200000 --seed 0
#   sb3-mo2 train-options --config options_fourrooms_cpu --save-path fourrooms_mo2.pt
dataset: sb3_mo2/fourrooms-v0
observation: fourrooms
method: mo2
total_steps: 5000
alpha: 0.03  # at 0.2 (the maze setting) MO2 stops switching here: switch rate 0.000 at 2000 steps
m: auto
num_options: 4
batch_size: 32
seq_len: 100
learning_rate: 0.0003
transition_learning_rate: 0.0003
net_arch: [64, 64]
controller_component_size: 32
transition_net_arch: [64, 64]
n_components: 4
pred_fraction: 0.25  # O_pred on a quarter of the (b, t) of a batch: unbiased, and its exact sum over the 3 actions costs 3 p~T passes
sigma_min: 0.001
censored_targets: drop
eval_interval: 1000
n_eval_batches: 4
log_interval: 200
checkpoint_interval: 1000
checkpoint_dir: checkpoints/fourrooms_cpu
tensorboard_log: runs/options_fourrooms_cpu
device: cpu
seed: 0
