"""What every benchmark does with its rows: append them as JSON lines (results/*.jsonl), one per figure."""

from __future__ import annotations

import json
import pathlib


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
