# HO2-lim's switch cap N over {1, 5, 10} (the paper's sweep; its best N is 1) on Maze2D-large at the CPU setting,
# 3 seeds: 9 trials (compare: benchmarks/RESULTS.md, "Sweeps: the alpha and N grids", and the
# ho2-lim_N<N> rows of benchmarks/RESULTS_HISTORY.md).
#   sb3-mo2 sweep pointmaze_ho2lim_n_cpu --max-concurrent 2
name: pointmaze_ho2lim_n_cpu
kind: offline
base: options_pointmaze_cpu
settings:
  method: ho2-lim
  alpha: 0
grid:
  max_switches: [1, 5, 10]
seeds: [0, 1, 2]
metric: switch_rate
mode: min
report_interval: 500
resources: {cpu: 1, gpu: 0}
