# The AntMaze table, recipe R2: R1 (the paper's terminations and initiation, the pi^L label term only) with a learnt
# heading per option in place of the given compass directions: pi^L's heading-frame network takes each option's
# heading from a parameter initialised at a uniformly random angle (low_level_headings: learned). The label term
# still clones sector k's steps into option k, so the labels, not the initialisation, say where option k walks.
# MO2 and HO2, 3 offline seeds each. MPO over each set: antmaze_fair_r2_transfer.yml (R1's rules).
#   sb3-mo2 sweep antmaze_fair_r2_offline --max-concurrent 1 --results benchmarks/results/sweeps/antmaze_fair_r2_offline
name: antmaze_fair_r2_offline
kind: offline
base: options_antmaze_cpu_heading_fast
settings:
  heading_controller_weight: 0.0
  heading_termination_weight: 0.0
  low_level_headings: learned
grid:
  method: [mo2, ho2]
linked:
  method:
    ho2: {alpha: 0}
seeds: [0, 1, 2]
metric: bc
report_interval: 2000
evaluation: {n_exploration_episodes: 0}
resources: {cpu: 1, gpu: 0}
datasets:
  sb3_mo2/antmaze-large-diverse-v0: {collect: antmaze-large-diverse, steps: 1000000, seed: 0}
