"""baselines/tables.py, the harness behind the paper's tables: on a copy of the tiny data set with five clusters,
every run the tables plan is given a config.json and an eval report (built with common.eval_report, the
scripts' own report format); the harness then writes every table and figure from them without training anything,
reads its cells from the reports (editing one changes its cell), plans Table I's sub experiments from Ours-SE's
report, reruns a run whose config no longer matches and refuses what it cannot do. The trainings themselves are
the scripts' own and are tested end to end in their test files (test_ppo_expert.py, test_demos.py,
test_diffusion_student.py, test_baselines.py), and test_tiny_scale_for_real (last) runs the whole tiny scale through
them."""

from __future__ import annotations

import dataclasses
import gzip
import json
import pathlib
import re
import shutil

import numpy as np
import pytest

import common
import ppo_expert as PE
from assets import dataset
from baselines import tables as T

ROOT = pathlib.Path(__file__).resolve().parents[1]


def tiny_with_a_test_object(tiny_data, tmp_path, monkeypatch):
    """A copy of the tiny data set under tmp_path/data/tiny, its last object in the test split (the preset has
    no test objects; Tables III-V read test goals), and tmp_path the working directory."""
    root = tmp_path / "data" / "tiny"
    shutil.copytree(tiny_data.root, root)
    objs = json.loads((root / "objects.json").read_text())
    objs[-1]["split"] = "test"
    dataset.write_json(root / "objects.json", objs)
    monkeypatch.chdir(tmp_path)
    return root


@pytest.fixture()
def world(tiny_data, tmp_path, monkeypatch):
    """A working directory with the tiny data set (5 clusters, one of its four objects in the test split) and
    the harness's MAINS replaced by a recorder that fails the test if anything would train."""
    root = tiny_with_a_test_object(tiny_data, tmp_path, monkeypatch)
    labels = np.arange(tiny_data.num_goals) % 5
    dataset.save_clusters(root, labels, source="test")
    calls = []
    monkeypatch.setattr(T, "MAINS", {k: (lambda a, k=k: calls.append((k, a))) for k in T.MAINS})
    return root, labels, calls


def fake_success(run: T.Run, goal: int) -> float:
    """A deterministic, run-specific success per goal."""
    return float((hash((str(run.out_dir), run.eval_file, goal)) % 5) / 4)


def write_run(run: T.Run, data: dataset.Dataset, labels, success=fake_success) -> None:
    """What the run's script would leave behind: config.json (its args) and its report (or meta.json)."""
    run.out_dir.mkdir(parents=True, exist_ok=True)
    a = run.args
    if run.kind == "demos":
        dataset.write_json(run.out_dir / "meta.json", {
            "per_goal": a.per_goal, "episode_length": a.episode_length, "success_scale": a.success_scale,
            "obs_keys": ["student", "bbox"] + (["points"] if a.point_cloud else [])})
        return
    dataset.write_json(run.out_dir / "config.json", {"args": dataclasses.asdict(a)})
    split = data.goal_split()
    if run.kind == "ppo":
        sel = common.select_goals(data, a.cluster, a.objects, a.objects_seed, a.goals)
        goals = {"train": sel.train, "test": sel.test}
    else:
        goals = {s: np.flatnonzero(split == s) for s in a.eval_splits}
    report = {"episodes_per_goal": a.eval_episodes,
              {"ppo": "update", "dagger": "iterations"}.get(run.kind, "step"): T.planned_progress(run.kind, a)}
    for field in ("obs_noise_pos_cm", "obs_noise_rot_deg", "success_scale"):
        if hasattr(a, field):
            report[field] = getattr(a, field)
    for s in ("train", "test"):
        ids = goals.get(s)
        report[s] = (common.eval_report(data, ids, np.array([success(run, int(g)) for g in ids]))
                     if ids is not None and len(ids) else None)
    dataset.write_json(run.out_dir / run.eval_file, report)


def fill(root, labels, table="all", rounds=6):
    """Writes every run the harness reports missing (the sub experiments appear once Ours-SE exists)."""
    data = dataset.load(root)
    for _ in range(rounds):
        missing = []
        T.ensure = _recording(T.ensure, missing)
        try:
            T.main(T.Args(table=table, scale="tiny", data=str(root), dry_run=True))
        finally:
            T.ensure = T.ensure.__wrapped__
        if not missing:
            return
        for run in missing:
            write_run(run, data, labels)
    raise AssertionError("the plan kept growing")


def _recording(fn, missing):
    def wrapper(run, execute, log=print):
        done = fn(run, execute, log)
        if not done:
            missing.append(run)
        return done

    wrapper.__wrapped__ = fn
    return wrapper


def test_writes_every_table_from_the_reports_and_reuses_finished_runs(world, capsys):
    root, labels, calls = world
    fill(root, labels)
    capsys.readouterr()
    written = T.main(T.Args(table="all", scale="tiny", data=str(root)))
    out = capsys.readouterr().out
    assert calls == [], "a finished run was run again"
    assert "missing" not in out and "running" not in out and "reused" in out
    assert set(written) == {"1", "2", "3", "4", "5", "fig5"}
    tables = root.parents[1] / "runs" / "tables" / "tiny"
    for name in ("table1.md", "table2.md", "table3.md", "table4.md", "table5.md", "summary.md",
                 "fig5_categories.png"):
        assert (tables / name).stat().st_size > 0, name
    assert_filled(written)
    timings = [json.loads(ln) for ln in (tables / "timings.jsonl").read_text().splitlines()]
    assert [(r["table"], r["ran"]) for r in timings] == [(t, 0) for t in T.TABLES]  # nothing ran: table rows only
    # Table III's students as the rows of students.json: every run of the table, each split, the fields
    rows = json.loads((tables / "students.json").read_text())["rows"]
    assert {(r["student"], r["demos_per_goal"]) for r in rows} == \
        {("dagger", None)} | {(s, n) for s in ("bc", "diffusion") for n in T.SCALES["tiny"].demo_counts}
    assert all(set(r) == {"teacher", "teacher_success", "student", "demos_per_goal", "split", "success", "episodes",
                          "sampler", "device", "date"} for r in rows)
    assert {r["split"] for r in rows} == {"train", "test"} and all(r["teacher_success"] is None for r in rows)


def assert_filled(written: dict[str, str]) -> None:
    """Every row of Tables I-V has our numbers (column 1, and 3 for the train / test tables; Table V's three)
    and names its run directories; Table III has the headline."""
    for name, ours in (("1", (1,)), ("2", (1,)), ("3", (1, 3)), ("4", (1, 3)), ("5", (1, 2, 3))):
        rows = [[c.strip() for c in ln.strip("|").split("|")] for ln in written[name].splitlines()
                if ln.startswith("| ") and "`runs/" in ln]
        assert rows and all(r[i] not in ("-", "- (-)") and not r[i].startswith("- ") for r in rows for i in ours), \
            written[name]
    assert "72.6" in written["3"] and "Headline" in written["3"]


def test_cells_are_read_from_eval_json(world):
    root, labels, _ = world
    fill(root, labels)
    data = dataset.load(root)
    harness = T.Harness(T.Args(scale="tiny", data=str(root), report_only=True))
    se = harness.plan.ppo_variant("se")[0]
    report = json.loads((se.out_dir / "eval.json").read_text())
    expected = 100 * np.mean([g["success"] for g in report["train"]["per_goal"]])
    assert f"| Ours-SE | {expected:.1f} | 58.0 |" in harness.table1()
    # every SE goal a success: the cell follows (and so does Table I's sub rule, which reads the same report)
    write_run(se, data, labels, success=lambda run, g: 1.0)
    assert "| Ours-SE | 100.0 | 58.0 |" in T.Harness(T.Args(scale="tiny", data=str(root), report_only=True)).table1()
    # a mixture is the mean over its experts' goals
    moe = harness.experts()["Ours (MoE, all)"]
    for run in moe:
        write_run(run, data, labels, success=lambda run, g: float(g < 7))
    train = np.flatnonzero(data.goal_split() == "train")
    assert f"| Ours (MoE, all) | {100 * np.mean(train < 7):.1f} | 75.0 |" in harness.table1()
    # Table III's headline: training and test success weighted by goal count
    ours = harness.plan.student(harness.scale.demo_counts[-1])
    write_run(ours, data, labels, success=lambda run, g: float(data.goal_split()[g] == "test"))
    test_share = 100 * np.mean(data.goal_split() == "test")
    assert f"{test_share:.1f} % (paper: 72.6)" in harness.table3()
    # its teacher's success on the same goals and resets (--eval-teacher) goes into its students.json rows
    report = json.loads((ours.out_dir / "eval.json").read_text())
    report["teacher"] = {"train": {"success": 0.5}, "test": None}
    dataset.write_json(ours.out_dir / "eval.json", report)
    rows = [r for r in harness.student_results() if r["student"] == "diffusion"
            and r["demos_per_goal"] == harness.scale.demo_counts[-1]]
    assert {r["split"]: (r["success"], r["teacher_success"]) for r in rows} == {"train": (0.0, 0.5),
                                                                                "test": (1.0, None)}
    assert all(r["episodes"] == report[r["split"]]["num_goals"] * report["episodes_per_goal"] for r in rows)


def test_sub_clusters_follow_the_se_report(world):
    root, labels, _ = world
    fill(root, labels)
    data = dataset.load(root)
    harness = T.Harness(T.Args(scale="tiny", data=str(root), report_only=True))
    se = harness.plan.ppo_variant("se")[0]
    # cluster c's goals succeed at c / 4: the sub rule ranks 0 (hardest) ... 4
    write_run(se, data, labels, success=lambda run, g: labels[g] / 4)
    rows = T.Harness(T.Args(scale="tiny", data=str(root), report_only=True)).experts()
    assert [r.args.cluster for r in rows["Ours (sub)"]] == ["0", "1", "2", "3", "4"]
    assert rows["Ours-SE (sub)"][0].args.cluster == "0,1,2,3,4"
    assert all(r.args.init_from == str(rows["Ours-SE (sub)"][0].out_dir) for r in rows["Ours-MoEF (sub)"])


def test_a_changed_run_is_run_again_and_a_missing_one_shows_as_a_dash(world, capsys):
    root, labels, calls = world
    fill(root, labels)
    harness = T.Harness(T.Args(table="2", scale="tiny", data=str(root)))
    run = harness.plan.ppo_variant("os", objects=1)[0]
    config = json.loads((run.out_dir / "config.json").read_text())
    config["args"]["hidden_sizes"] = [64, 64]  # trained with another network: not this plan's run
    dataset.write_json(run.out_dir / "config.json", config)
    with pytest.raises(PE.UsageError, match="did not finish"):  # the recorder trains nothing
        T.main(T.Args(table="2", scale="tiny", data=str(root)))
    assert [(k, a.objects) for k, a in calls] == [("ppo", 1)]
    assert not (run.out_dir / "eval.json").exists()  # the stale report went before the rerun
    # only the bookkeeping changed (another --checkpoint-every, an eval file of another table): reused
    write_run(run, dataset.load(root), labels)
    config = json.loads((run.out_dir / "config.json").read_text())
    config["args"]["checkpoint_every"] = 7
    dataset.write_json(run.out_dir / "config.json", config)
    assert T.is_finished(run)
    # a report from an evaluation with other settings is stale
    report = json.loads((run.out_dir / "eval.json").read_text())
    dataset.write_json(run.out_dir / "eval.json", {**report, "episodes_per_goal": 99})
    assert not T.is_finished(run)
    # ... and so is one of a policy trained less far than the plan (a longer rerun killed before its evaluation)
    dataset.write_json(run.out_dir / "eval.json", {**report, "update": report["update"] - 1})
    assert not T.is_finished(run)
    dataset.write_json(run.out_dir / "eval.json", report)
    assert T.is_finished(run)
    # a run from before a flag existed ran with what its default does: still finished, unless the plan sets it
    config = json.loads((run.out_dir / "config.json").read_text())
    del config["args"]["action_rate_coef"]
    dataset.write_json(run.out_dir / "config.json", config)
    assert T.is_finished(run)
    assert not T.is_finished(dataclasses.replace(run, args=dataclasses.replace(run.args, action_rate_coef=0.01)))
    # ... but a flag whose default changed since: without the key, it ran with the former default
    del config["args"]["normalize_value"]
    dataset.write_json(run.out_dir / "config.json", config)
    assert run.args.normalize_value and not T.is_finished(run)
    assert T.is_finished(dataclasses.replace(run, args=dataclasses.replace(run.args, normalize_value=False)))
    (run.out_dir / "eval.json").unlink()
    written = T.main(T.Args(table="2", scale="tiny", data=str(root), report_only=True))
    assert "| 1 object | - | 98.2 |" in written["2"]


def test_impl_reaches_every_run_and_runs_of_either_backend_are_reused(world, monkeypatch):
    """--impl warp goes to every run the tables plan (experts, demonstrations, students, BC, DAgger), and runs
    finished on the default backend are reused rather than trained again."""
    root, labels, calls = world
    fill(root, labels)  # every run written with --impl jax
    planned = []

    def spy(run, execute, log=print):
        planned.append(run)
        return ensure(run, execute, log)

    ensure = T.ensure
    monkeypatch.setattr(T, "ensure", spy)
    T.main(T.Args(scale="tiny", data=str(root), impl="warp"))
    assert calls == []
    assert {r.kind for r in planned} == {"ppo", "demos", "student", "bc", "dagger"}
    assert {r.args.impl for r in planned} == {"warp"}


def test_expert_updates_lengthens_every_expert_and_finished_ones_are_continued(world, capsys):
    """--expert-updates N plans every expert with N updates; an expert finished with the scale's fewer is then
    missing (run again, so that ppo_expert.py continues it from its checkpoint) and nothing else about it changes."""
    root, labels, calls = world
    fill(root, labels, table="2")
    capsys.readouterr()
    T.main(T.Args(table="2", scale="tiny", data=str(root), dry_run=True))
    assert "missing" not in capsys.readouterr().out
    planned = []
    ensure = T.ensure
    T.ensure = lambda run, execute, log=print: planned.append(run) or ensure(run, execute, log)
    try:
        T.main(T.Args(table="2", scale="tiny", data=str(root), dry_run=True, expert_updates=5))
    finally:
        T.ensure = ensure
    assert "reused" not in capsys.readouterr().out
    assert planned and all(r.kind == "ppo" and PE.count_updates(r.args) == 5 for r in planned)
    before = json.loads((planned[0].out_dir / "config.json").read_text())["args"]
    assert before["total_timesteps"] != planned[0].args.total_timesteps
    assert {k for k, v in dataclasses.asdict(planned[0].args).items()
            if json.loads(json.dumps(v)) != before[k]} == {"total_timesteps"}
    with pytest.raises(PE.UsageError, match="at least 1"):
        T.main(T.Args(table="2", scale="tiny", data=str(root), dry_run=True, expert_updates=0))


def test_dry_run_prints_the_planned_gpu_minutes(world, capsys):
    """--dry-run gives each unfinished run its estimated minutes on one H100 (Warp), each table their sum and the
    plan a total that counts a run shared by several tables once; a PPO run's estimate grows with its env steps."""
    root, labels, calls = world
    T.main(T.Args(table="all", scale="tiny", data=str(root), impl="warp", dry_run=True))
    lines = capsys.readouterr().out.splitlines()
    assert calls == []
    missing = [ln for ln in lines if ln.startswith("  missing")]
    assert {ln.split()[1] for ln in missing} == {"ppo", "demos", "student", "bc", "dagger"}
    assert all(re.search(r" \(~\d+\.\d min(, rough)?\)$", ln) for ln in missing)
    assert all(", rough" in ln for ln in missing if ln.split()[1] != "ppo")
    per_table = r"  \d+ unfinished runs?, about ([\d.]+) GPU minutes"
    tables = [float(m[1]) for ln in lines if (m := re.fullmatch(per_table, ln))]
    assert len(tables) == len(T.TABLES)
    total = re.fullmatch(r"planned: (\d+) unfinished runs, about ([\d.]+) GPU minutes on one H100 \(Warp\)", lines[-1])
    assert total, lines[-1]
    runs = {ln.split(" (~")[0] for ln in missing}
    assert int(total[1]) == len(runs) < len(missing)  # the cluster experts are listed by Tables I, III, IV and V
    assert 0 < float(total[2]) < sum(tables)

    run = T.Harness(T.Args(table="2", scale="tiny", data=str(root))).plan.ppo_variant("os", objects=1)[0]
    longer = dataclasses.replace(run, args=dataclasses.replace(run.args, total_timesteps=run.args.total_timesteps * 99))
    assert 0 < T.estimate_seconds(run) < T.estimate_seconds(longer) < T.estimate_seconds(longer, first=True)
    # the default scale's Ours-SE: 1.24B env steps at the 0.88M env steps/s results/RESULTS.md 7f measured
    se = T.Plan(T.SCALES["default"], str(root), "tiny", 0).ppo_variant("se")[0]
    assert PE.count_updates(se.args) == 2520 and se.args.num_envs == 40960
    assert 22 * 60 < T.estimate_seconds(se) < 26 * 60
    assert T.estimate_seconds(se, from_update=2350) < 0.1 * T.estimate_seconds(se)  # a kept record's update on
    # a cluster expert alone (2048 envs) against one of 20 stacked in one program (40960 envs, --stack-experts)
    moe = T.Plan(T.SCALES["default"], str(root), "tiny", 0).ppo_variant("moe", [0], cluster="each")[0]
    assert T.estimate_seconds(moe, stacked=20) < 0.5 * T.estimate_seconds(moe)


def kept_copy(run: T.Run, where: pathlib.Path, dataset_: dataset.Dataset, labels, digest: str, update: int,
              **changes) -> pathlib.Path:
    """A kept expert run (config.json with the data set's digest, record.npz's update, eval.json, gzipped
    metrics) as results/ keeps one: the planned run's arguments with `changes`."""
    kept_args = dataclasses.replace(run.args, **changes)
    write_run(T.Run("ppo", kept_args, where), dataset_, labels)
    config = json.loads((where / "config.json").read_text())
    dataset.write_json(where / "config.json", {**config, "data_digest": digest})
    np.savez(where / "record.npz", meta=np.asarray(json.dumps({"update": update})))
    (where / "metrics.jsonl.gz").write_bytes(gzip.compress(b'{"update": 1}\n'))
    return where


def test_records_continue_the_kept_expert_of_the_same_data_set_and_arguments(world, tmp_path, capsys):
    """--records: a planned expert with an empty run directory starts from the kept run trained on the same data
    set (by digest) with the same arguments (its path, budget and bookkeeping aside); a dry run only names it
    and counts from its update (or as finished); a kept run that reached the budget is reused, one that did not
    is continued."""
    root, labels, calls = world
    data = dataset.load(root)
    digest = dataset.content_digest(data)
    kept = tmp_path / "kept"
    harness = T.Harness(T.Args(table="1", scale="tiny", data=str(root)))
    se, pposum = harness.plan.ppo_variant("se")[0], harness.plan.ppo_variant("sum")[0]
    updates = PE.count_updates(se.args)
    elsewhere = {"data": "elsewhere/tiny", "out_dir": "runs/se_all", "time_limit": 60.0}
    kept_copy(se, kept / "a_other_data", data, labels, "0" * 16, updates, **elsewhere)
    kept_copy(se, kept / "b_other_lr", data, labels, digest, updates, learning_rate=1e-4, **elsewhere)
    short = kept_copy(se, kept / "c_se", data, labels, digest, 3,
                      total_timesteps=se.args.total_timesteps // 2, **elsewhere)
    full = kept_copy(pposum, kept / "d_sum", data, labels, digest, updates, **elsewhere)

    T.main(T.Args(table="1", scale="tiny", data=str(root), dry_run=True, records=str(kept)))
    out = capsys.readouterr().out
    assert f"continues {short} (update 3) in {se.out_dir}" in out
    assert f"reused    ppo {pposum.out_dir} (kept: {full}, update {updates})" in out  # it reached the plan
    assert not se.out_dir.exists() and not pposum.out_dir.exists() and calls == []  # a dry run copies nothing

    harness = T.Harness(T.Args(table="1", scale="tiny", data=str(root), records=str(kept)))
    assert harness.ensure([pposum]) and calls == []  # copied, and finished at the planned budget: reused
    with pytest.raises(PE.UsageError, match="did not finish"):  # the recorder trains nothing
        harness.ensure([se])
    assert [(k, a.out_dir) for k, a in calls] == [("ppo", str(se.out_dir))]  # ppo_expert continues it
    config = json.loads((se.out_dir / "config.json").read_text())
    assert config["args"]["data"] == str(root) and config["data_digest"] == digest
    assert (se.out_dir / "record.npz").exists() and (se.out_dir / "metrics.jsonl").read_text() == '{"update": 1}\n'
    with pytest.raises(PE.UsageError, match="no such folder"):
        T.Harness(T.Args(table="1", scale="tiny", data=str(root), records=str(tmp_path / "none")))


def test_teachers_single_has_the_students_learn_from_ours_se(world, capsys):
    """--teachers single: the demonstrations of Tables III-V come from Ours-SE, into their own directories, and
    wait on Ours-SE only; the paper's cluster experts stay the default."""
    root, labels, calls = world
    plan = T.Harness(T.Args(table="3", scale="tiny", data=str(root), teachers="single")).plan
    demos, moe_demos = plan.demos(), T.Harness(T.Args(table="3", scale="tiny", data=str(root))).plan.demos()
    assert demos.args.experts == "single" and moe_demos.args.experts == "moe" and demos.out_dir != moe_demos.out_dir
    assert plan.student(3).args.demos_dir == plan.bc(3).args.demos_dir == str(demos.out_dir)
    fill(root, labels, table="1")  # Table I's experts, Ours-SE among them, finished
    capsys.readouterr()
    T.main(T.Args(table="3", scale="tiny", data=str(root), dry_run=True, teachers="single"))
    out = capsys.readouterr().out
    assert f"missing   demos {demos.out_dir}" in out and str(moe_demos.out_dir) not in out and calls == []


def test_the_default_scale_continues_the_experts_kept_in_results():
    """The default scale plans Ours-SE and the cluster experts with the arguments of the runs kept in results/
    (results/RESULTS.md 7a, 7h), so that `--records results` continues them rather than starting again."""
    kept = T.kept_runs(ROOT / "results")
    se_dir = ROOT / "results" / "expert_se_default"
    digest = json.loads((se_dir / "config.json").read_text())["data_digest"]
    plan = T.Plan(T.SCALES["default"], "default", "default", 0)
    assert T.matching_record(plan.ppo_variant("se")[0], kept, digest) == se_dir
    moe = plan.ppo_variant("moe", [0, 7, 19], cluster="each")
    assert [T.matching_record(r, kept, digest) for r in moe] == [
        ROOT / "results" / "experts_each_default" / r.out_dir.name for r in moe]
    assert T.matching_record(plan.ppo_variant("sum")[0], kept, digest) is None
    assert plan.expert_suffix("moe") == plan.expert_suffix("single") == "-rest0.5"


def test_bad_input_gets_one_sentence(world):
    root, _, _ = world
    with pytest.raises(PE.UsageError, match="pass one"):
        T.main(T.Args(scale="tiny", data=str(root), dry_run=True, report_only=True))
    (root / common.CLUSTERS_FILE).unlink()
    with pytest.raises(PE.UsageError, match="cluster_ae.py"):
        T.main(T.Args(table="1", scale="tiny", data=str(root), report_only=True))


def test_a_data_set_without_clusters_is_clustered_first(world, monkeypatch):
    """Run for real, the harness clusters a data set that has no clusters.npz (cluster_ae.py with the scale's
    settings) before it plans the experts; --report-only names that command instead (above)."""
    root, labels, calls = world
    (root / common.CLUSTERS_FILE).unlink()
    clustered = []

    def fake_cluster_ae(args):
        clustered.append(args)
        dataset.save_clusters(root, labels, source="test")

    monkeypatch.setattr(T.AE, "main", fake_cluster_ae)
    with pytest.raises(PE.UsageError, match="did not finish"):  # the recorder trains nothing
        T.main(T.Args(table="1", scale="tiny", data=str(root)))
    assert [(a.data, a.k, a.epochs) for a in clustered] == [(str(root), 5, 5)]
    assert [kind for kind, _ in calls] == ["ppo"]  # then the first expert was started


def test_tiny_scale_for_real(tiny_data, tmp_path, monkeypatch, capsys):
    """`python -m baselines.tables --scale tiny` with nothing replaced, on a copy of the tiny data set without
    clusters and with one test object: cluster_ae.py clusters it, then every expert, demonstration set, student,
    BC and DAgger run of the plan trains and evaluates through its script's main, and every cell of Tables I-V
    is filled from their reports; a second run finds every run finished and trains nothing."""
    root = tiny_with_a_test_object(tiny_data, tmp_path, monkeypatch)
    (root / common.CLUSTERS_FILE).unlink(missing_ok=True)
    written = T.main(T.Args(table="all", scale="tiny", data=str(root)))
    assert dataset.load_clusters(root) is not None
    assert_filled(written)
    assert all((tmp_path / "runs" / "tables" / "tiny" / f).stat().st_size > 0
               for f in ("summary.md", "fig5_categories.png", "curves_experts.png", "curves_students.png"))
    timings = tmp_path / "runs" / "tables" / "tiny" / "timings.jsonl"
    rows = [json.loads(ln) for ln in timings.read_text().splitlines()]
    ran = [r for r in rows if "kind" in r]
    assert {r["kind"] for r in ran} == {"ppo", "demos", "student", "bc", "dagger"}
    assert all(r["seconds"] > 0 and r["device"] for r in rows)
    per_table = {r["table"]: r for r in rows if "kind" not in r}
    assert set(per_table) == set(T.TABLES) and sum(r["ran"] for r in per_table.values()) == len(ran)
    capsys.readouterr()
    assert T.main(T.Args(table="all", scale="tiny", data=str(root))) == written
    out = capsys.readouterr().out
    assert "running" not in out and "reused" in out
    again = [json.loads(ln) for ln in timings.read_text().splitlines()][len(rows):]
    assert [(r["table"], r["ran"]) for r in again] == [(t, 0) for t in T.TABLES]


def test_stack_experts_trains_a_rows_cluster_experts_in_one_program(world, monkeypatch):
    """--stack-experts: the unfinished cluster experts of a row (same arguments but the cluster) are trained by
    one ppo_expert.py --cluster each:IDS run into their own directories, then found finished."""
    root, labels, calls = world
    data = dataset.load(root)
    harness = T.Harness(T.Args(table="3", scale="tiny", data=str(root), stack_experts=True))
    runs = harness.moe_runs()
    assert [len(g) for g in T.stackable_groups(runs, harness.plan.data_name)] == [5]
    assert T.stackable_groups(runs[:1], harness.plan.data_name) == []  # one expert alone is not stacked

    def stacked_main(a):
        calls.append(("ppo", a))
        assert pathlib.Path(a.out_dir) == runs[0].out_dir.parent
        for r in runs:
            write_run(r, data, labels)

    monkeypatch.setitem(T.MAINS, "ppo", stacked_main)
    assert harness.moe_experts()
    assert [a.cluster for _, a in calls] == ["each:0,1,2,3,4"]
    assert T.stackable_groups(runs, harness.plan.data_name) == []  # all finished now
