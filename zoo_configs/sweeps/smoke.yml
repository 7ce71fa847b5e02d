# The smoke sweep (tests/test_sweeps_ray.py runs it): 4 offline trials of 30 gradient steps on a 20k-step dataset,
# MO2 at two alphas x two seeds, with tiny networks and a tiny final evaluation. The dataset is the test suite's; the
# sweep makes it where it is missing (datasets: below), so it runs in an empty folder on a fresh machine:
#   sb3-mo2 sweep smoke --out runs/sweeps/smoke
name: smoke
kind: offline
base: options_pointmaze_cpu
settings:
  dataset: sb3_mo2_test/pointmaze-tiny-v0
  method: mo2
  total_steps: 30
  seq_len: 20
  batch_size: 8
  net_arch: [16, 16]
  controller_component_size: 8
  transition_net_arch: [16, 16]
  eval_interval: 10
  n_eval_batches: 1
  log_interval: 10
grid:
  alpha: [0.2, 1.0]
seeds: [0, 1]
metric: switch_rate
mode: min
report_interval: 5
resources: {cpu: 1, gpu: 0}
evaluation:
  n_val_batches: 1
  batch_size: 8
  n_rollout_episodes: 1
  rollout_max_steps: 50
  n_exploration_episodes: 1
  exploration_max_steps: 50
  n_stall_resets: 1
# made where it is missing (a fresh machine), exactly as the test suite collects it
datasets:
  sb3_mo2_test/pointmaze-tiny-v0: {collect: pointmaze-large, steps: 20000, seed: 0, noise: 0.5}
