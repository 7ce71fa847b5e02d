# Four rooms: what the number of options does, beside fourrooms_methods' 4: MO2 (alpha 0.03) and HO2 with 2 and 8
# options, 2 offline seeds each, the CPU setting otherwise (options_fourrooms_cpu).
#   sb3-mo2 sweep fourrooms_num_options --max-concurrent 1 --results benchmarks/results/sweeps/fourrooms_num_options
name: fourrooms_num_options
kind: offline
base: options_fourrooms_cpu
grid:
  method: [mo2, ho2]
  num_options: [2, 8]
linked:
  method:
    ho2: {alpha: 0}
seeds: [0, 1]
metric: doorway_lift
mode: max
report_interval: 1000
resources: {cpu: 1, gpu: 0}
datasets:
  sb3_mo2/fourrooms-v0: {collect: fourrooms, steps: 200000, seed: 0}
