"""What do learnt options encode: where the agent is, or which way it is going?

On held-out snippets of the options' dataset, each step is given the option that HO2's filtered posterior
``q(o_t | h_t, a_t) ∝ pi^H(o_t | h_t) pi^L(a_t | s_t, o_t)`` ranks first. Then, in nats:

- ``mi_cell``: the mutual information between that option and the maze cell of s_t;
- ``mi_heading``: between the option and the heading, the compass direction of the displacement over the next
  ``--horizon`` steps (N / E / S / W by its larger axis, or "still" below 5 cm), bounded by ``heading_entropy``;
- ``mi_cell_heading``: between the option and the pair (cell, heading);
- ``option_entropy``, ``heading_entropy`` and the option usage shares.

Corridor-following (bottleneck) options, such as the scripted corridor options, are heading skills: ``mi_heading``
close to ``heading_entropy`` and little more from the cell. Options that split the maze into regions, each option
doing everything inside its own, have ``mi_cell`` high and ``mi_heading`` low. Measured values and how they relate to
exploration depth: benchmarks/RESULTS.md, "What the learnt options encode". Plug-in estimates over ``--batches x 64``
snippets of 100 steps (about 46k steps for 8 batches); with ~100 cells the plug-in bias of ``mi_cell`` is about
0.003 nats. The held-out split is the one of the options' own training run (its seed), so sets trained with
different seeds are measured on different snippets.

    python benchmarks/option_information.py --options pretrained:pointmaze_mo2 pretrained:pointmaze_ho2 \\
        pretrained:pointmaze_ho2-lim --json benchmarks/results/option_information_point.json

Needs the options' dataset under ``MINARI_DATASETS_PATH`` (``sb3-mo2 collect ...``, README).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sb3_mo2.common.result_files import print_table_header, print_table_row, write_result_rows

#: displacements shorter than this (env units, metres in both mazes) over the horizon count as "still"
STILL_DISTANCE = 0.05


def mutual_information(x: np.ndarray, y: np.ndarray) -> float:
    """Plug-in mutual information (nats) of two aligned discrete sequences of integer labels."""
    _, xi = np.unique(x, return_inverse=True)
    _, yi = np.unique(y, return_inverse=True)
    joint = np.zeros((xi.max() + 1, yi.max() + 1))
    np.add.at(joint, (xi.ravel(), yi.ravel()), 1.0)
    joint /= joint.sum()
    outer = joint.sum(1, keepdims=True) * joint.sum(0, keepdims=True)
    nonzero = joint > 0
    return float((joint[nonzero] * np.log(joint[nonzero] / outer[nonzero])).sum())


def entropy(x: np.ndarray) -> float:
    """Plug-in entropy (nats) of a discrete sequence of integer labels."""
    _, counts = np.unique(x, return_counts=True)
    p = counts / counts.sum()
    return float(-(p * np.log(p)).sum())


def headings(xy: np.ndarray, horizon: int) -> np.ndarray:
    """Compass heading of the displacement ``xy[t + horizon] - xy[t]`` for snippets ``[B, T, 2]``, as ``[B, T - horizon]``
    labels: 0 E, 1 W, 2 N, 3 S (by the larger axis; N is +y in the env's coordinates), 4 still."""
    d = xy[:, horizon:] - xy[:, :-horizon]
    along_x = np.abs(d[..., 0]) >= np.abs(d[..., 1])
    label = np.where(along_x, np.where(d[..., 0] > 0, 0, 1), np.where(d[..., 1] > 0, 2, 3))
    return np.where(np.linalg.norm(d, axis=-1) < STILL_DISTANCE, 4, label)


def option_information(options_spec: str, n_batches: int = 8, horizon: int = 10, seed: int = 0) -> dict:
    """The measurements of the module docstring for one options set.

    :param options_spec: an options file or ``pretrained:<name>`` (trainer checkpoints work too)
    :param n_batches: held-out batches of 64 snippets
    :param horizon: steps ahead over which the heading is measured
    :param seed: seeds the choice of held-out snippets
    """
    import torch

    from sb3_mo2.data.maze import MazeGraph
    from sb3_mo2.options.policy import OptionPolicy

    options = OptionPolicy.load(options_spec)
    meta = options.metadata
    if not meta.get("dataset_id"):
        raise ValueError(f"{options_spec}: the options' metadata names no dataset_id")
    from sb3_mo2.offline.metrics import held_out_dataset

    data = held_out_dataset(options, meta["dataset_id"])
    if horizon < 1 or horizon >= data.seq_len:
        raise ValueError(f"--horizon must be in [1, {data.seq_len - 1}], got {horizon}")
    maze = MazeGraph.from_env_id(data.env_id)
    rng = np.random.default_rng(seed)
    chosen, cells, heads = [], [], []
    with torch.no_grad():
        for _ in range(n_batches):
            batch = data.sample(64, "val", generator=rng)
            post, outputs = options.posterior(batch.states, batch.actions)
            top = (post.log_prior + outputs.log_pi_low).argmax(-1).numpy()[:, :-horizon]
            xy = batch.states[..., :2].numpy()
            rows, cols = maze.xy_to_cells(xy[:, :-horizon].reshape(-1, 2)).T
            chosen.append(top.ravel())
            cells.append(rows * 1000 + cols)
            heads.append(headings(xy, horizon).ravel())
    o, c, h = np.concatenate(chosen), np.concatenate(cells), np.concatenate(heads)
    return {
        "options": options_spec,
        "method": meta.get("method"),
        "seed": meta.get("seed"),
        "num_steps": meta.get("num_steps"),
        "steps_measured": int(o.size),
        "option_entropy": entropy(o),
        "heading_entropy": entropy(h),
        "mi_cell": mutual_information(o, c),
        "mi_heading": mutual_information(o, h),
        "mi_cell_heading": mutual_information(o, c * 10 + h),
        "usage": (np.bincount(o, minlength=options.num_options) / o.size).round(4).tolist(),
    }


def main(argv: list[str] | None = None) -> list[dict]:
    """Measure every options set given and print a markdown table; optionally write the rows as JSON.

    :param argv: command line arguments (default: ``sys.argv[1:]``)
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--options", nargs="+", required=True, help="options files or pretrained:<name>")
    parser.add_argument("--batches", type=int, default=8, help="held-out batches of 64 snippets")
    parser.add_argument("--horizon", type=int, default=10, help="steps over which the heading is measured")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="write the rows here")
    args = parser.parse_args(argv)
    if args.batches < 1:
        parser.error(f"--batches must be >= 1, got {args.batches}")
    import torch

    torch.set_num_threads(1)
    rows = [option_information(spec, args.batches, args.horizon, args.seed) for spec in args.options]
    header = ["options", "method", "steps", "H(option)", "H(heading)", "MI(option; cell)", "MI(option; heading)"]
    print_table_header([*header, "MI(option; cell, heading)", "usage"])
    for r in rows:
        names = ("option_entropy", "heading_entropy", "mi_cell", "mi_heading", "mi_cell_heading")
        print_table_row([r["options"], r["method"], r["num_steps"], *(f"{r[name]:.3f}" for name in names), r["usage"]])
    if args.json:
        write_result_rows(args.json, "benchmarks/option_information.py", argv, rows, indent=1)
    return rows


if __name__ == "__main__":
    main()
