# The paper's alpha grid (MO2, alpha 0.1-1.0) on Maze2D-large at the CPU setting (options_pointmaze_cpu: B = 32,
# (128, 128), 4000 gradient steps), 3 seeds: 18 trials. One trial took 11-46 min on one core of a 2-core machine beside
# other jobs (benchmarks/RESULTS_HISTORY.md, 2026-12-21, "The alpha and N sweeps on Maze2D"); the final metrics are
# those of benchmarks/offline_experiment.py run (16 held-out batches of 64, 4 CE rollouts, seed 0), so the rows compare
# with the hand-run mo2_a<alpha> points there. All 18 trials: benchmarks/RESULTS.md, "Sweeps: the alpha and N grids"
# (10 trials in 54.5 min, two at a time, on an otherwise idle 2-core machine).
#   sb3-mo2 collect pointmaze-large --steps 1000000 --seed 0
#   sb3-mo2 sweep pointmaze_alpha_cpu --max-concurrent 2
#   sb3-mo2 sweep summarise runs/sweeps/pointmaze_alpha_cpu --results benchmarks/results/sweeps/pointmaze_alpha_cpu
name: pointmaze_alpha_cpu
kind: offline
base: options_pointmaze_cpu
settings:
  method: mo2
grid:
  alpha: [0.1, 0.2, 0.4, 0.6, 0.8, 1.0]
seeds: [0, 1, 2]
metric: switch_rate
mode: min
report_interval: 500
resources: {cpu: 1, gpu: 0}
