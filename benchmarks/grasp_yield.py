"""Grasp yield of the synthesis's searches (assets/grasps.py SynthConfig.search) per category, on one process.

    python benchmarks/grasp_yield.py --categories mug bowl --objects 2 --close 100 --contact 25

For each category's first --objects instances (the default preset's objects: object_set.generate, seed 0, stored as
float32 as assets/build.py stores them) and each part its intents name, --close and --contact candidates of each
search (SynthConfig(search=..., grip=--grip, balance=--balance); a search with none is skipped), each from its own
seeded generator. Reports valid / candidates, seconds per candidate and why candidates failed (the last attempt's
report: no clear placement, unstable, no thumb, fewer than MIN_FINGERTIPS tips, penetration, drift), per category and
search, as JSON (--out) and a markdown table beside it.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import pathlib
import time

import numpy as np
import tyro
from record import stamp, write_report  # benchmarks/record.py, beside this script

from assets import grasps, object_set
from assets import objects as objects_lib


@dataclasses.dataclass
class Args:
    categories: tuple[str, ...] = ("bowl", "kettle", "mug", "teapot", "apple", "frying_pan", "knife", "pen")
    objects: int = 2
    """Instances per category (0 .. objects - 1 of the default preset's)."""
    close: int = 100
    """Candidates per (object, part) for search="close"."""
    contact: int = 25
    """Candidates per (object, part) for search="contact"."""
    grip: float = grasps.SynthConfig.grip
    """SynthConfig.grip of the contact search (its hold targets' largest joint torque, in units of that servo's
    force range)."""
    balance: int = grasps.SynthConfig.balance
    """SynthConfig.balance of the contact search (rounds of balancing the hold targets before the settle)."""
    seed: int = 0
    out: str = "results/grasp_yield.json"


def failure(report: dict | None) -> str:
    """Why a candidate failed, from the last attempt's report."""
    if report is None or report.get("placement") is False:
        return "placement"
    if report.get("unstable"):
        return "unstable"
    if not report["contact_ok"]:
        if "C_thdistal" not in report["tips"]:
            return "no thumb"
        if len(report["tips"]) < grasps.MIN_FINGERTIPS:
            return "tips"
        return "penetration"
    return "drift"


def run(obj, part: str, search: str, n: int, rng, grip: float, balance: int = 0) -> dict:
    synth = grasps.GraspSynthesizer(obj, grasps.SynthConfig(search=search, grip=grip, balance=balance))
    reasons, valid, t0 = collections.Counter(), 0, time.time()
    for _ in range(n):
        if synth.attempt(rng, part) is not None:
            valid += 1
        else:
            reasons[failure(synth.last_report)] += 1
    return {"valid": valid, "attempts": n, "seconds": time.time() - t0, "reasons": dict(reasons)}


def main(args: Args) -> None:
    rows = []
    made = object_set.generate(args.objects, args.seed, categories=list(args.categories))
    for index, (obj, _, _) in enumerate(made):
        obj = objects_lib.from_parts(obj.name, obj.category, obj.parts, points=obj.points,
                                     **{k: np.float32(getattr(obj, k)) for k in ("mass", "inertia", "iquat", "bbox")})
        parts = sorted({p for labels in object_set.CATEGORIES[obj.category].intents.values() for p in labels})
        for k, part in enumerate(parts):
            for s, (search, n) in enumerate((("close", args.close), ("contact", args.contact))):
                if not n:
                    continue
                row = {"category": obj.category, "object": obj.name, "part": part, "search": search,
                       **run(obj, part, search, n, np.random.default_rng([args.seed, index, k, s]), args.grip,
                                   args.balance)}
                rows.append(row)
                print(json.dumps(row), flush=True)
    write_report(args.out, {**stamp(), "args": dataclasses.asdict(args), "rows": rows})
    pathlib.Path(args.out).with_suffix(".md").write_text(table(rows))
    print(table(rows))


def table(rows: list[dict]) -> str:
    """Per category and part: valid / candidates, seconds per candidate and the main failures, per search."""
    lines = ["| category | part | close valid | close s/cand | close failures | contact valid | contact s/cand | "
             "contact failures |", "|---|---|---|---|---|---|---|---|"]
    groups = collections.defaultdict(list)
    for r in rows:
        groups[(r["category"], r["part"])].append(r)
    for (cat, part), rs in groups.items():
        cells = []
        for search in ("close", "contact"):
            sel = [r for r in rs if r["search"] == search]
            valid, att = sum(r["valid"] for r in sel), sum(r["attempts"] for r in sel)
            secs = sum(r["seconds"] for r in sel) / max(att, 1)
            reasons = collections.Counter()
            for r in sel:
                reasons.update(r["reasons"])
            top = ", ".join(f"{k} {v}" for k, v in reasons.most_common(3))
            cells += [f"{valid}/{att}", f"{secs:.3f}", top]
        lines.append(f"| {cat} | {part} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main(tyro.cli(Args))
