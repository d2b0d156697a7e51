"""Builds a data set of objects and validated functional grasp goals, from a preset or from a folder of meshes.

    python -m assets --preset default --out data/default
    python -m assets --meshes DIR --out data/mine [--units m|cm|mm] [--labels labels.json]
"""

from __future__ import annotations

import dataclasses
import json
from typing import Literal

import tyro

from assets import build, dataset, mesh_import


@dataclasses.dataclass
class Args:
    preset: str | None = None
    """Scale: tiny (tests, seconds), default (the built-in data set, minutes), paper (~1400 objects). Default:
    default, unless --meshes is given."""
    meshes: str | None = None
    """A folder of .obj/.stl/.ply/.glb/.gltf meshes, one subfolder per category (docs/pipeline.md, section 2),
    instead of a preset."""
    out: str | None = None
    """Output directory (default: $DEXFUN_DATA/<preset or meshes folder name>, else data/<...> in the repository)."""
    seed: int = 0
    """Same preset (or meshes) and seed, same data set."""
    workers: int | None = None
    """Processes (default: all CPU cores)."""
    overwrite: bool = False
    """Rebuild into a directory that holds another data set with goal clusters (its clusters.npz is dropped)."""
    contact_fallback: int = 0
    """Ours (off in every preset): where closing the fingers in place finds no goal for an object and intent, try
    this many candidates of the contact search (about 50x a candidate's cost; results/RESULTS.md section 8). With
    --preset, another data set than the preset's (default directory <preset>-contact<N>)."""
    units: Literal["m", "cm", "mm"] = "m"
    """--meshes: the files' unit of length."""
    labels: str | None = None
    """--meshes: a JSON file of part labels, mesh name -> one label ("body") or {sub-mesh name: label}; without
    one, a file's named sub-meshes (a .glb's nodes, an .obj's groups) label it, else a geometric guess."""
    categories: str | None = None
    """--meshes: a JSON file, mesh name -> category, for meshes not in a subfolder named after their category."""
    goals_per_intent: int = build.PRESETS["default"].goals_per_intent
    """--meshes: goals sought per object and intent."""
    max_attempts: int = build.PRESETS["default"].max_attempts
    """--meshes: grasp candidates tried per object and intent before giving up."""
    fast: bool = False
    """--meshes: CoACD's coarser search, about 4x faster (a quick look at a folder)."""
    skip_bad_meshes: bool = False
    """--meshes: leave out meshes that cannot be read or whose size is out of range, instead of stopping."""


def main(args: Args) -> None:
    if args.meshes is not None and args.preset is not None:
        raise SystemExit("python -m assets: --preset and --meshes both given; pass one of them")
    try:
        if args.meshes is not None:
            root = build.build_meshes(args.meshes, args.out, units=args.units, labels=args.labels,
                                      categories=args.categories, seed=args.seed,
                                      goals_per_intent=args.goals_per_intent, max_attempts=args.max_attempts,
                                      fast=args.fast, skip_bad_meshes=args.skip_bad_meshes, workers=args.workers,
                                      overwrite=args.overwrite, contact_fallback=args.contact_fallback)
        else:
            preset = args.preset or "default"
            if preset not in build.PRESETS:
                raise SystemExit(f"unknown preset {preset!r}; choose one of {', '.join(build.PRESETS)}")
            root = build.build(preset, args.out, seed=args.seed, workers=args.workers, overwrite=args.overwrite,
                               contact_fallback=args.contact_fallback)
    except (dataset.DatasetError, mesh_import.MeshImportError) as e:
        raise SystemExit(f"python -m assets: {e}") from None
    data = dataset.load(root)
    print(json.dumps({k: data.meta[k] for k in ("preset", "num_objects", "num_goals", "num_train_goals",
                                               "num_test_goals", "build_seconds")}))
    if args.meshes is not None:
        for category, y in data.meta["goal_yield"].items():
            print(f"{category}: {y['goals']} goals on {y['objects_with_goals']} of {y['objects']} objects "
                  f"from {y['attempts']} candidates")
        print(f"fit report: {root / (build.FIT_REPORT + '.md')}")
    print(f"data set written to {root}")


if __name__ == "__main__":
    main(tyro.cli(Args))
