"""What every benchmark does with its figures: stamp them with the card, date and command, and append them as
JSON lines (results/*.jsonl, one row per figure) or write them as one JSON report."""

from __future__ import annotations

import datetime
import json
import pathlib
import sys


def stamp() -> dict:
    """The card, the date and the command a figure comes from."""
    import jax

    return {"device": jax.devices()[0].device_kind, "date": datetime.date.today().isoformat(),
            "command": " ".join(["python"] + sys.argv)}


def write_report(out: str, report: dict) -> None:
    """Writes `report` as JSON to `out` ('' to skip), creating its folder."""
    if not out:
        return
    path = pathlib.Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1))


def append_rows(out: str, rows: list[dict]) -> None:
    """Appends `rows` to the JSON-lines file `out` ('' to skip), creating its folder."""
    if not out:
        return
    path = pathlib.Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        f.write("".join(json.dumps(r) + "\n" for r in rows))


def set_matmul_precision(precision: str) -> None:
    """Sets jax_default_matmul_precision for the physics' matmuls ("default" leaves jax's own choice)."""
    if precision == "highest":
        import jax

        jax.config.update("jax_default_matmul_precision", "highest")
