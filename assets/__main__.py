"""Builds a data set of objects and validated functional grasp goals.

    python -m assets --preset default --out data/default
"""

from __future__ import annotations

import dataclasses
import json

import tyro

from assets import build, dataset


@dataclasses.dataclass
class Args:
    preset: str = "default"
    """Scale: tiny (tests, seconds), default (the built-in data set, minutes), paper (~1400 objects)."""
    out: str | None = None
    """Output directory (default: $DEXFUN_DATA/<preset>, else data/<preset> in the repository)."""
    seed: int = 0
    """Same preset and seed, same data set."""
    workers: int | None = None
    """Processes (default: all CPU cores)."""
    overwrite: bool = False
    """Rebuild into a directory that holds another data set with goal clusters (its clusters.npz is dropped)."""


def main(args: Args) -> None:
    if args.preset not in build.PRESETS:
        raise SystemExit(f"unknown preset {args.preset!r}; choose one of {', '.join(build.PRESETS)}")
    try:
        root = build.build(args.preset, args.out, seed=args.seed, workers=args.workers, overwrite=args.overwrite)
    except dataset.DatasetError as e:
        raise SystemExit(f"python -m assets: {e}") from None
    data = dataset.load(root)
    print(json.dumps({k: data.meta[k] for k in ("preset", "num_objects", "num_goals", "num_train_goals",
                                               "num_test_goals", "build_seconds")}))
    print(f"data set written to {root}")


if __name__ == "__main__":
    main(tyro.cli(Args))
