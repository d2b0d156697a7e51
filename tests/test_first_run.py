"""The first run's shipped pieces (first_run.sh, assets/first/): its data set loads, its expert's record belongs
to that data set, and the script's expert command continues that record without training (it only evaluates).
The run itself takes ~14 minutes on 2 cores, too long for CI; these checks take a second."""
from __future__ import annotations

import json
import pathlib
import shlex

import numpy as np
import tyro

import experts
import ppo_expert as PE
from assets import dataset

ROOT = pathlib.Path(__file__).resolve().parents[1]
FIRST = ROOT / "assets" / "first"


def _script_command(script: str) -> list[str]:
    """The arguments of first_run.sh's `python <script>` command (continuation lines joined, variables set)."""
    text = (ROOT / "first_run.sh").read_text().replace("\\\n", " ")
    line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"python {script}"))
    subs = {"$DATA": "data/first", '"$DATA"': "data/first", "$EPISODES": "64", "$ENVS": "64"}
    words = shlex.split(line)[2:]
    return [subs.get(w, w).replace("$OUT", "runs/first") for w in words]


def test_shipped_expert_belongs_to_the_shipped_data(tmp_path):
    data = dataset.load(FIRST / "data")
    assert data.meta["preset"] == "first" and data.num_goals == 33
    assert data.meta["num_train_goals"] + data.meta["num_test_goals"] == data.num_goals
    digest = dataset.content_digest(data)
    config = json.loads((FIRST / "expert" / "config.json").read_text())
    assert config["data_digest"] == digest and dataset.made_from(data, config)
    with np.load(FIRST / "expert" / experts.RECORD_FILE) as f:
        meta = json.loads(str(f["meta"]))
    assert meta["data_digest"] == digest
    expert = experts.load_expert(FIRST / "expert")
    assert expert.obs == "teacher" and expert.step == meta["update"]
    # the script's command is this run (same run-defining arguments) and its budget is already spent
    args = tyro.cli(PE.Args, args=_script_command("ppo_expert.py"))
    assert [int(g) for g in args.goals.split(",")] == config["train_goals"]
    shipped = dict(config, args=dict(config["args"], data=args.data))
    (tmp_path / "config.json").write_text(json.dumps(shipped))
    experts.check_same_run(tmp_path / "config.json", args)
    assert PE.count_updates(args) <= meta["update"]
    assert (args.num_steps, args.num_epochs) == (config["args"]["num_steps"], config["args"]["num_epochs"])


def test_every_top_level_module_is_installed():
    """pyproject.toml's py-modules name every module at the top level, so a non-editable install has them all
    (experts.py and students.py were once missing)."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert sorted(config["py-modules"]) == sorted(p.stem for p in ROOT.glob("*.py"))
