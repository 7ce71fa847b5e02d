# Four rooms: MO2, HO2 and HO2-lim at the CPU setting (options_fourrooms_cpu: categorical pi^L, 4 options, B = 32,
# T = 100, (64, 64) networks, 5000 gradient steps), 3 offline seeds each: 9 trials. The final evaluation measures the
# doorway lift on held-out data (doorway_lift) and the random-controller depth on sb3_mo2/FourRoomsTransfer-v0;
# benchmarks/fourrooms_experiment.py adds the lift in execution and the transfer runs.
#   sb3-mo2 collect fourrooms --steps 200000 --seed 0
#   sb3-mo2 sweep fourrooms_methods --max-concurrent 1 --results benchmarks/results/sweeps/fourrooms_methods
name: fourrooms_methods
kind: offline
base: options_fourrooms_cpu
grid:
  method: [mo2, ho2, ho2-lim]
linked:
  method:
    ho2: {alpha: 0}
    ho2-lim: {alpha: 0}
seeds: [0, 1, 2]
metric: doorway_lift
mode: max
report_interval: 1000
resources: {cpu: 1, gpu: 0}
datasets:
  sb3_mo2/fourrooms-v0: {collect: fourrooms, steps: 200000, seed: 0}
