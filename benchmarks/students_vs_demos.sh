#!/usr/bin/env bash
# Table III's comparison at a small scale (results/RESULTS.md, finding 4) from one expert run on one GPU:
# demonstrations from the expert on its training goals (its own resets), then BC and the diffusion student on 5
# and 20 of them per goal, and DAgger with the expert relabelling, all evaluated on the expert's training goals
# and on its test goals (unseen objects) with at least MIN_EPISODES episodes per split.
#
#   EXPERT=runs/experts_vs_union/union bash benchmarks/students_vs_demos.sh            # section 3's union expert
#   EXPERT=... IMPL=warp STEPS=20000 bash benchmarks/students_vs_demos.sh              # MuJoCo Warp, fewer steps
#
# EXPERT: an expert's run directory (ppo_expert.py --out-dir, with a checkpoint). STEPS: training steps of every
# student (default 50000; the paper trains 100000). The diffusion student is the paper's size (diffusion_student.py
# defaults: 8 layers of 256) and samples with SAMPLER (ddpm, the paper's 100 steps, or ddim: 10 steps, about 8x
# faster to evaluate). IMPL picks the MJX backend (jax or warp). DEMOS lists the demo counts (default "5 20").
# DATA is the data set (default data/default), EXTRA more arguments for every command (for a smoke test on the
# tiny data set: EXTRA="--episode-length 3 --success-scale 1e4"), STUDENT_EXTRA more for the students and DAgger
# (there: STUDENT_EXTRA="--horizon 2"; DAgger takes no --eval-envs). EVAL_ENVS (default 4096): BC's and the
# diffusion student's parallel evaluation envs; a split of fewer episodes is padded to it (so a value near the larger
# split's episodes, e.g. 1024 for 578, spends less of the 100-step sampler's time on padding). PYTHON names the
# interpreter. MEAN_SAMPLES=K (default 0: none) evaluates each finished diffusion student once more with the mean
# of K sampled action sequences executed per step (diffusion_student.py --action-samples K, into
# eval_mean<K>.json; a diagnostic for experts whose actions chatter, results/RESULTS.md section 4, not the paper's
# policy). BC_CURVE (default none) lists more training-step counts for BC at the largest demo count (e.g. "10000
# 25000 100000": runs bc-d20-s10000 ...), each trained from scratch with its own schedule: BC's budget curve, printed
# in the table, not written as rows. The trainings run side by side on the card; when
# the same command runs again, every run resumes from its checkpoints and one with its eval file is skipped.
# The diffusion student of the largest demo count also evaluates the expert (--eval-teacher) on its goals and
# resets, which BC's and the other student's evaluations share (same seed, goals and eval envs); DAgger's differ.
# Runs and logs: runs/f4/; the rows (teacher, teacher_success, student, demos_per_goal, split, success, episodes,
# sampler, device, date) also go to runs/f4/students.json, e.g. for results/students_default.json.
set -u
if [ -z "${EXPERT:-}" ] || [ ! -f "${EXPERT}/config.json" ]; then
  echo "set EXPERT to an expert's run directory (ppo_expert.py --out-dir, holding config.json and checkpoints/)," \
       "for example EXPERT=runs/experts_vs_union/union" >&2
  exit 2
fi
STEPS=${STEPS:-50000}
IMPL=${IMPL:-jax}
SAMPLER=${SAMPLER:-ddpm}
DEMOS=${DEMOS:-"5 20"}
MEAN_SAMPLES=${MEAN_SAMPLES:-0}
MIN_EPISODES=${MIN_EPISODES:-500}
DATA=${DATA:-data/default}
EXTRA=${EXTRA:-}
STUDENT_EXTRA=${STUDENT_EXTRA:-}
EVAL_ENVS=${EVAL_ENVS:-4096}
BC_CURVE=${BC_CURVE:-}
PY=${PYTHON:-python}
ROOT=runs/f4
export XLA_PYTHON_CLIENT_PREALLOCATE=${XLA_PYTHON_CLIENT_PREALLOCATE:-false}
mkdir -p "$ROOT"
# the episodes per goal that give each split MIN_EPISODES, the splits the expert has, its training and test goals
read -r EPISODES SPLITS GOALS < <("$PY" - "$EXPERT/config.json" "$MIN_EPISODES" <<'PYEOF'
import json, math, sys
c = json.load(open(sys.argv[1]))
train, test = c["train_goals"], c["test_goals"]
print(math.ceil(int(sys.argv[2]) / min(len(train), len(test) or len(train))), "train,test" if test else "train",
      *train, *test)
PYEOF
)
IFS=, read -ra splits <<< "$SPLITS"
common=(--data "$DATA" --impl "$IMPL" --no-progress $EXTRA)
evals=(--eval-episodes "$EPISODES" --eval-splits "${splits[@]}" --eval-goals $GOALS $STUDENT_EXTRA)
run() {  # name, then the command's arguments; EVAL_FILE (default eval.json) marks a finished run
  local name=$1 done=${EVAL_FILE:-eval.json}; shift
  [ -f "$ROOT/$name/$done" ] && { echo "$name: $done finished before" >> "$ROOT/$name.log"; return; }
  "$PY" "$@" >> "$ROOT/$name.log" 2>&1
  echo "$name: exit $?" >> "$ROOT/$name.log"
}
run demos demos.py "${common[@]}" --expert-run "$EXPERT" --per-goal 20 --max-rounds 10 --out-dir "$ROOT/demos"
last=${DEMOS##* }
learn=("${common[@]}" "${evals[@]}" --eval-envs "$EVAL_ENVS" --demos-dir "$ROOT/demos")  # BC's and the student's
for n in $DEMOS; do
  run "bc-d$n" -m baselines.bc "${learn[@]}" --demos "$n" --train-steps "$STEPS" --out-dir "$ROOT/bc-d$n" &
  dp=(diffusion_student.py "${learn[@]}" --demos "$n" --train-steps "$STEPS" --sampler "$SAMPLER"
      --out-dir "$ROOT/dp-d$n")
  [ "$n" = "$last" ] && dp+=(--eval-teacher)
  {
    run "dp-d$n" "${dp[@]}"
    # the finished student evaluated again (its training is not repeated) with the mean of MEAN_SAMPLES sequences
    [ "$MEAN_SAMPLES" -gt 0 ] && [ -f "$ROOT/dp-d$n/eval.json" ] && EVAL_FILE="eval_mean$MEAN_SAMPLES.json" \
      run "dp-d$n" "${dp[@]}" --action-samples "$MEAN_SAMPLES" --eval-file "eval_mean$MEAN_SAMPLES.json"
  } &
done
# BC's budget curve: the largest demo count again at each of BC_CURVE's step counts (each run its own schedule)
for steps in $BC_CURVE; do
  run "bc-d$last-s$steps" -m baselines.bc "${learn[@]}" --demos "$last" --train-steps "$steps" \
      --out-dir "$ROOT/bc-d$last-s$steps" &
done
# DAgger with the BC student: 5 iterations x 4 episodes per goal (20, Table III's largest demo budget)
run dagger -m baselines.dagger "${common[@]}" "${evals[@]}" --expert-run "$EXPERT" \
    --train-steps "$STEPS" --out-dir "$ROOT/dagger" &
wait
for f in "$ROOT"/*.log; do echo "== $(tail -1 "$f")"; done
BC_CURVE="$BC_CURVE" "$PY" - "$ROOT" "$MEAN_SAMPLES" "$EXPERT" $DEMOS <<'PYEOF'
import json, os, pathlib, sys
import students
root, k, expert, demos = pathlib.Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4:]
rows = [(f"{m}-d{n}", "eval.json") for n in demos for m in ("bc", "dp")] + [("dagger", "eval.json")]
rows += [(f"dp-d{n}", f"eval_mean{k}.json") for n in demos] if k > 0 else []
rows += [(f"bc-d{demos[-1]}-s{s}", "eval.json") for s in os.environ["BC_CURVE"].split()]  # printed, not rows
teacher_path = root / f"dp-d{demos[-1]}" / "eval.json"
teacher = json.loads(teacher_path.read_text()).get("teacher") if teacher_path.exists() else None
results = []
for run, file in rows[:2 * len(demos) + 1]:  # the machine-readable rows: each student's own policy
    if (root / run / file).exists():
        kind = {"bc": "bc", "dp": "diffusion", "dagger": "dagger"}[run.split("-")[0]]
        results += students.result_rows(root / run, file, student=kind, teacher=expert,  # DAgger's resets are its own
                                        demos_per_goal=int(run.split("-d")[1]) if kind != "dagger" else None,
                                        teacher_report=teacher if kind != "dagger" else None)
(root / "students.json").write_text(json.dumps({"rows": results}, indent=1) + "\n")
print("| student | training goals | test goals |\n| --- | --- | --- |")
if teacher:
    cells = [f"{100 * teacher[s]['success']:.1f}% ({teacher[s]['num_goals']} goals, the students' resets)"
             if teacher.get(s) else "-" for s in ("train", "test")]
    print(f"| the expert {expert} | " + " | ".join(cells) + " |")
for run, file in rows:
    path, name = root / run / file, run + (f", mean of {k} samples" if file != "eval.json" else "")
    if not path.exists():
        print(f"| {name} | - | - |")
        continue
    r, cells = json.loads(path.read_text()), []
    for split in ("train", "test"):
        s = r.get(split)
        n = r["episodes_per_goal"] * s["num_goals"] if s else 0
        cells.append(f"{100 * s['success']:.1f}% of {n} episodes ({s['num_goals']} goals)" if s else "-")
    print(f"| {name} | " + " | ".join(cells) + " |")
PYEOF
