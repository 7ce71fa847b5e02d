"""Train AntMaze options on a GPU machine lent for minutes: collect in parallel, train for a wall-clock budget, bring back.

Made for a device that is lent briefly (this project's: 15 minutes in all, 10 a command) and starts bare:

1. **Data.** When ``--dataset`` is not under ``MINARI_DATASETS_PATH``, it is collected there with the project's ant
   collector in ``--shards`` parallel processes (one seed each, ``--collect-steps`` in all) and combined into one
   Minari dataset with ``minari.combine_datasets`` (about a minute for 1M steps on 16 cores).
2. **Training.** The config (default ``options_antmaze_paper``: batch 128, (256, 256) networks, 1e6 steps) is trained
   until ``--minutes`` of wall-clock time have passed or its ``total_steps`` are done, on ``--device`` (default
   ``auto``); ``--set key=value`` overrides any config setting (YAML values, e.g. ``--set low_level_torso=shared``).
   The trainer's checkpoint is written at the end (resumable exactly with ``sb3-mo2 train-options --resume``).
3. **Results.** ``--out`` receives ``options.pt``, ``trainer.pt`` (unless ``--no-checkpoint``: it is ~3x the options'
   size), ``metrics.json`` (the held-out metrics of ``sb3-mo2 evaluate-options``, steps done, steps per second, the
   device, the command).

On the device::

    python benchmarks/gpu_antmaze.py --out "$OUT" --minutes 8

Tested at a tiny size on the CPU (``tests/test_gpu_antmaze.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import yaml


def _collect_shard(args: tuple[str, int, int, dict[str, Any]]) -> str:
    dataset_id, steps, seed, kwargs = args
    from sb3_mo2.ant.collect import collect_antmaze_dataset

    collect_antmaze_dataset(dataset_id, n_steps=steps, seed=seed, progress_bar=False, overwrite=True, **kwargs)
    return dataset_id


def ensure_dataset(dataset_id: str, steps: int, shards: int, collect_kwargs: dict[str, Any] | None = None) -> float:
    """Collect ``dataset_id`` in ``shards`` parallel processes when it is not there yet.

    :return: seconds spent (0 when the dataset existed)
    """
    import minari

    if dataset_id in minari.list_local_datasets():
        return 0.0
    start = time.time()
    namespace, _, rest = dataset_id.rpartition("/")
    name, _, version = rest.rpartition("-")
    prefix = f"{namespace}/" if namespace else ""
    shard_ids = [f"{prefix}{name}-shard{k}-{version}" for k in range(shards)]
    per_shard = -(-steps // shards)
    jobs = [(shard_id, per_shard, 1000 + k, dict(collect_kwargs or {})) for k, shard_id in enumerate(shard_ids)]
    if shards == 1:
        _collect_shard((dataset_id, steps, 0, dict(collect_kwargs or {})))
        return time.time() - start
    with ProcessPoolExecutor(max_workers=shards) as pool:
        list(pool.map(_collect_shard, jobs))
    minari.combine_datasets([minari.load_dataset(shard_id) for shard_id in shard_ids], new_dataset_id=dataset_id)
    for shard_id in shard_ids:
        minari.delete_dataset(shard_id)
    return time.time() - start


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    """``key=value`` pairs as settings, the values read as YAML (``net_arch=[64,64]``, ``alpha=0.2``, ``device=cuda``)."""
    overrides = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set takes key=value, got {pair!r}")
        overrides[key.strip()] = yaml.safe_load(value)
    return overrides


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="folder for options.pt, trainer.pt, metrics.json")
    parser.add_argument("--config", default="options_antmaze_paper", help="option-training config (file or packaged name)")
    parser.add_argument("--set", dest="overrides", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides")
    parser.add_argument("--minutes", type=float, default=8.0, help="wall-clock budget of the training")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--dataset", default=None, help="Minari dataset id (default: the config's)")
    parser.add_argument("--collect-steps", type=int, default=1_000_000, help="steps to collect if the dataset is missing")
    parser.add_argument("--shards", type=int, default=os.cpu_count() or 1, help="parallel collection processes")
    parser.add_argument("--eval-batches", type=int, default=8, help="held-out batches of the final metrics")
    parser.add_argument("--no-checkpoint", action="store_true", help="do not bring back the trainer checkpoint")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = parser.parse_args(argv)

    import torch

    from sb3_mo2.offline.config import build_trainer, load_trainer_config
    from sb3_mo2.offline.metrics import evaluate_options

    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = load_trainer_config(args.config)
    overrides = parse_overrides(args.overrides)
    dataset_id = args.dataset or overrides.pop("dataset", None) or config["dataset"]
    collect_seconds = ensure_dataset(dataset_id, args.collect_steps, max(1, args.shards))
    settings = {
        **config,
        **overrides,
        "dataset": dataset_id,
        "device": args.device,
        "checkpoint_interval": None,
        "tensorboard_log": None,
        "verbose": 0,
    }
    trainer, total_steps = build_trainer(settings)
    total_steps = int(total_steps or 1_000_000)
    deadline = time.time() + 60.0 * args.minutes
    started = time.time()

    def until_deadline(_locals: dict[str, Any], _globals: dict[str, Any]) -> bool:
        return time.time() < deadline

    trainer.learn(total_steps, progress_bar=False, callback=until_deadline)
    train_seconds = time.time() - started
    trainer.save_options(out / "options.pt")
    if not args.no_checkpoint:
        trainer.save(out / "trainer.pt")
    metrics = evaluate_options(trainer.options, trainer.transition_model, trainer.dataset, n_val_batches=args.eval_batches)
    result = {
        "command": "python benchmarks/gpu_antmaze.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "config": args.config,
        "overrides": overrides,
        "dataset_id": dataset_id,
        "device": str(trainer.device),
        "device_name": torch.cuda.get_device_name(0) if trainer.device.type == "cuda" else "cpu",
        "num_steps": trainer.num_steps,
        "collect_seconds": round(collect_seconds, 1),
        "train_seconds": round(train_seconds, 1),
        "steps_per_second": round(trainer.num_steps / max(train_seconds, 1e-9), 2),
        "metrics": metrics,
    }
    (out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "metrics"}, indent=2))
    return result


if __name__ == "__main__":
    main()
