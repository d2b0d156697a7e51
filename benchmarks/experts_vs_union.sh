#!/usr/bin/env bash
# Table I's SE vs MoE at a small scale (results/RESULTS.md, finding 3): an expert on each of two clusters of the
# default data set against one expert on their union, at an equal total step budget (each cluster expert
# STEPS env steps on ENVS envs, the union's expert 2 x STEPS on 2 x ENVS envs: the same number of updates), all
# three side by side on one GPU, upright resets by default (NOMINAL=1, as section 1's single-goal runs; NOMINAL=0.2
# is the paper's), deterministic evaluation on every training and test goal of the clusters at the end (64
# episodes per goal).
#
#   CLUSTERS="8 9" bash benchmarks/experts_vs_union.sh                    # 3821568 steps each, 256 envs
#   CLUSTERS="8 9" STEPS=2048000 LIMIT=460 bash benchmarks/experts_vs_union.sh   # fewer steps, in 460 s pieces
#   CLUSTERS="8 9" ENVS=4096 STEPS=40000000 LIMIT=400 bash benchmarks/experts_vs_union.sh  # 16384 envs in all
#
# CLUSTERS has no default: cluster_ae.py's ids differ between installs (results/cluster_ae_default.md), so read
# the clusters from runs/cluster_ae/default/cluster_table.md (or copy in the clusters.npz of the results you
# follow: results/clusters_default_2026-12-21/ has finding 3's), and with upright resets pick clusters whose
# training goals clear the table with the object upright (results/RESULTS.md, section 3).
#
# LIMIT (seconds) stops every run at a checkpoint after that much wall time (ppo_expert.py --time-limit); the
# same command continues them, and skips a run that has its eval.json (delete it to train that run further).
# IMPL picks the MJX backend (jax, the default, or warp: ppo_expert.py --impl).
# PYTHON names the interpreter (default: python). FT_STEPS (default 0: none) adds Table I's MoEF (sub) once the
# union's expert has finished: an expert per cluster fine-tuned from it (ppo_expert.py --init-from) for FT_STEPS
# env steps on ENVS envs, evaluated like the others, and their mixture in the summary. Runs and logs:
# runs/experts_vs_union/{cA,cB,union} (and {cA,cB}-ft).
set -u
if [ -z "${CLUSTERS:-}" ]; then
  echo "set CLUSTERS to two cluster ids of data/default/clusters.npz, for example CLUSTERS='8 9'" \
       "(runs/cluster_ae/default/cluster_table.md lists them)" >&2
  exit 2
fi
read -r A B <<< "$CLUSTERS"
STEPS=${STEPS:-3821568}
ENVS=${ENVS:-256}
NOMINAL=${NOMINAL:-1}
LIMIT=${LIMIT:-0}
IMPL=${IMPL:-jax}
PY=${PYTHON:-python}
ROOT=runs/experts_vs_union
# three processes on one GPU: each takes memory as it needs it instead of JAX's default 75% of the card at start
export XLA_PYTHON_CLIENT_PREALLOCATE=${XLA_PYTHON_CLIENT_PREALLOCATE:-false}
mkdir -p "$ROOT"
common=(--data data/default --nominal-orientation-prob "$NOMINAL" --eval-episodes 64 --eval-envs 1024 --max-to-keep 1
        --impl "$IMPL" --no-progress)
[ "$LIMIT" != 0 ] && common+=(--time-limit "$LIMIT")
train() {  # name, then ppo_expert.py's arguments; a run with an eval.json has finished and is kept as it is
  local name=$1; shift
  [ -f "$ROOT/$name/eval.json" ] && { echo "$name: finished before" >> "$ROOT/$name.log"; return; }
  "$PY" ppo_expert.py "$@" "${common[@]}" --out-dir "$ROOT/$name" >> "$ROOT/$name.log" 2>&1
  echo "$name: exit $?" >> "$ROOT/$name.log"
}
train "c$A" --cluster "$A" --num-envs "$ENVS" --total-timesteps "$STEPS" &
train "c$B" --cluster "$B" --num-envs "$ENVS" --total-timesteps "$STEPS" &
train union --cluster "$A,$B" --num-envs $((2 * ENVS)) --total-timesteps $((2 * STEPS)) &
wait
names=("c$A" "c$B" union)
FT_STEPS=${FT_STEPS:-0}
if [ "$FT_STEPS" != 0 ] && [ -f "$ROOT/union/eval.json" ]; then  # MoEF: the cluster experts fine-tuned from it
  for c in "$A" "$B"; do
    train "c$c-ft" --cluster "$c" --init-from "$ROOT/union" --num-envs "$ENVS" --total-timesteps "$FT_STEPS" &
  done
  wait
  names+=("c$A-ft" "c$B-ft")
fi
for name in "${names[@]}"; do
  echo "== $name: $(tail -1 "$ROOT/$name.log")"
  [ -f "$ROOT/$name/metrics.jsonl" ] && tail -1 "$ROOT/$name/metrics.jsonl" | cut -c1-300
done
# success over each split's goals: every cluster expert's, the mixture's (each goal by its cluster's expert, so
# weighted by goal count) and the union's
"$PY" - "$ROOT" "c$A" "c$B" <<'PYEOF'
import json, pathlib, sys
a, b = sys.argv[2:]
runs = {n: pathlib.Path(sys.argv[1]) / n / "eval.json" for n in (a, b, "union", f"{a}-ft", f"{b}-ft")}
reports = {n: json.loads(p.read_text()) for n, p in runs.items() if p.exists()}
for split in ("train", "test"):
    rows = {n: [g["success"] for g in (r.get(split) or {}).get("per_goal", [])] for n, r in reports.items()}
    for mixture, (x, y) in {"mixture": (a, b), "MoEF mixture": (f"{a}-ft", f"{b}-ft")}.items():
        if x in rows and y in rows:
            rows[mixture] = rows[x] + rows[y]
    print(split, {n: f"{100 * sum(v) / len(v):.1f}% of {len(v)} goals" for n, v in rows.items() if v})
PYEOF
