"""Add the training data's position support to an options file trained before the trainer saved one.

The offline trainer now stores :class:`sb3_mo2.options.support.PositionSupport` (the x, y visit counts of the
training split) with heading-frame options; this script computes the same grid for an older file from the dataset
and split recorded in its metadata, and writes the file again (atomically):

    python benchmarks/attach_position_support.py sb3_mo2/options/pretrained/antmaze_mo2_heading.pt
"""

from __future__ import annotations

import argparse

from sb3_mo2.data.sequences import SequenceDataset
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.support import PositionSupport


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("options", help="options file to update in place")
    parser.add_argument("--dataset", default=None, help="Minari dataset id (default: the file's metadata dataset_id)")
    parser.add_argument("--out", default=None, help="write here instead of in place")
    args = parser.parse_args(argv)
    policy = OptionPolicy.load(args.options)
    meta = policy.metadata
    dataset_id = args.dataset or meta.get("dataset_id")
    if not dataset_id:
        raise SystemExit(f"{args.options}: no dataset_id in its metadata; pass --dataset")
    dataset = SequenceDataset(
        dataset_id,
        seq_len=int(meta.get("seq_len", 100)),
        val_fraction=float(meta.get("val_fraction", 0.05)),
        seed=int(meta.get("seed", 0)),
        observation=policy.observation_spec,
    )
    policy.position_support = PositionSupport.from_training_split(dataset)
    out = args.out or args.options
    policy.save(out)
    support = policy.position_support
    print(
        f"{out}: position support {support.counts.shape} cells of {support.resolution:.3f}, "
        f"{int((support.counts > 0).sum())} visited, from {int(support.counts.sum())} training steps of {dataset_id}"
    )


if __name__ == "__main__":
    main()
