# Four rooms: what MO2's alpha does to where options switch, beside fourrooms_methods' alpha 0.03: alpha 0.01 and 0.1,
# 2 offline seeds each, the CPU setting otherwise (options_fourrooms_cpu).
#   sb3-mo2 sweep fourrooms_alpha --max-concurrent 1 --results benchmarks/results/sweeps/fourrooms_alpha
name: fourrooms_alpha
kind: offline
base: options_fourrooms_cpu
settings:
  method: mo2
grid:
  alpha: [0.01, 0.1]
seeds: [0, 1]
metric: doorway_lift
mode: max
report_interval: 1000
resources: {cpu: 1, gpu: 0}
datasets:
  sb3_mo2/fourrooms-v0: {collect: fourrooms, steps: 200000, seed: 0}
