# The AntMaze table, recipe R0 (the packaged heading recipe, options_antmaze_cpu_heading_fast): heading-frame pi^L
# (a fixed compass direction per option), the three hindsight label terms (pi^L, pi^C, beta) at weight 1, 20k steps.
# MO2, HO2 and HO2-lim, 3 offline seeds each: 9 trials of 15-20 min on one core. MPO over each set:
# antmaze_fair_r0_transfer.yml (support rule and terminate_unavailable on).
#   sb3-mo2 collect antmaze-large-diverse --steps 1000000 --seed 0
#   sb3-mo2 sweep antmaze_fair_r0_offline --max-concurrent 1 --results benchmarks/results/sweeps/antmaze_fair_r0_offline
name: antmaze_fair_r0_offline
kind: offline
base: options_antmaze_cpu_heading_fast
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
