#!/usr/bin/env bash
# The whole method once, at a tiny scale, on a CPU (about 14 minutes on 2 cores from a fresh clone, install included):
#   data -> goal clusters -> a PPO expert -> its demonstrations -> the diffusion student (and BC beside it)
#   -> their evaluation on the same goals and resets -> a small table and a video.
# Every step is one of the scripts a GPU-scale run uses, with small settings; rerunning continues or reuses.
#
#   bash first_run.sh            # writes runs/first/
#
# The expert is shipped, not trained here: PPO needs millions of env steps (on 2 cores, hours; on a GPU,
# minutes). assets/first/expert/ is the compact record of an expert trained on the CPU for 3.5M env steps on
# one goal (goal 640 of the default data set, a power drill held for use, upright resets), continued for 4096
# steps on this data set (where that goal is number 31); `ppo_expert.py` continues from such a record, and here
# only evaluates it. Train your own: python ppo_expert.py --data data/first --goals 31 --nominal-orientation-prob 1
set -euo pipefail
cd "$(dirname "$0")"
OUT=runs/first
DATA=data/first
EPISODES=64  # evaluation episodes per goal (seeded: student and BC see the same resets)
ENVS=64      # one env batch for every rollout: the env step compiles once and is reused (compilation cache)
mkdir -p "$OUT" data
t0=$SECONDS
say() { printf '\n== [%3d s] %s\n' $((SECONDS - t0)) "$*"; }

say "1/7 data: 6 objects of the default data set (4 hammers, 2 power drills) with their 33 validated goals"
[ -f "$DATA/meta.json" ] || cp -r assets/first/data "$DATA"

say "2/7 goal clusters: PointNet++ autoencoder on hand-object point clouds, then K-Means (cluster_ae.py)"
python cluster_ae.py --data "$DATA" --k 3 --epochs 20 --batch-size 16 --no-progress

say "3/7 the PPO expert (shipped record, evaluated here; ppo_expert.py)"
mkdir -p "$OUT/expert"
for f in config.json record.npz; do [ -f "$OUT/expert/$f" ] || cp "assets/first/expert/$f" "$OUT/expert/$f"; done
python ppo_expert.py --data "$DATA" --goals 31 --nominal-orientation-prob 1.0 --init-std 0.8 \
    --num-envs 256 --num-steps 8 --num-epochs 5 --no-normalize-value --total-timesteps 4096 --updates-per-call 1 \
    --eval-episodes $EPISODES --eval-envs $ENVS --out-dir "$OUT/expert"

say "4/7 demonstrations: the expert's successful episodes, student observations and actions (demos.py)"
python demos.py --data "$DATA" --expert-run "$OUT/expert" --per-goal 50 --num-envs $ENVS --max-rounds 2 \
    --out-dir "$OUT/demos"

say "5/7 the diffusion-policy student on 50 demos, then evaluated (diffusion_student.py)"
# Chi et al.'s transformer at 2 layers of 128 (the paper's: 8 of 256) for 3000 steps: what 2 cores train in about
# 3 minutes. That is about a tenth of what this goal's student needs to succeed (4 x 128 for 12000 steps: 44-48%,
# results/RESULTS.md section 4), so here it does not yet; on a GPU, train it at the paper's size.
python diffusion_student.py --data "$DATA" --demos-dir "$OUT/demos" --demos 50 --n-layer 2 --n-emb 128 \
    --batch-size 128 --learning-rate 1e-3 --warmup-steps 200 --train-steps 3000 --steps-per-call 500 \
    --sampler ddim --inference-steps 10 --eval-splits train --eval-episodes $EPISODES --eval-envs $ENVS \
    --eval-teacher --out-dir "$OUT/student"  # --eval-teacher: the expert too, on the student's goals and resets

say "6/7 BC on the same 50 demos, the same evaluation (baselines/bc.py)"
python -m baselines.bc --data "$DATA" --demos-dir "$OUT/demos" --demos 50 --train-steps 5000 --warmup-steps 500 \
    --eval-splits train --eval-episodes $EPISODES --eval-envs $ENVS --out-dir "$OUT/bc"

say "7/7 a small table, and a video of the expert and of the student (videos.py)"
python - "$OUT" <<'EOF'
import json, math, pathlib, sys
out = pathlib.Path(sys.argv[1])
rows = ["| policy | run | success on goal 31 (95% interval) |", "| --- | --- | --- |"]
student = json.loads((out / "student" / "eval.json").read_text())
for name, run, report in (("PPO expert (teacher), on the student's resets", "expert", student["teacher"]),
                          ("diffusion student, 50 demos", "student", student),
                          ("BC, 50 demos", "bc", json.loads((out / "bc" / "eval.json").read_text()))):
    p, n = report["train"]["success"], student["episodes_per_goal"] * report["train"]["num_goals"]
    half = 1.96 * math.sqrt(p * (1 - p) / n) if n else float("nan")
    rows.append(f"| {name} | {out / run} | {100 * p:.1f}% +- {100 * half:.1f} ({n} episodes) |")
(out / "table.md").write_text("\n".join(rows) + "\n")
print("\n".join(rows))
EOF
python videos.py "$OUT/expert" --goals 31 --episodes 1 --out-dir "$OUT/videos/expert"
python videos.py "$OUT/student" --goals 31 --episodes 1 --out-dir "$OUT/videos/student"

say "done in $((SECONDS - t0)) s. Open:"
cat <<EOF
  $OUT/table.md              expert, diffusion student and BC, 64 episodes each on goal 31
  $OUT/videos/expert/        an episode of the expert (MP4; the goal grasp drawn as a green ghost hand)
  $OUT/videos/student/       an episode of the diffusion student
  $OUT/*/eval.json           per-goal success and final distances to the goal
  runs/cluster_ae/first/          the goal clusters' table and a PCA picture of the autoencoder's codes
  tensorboard --logdir runs       training curves (pip install -e ".[tensorboard]")
Next, the default data set and the GPU-scale commands: README, "The design card's three commands".
EOF
