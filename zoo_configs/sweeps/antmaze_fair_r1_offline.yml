# The AntMaze table, recipe R1 (the paper's terminations and initiation): R0's heading-frame pi^L and its pi^L label
# term only; no label terms on pi^C or beta, so the controller and the terminations are learnt by the method's own
# objective (O_bc, plus O_pred for MO2). MO2, HO2 and HO2-lim, 3 offline seeds each. MPO over each set:
# antmaze_fair_r1_transfer.yml (every option available everywhere; an execution ends when beta fires, at the
# 100-step cap or when the ant flips).
#   sb3-mo2 sweep antmaze_fair_r1_offline --max-concurrent 1 --results benchmarks/results/sweeps/antmaze_fair_r1_offline
name: antmaze_fair_r1_offline
kind: offline
base: options_antmaze_cpu_heading_fast
settings:
  heading_controller_weight: 0.0
  heading_termination_weight: 0.0
grid:
  method: [mo2, ho2, ho2-lim]
linked:
  method:
    ho2: {alpha: 0}
    ho2-lim: {alpha: 0}
seeds: [0, 1, 2]
metric: bc
report_interval: 2000
evaluation: {n_exploration_episodes: 0}
resources: {cpu: 1, gpu: 0}
datasets:
  sb3_mo2/antmaze-large-diverse-v0: {collect: antmaze-large-diverse, steps: 1000000, seed: 0}
