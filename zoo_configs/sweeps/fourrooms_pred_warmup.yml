# Four rooms: MO2 whose O_pred waits until the options have formed (pred_warmup_steps: the first 1500 of 5000 steps are
# HO2's O_bc alone, beyond the paper), at alpha 0.03 and 0.1, 2 offline seeds each: does compression that starts from
# formed options put the switches at the doorways? The CPU setting otherwise (options_fourrooms_cpu).
#   sb3-mo2 sweep fourrooms_pred_warmup --max-concurrent 1 --results benchmarks/results/sweeps/fourrooms_pred_warmup
name: fourrooms_pred_warmup
kind: offline
base: options_fourrooms_cpu
settings:
  method: mo2
  pred_warmup_steps: 1500
grid:
  alpha: [0.03, 0.1]
seeds: [0, 1]
metric: doorway_lift
mode: max
report_interval: 1000
resources: {cpu: 1, gpu: 0}
datasets:
  sb3_mo2/fourrooms-v0: {collect: fourrooms, steps: 200000, seed: 0}
