#!/usr/bin/env bash
# A paper-matched compact-VLA bundle for one LIBERO suite: demonstrations, a training length chosen on seeded
# random-reset validation (never on the fixed init states), one evaluation on init states 0-9, value data from
# init states 0, 3, 6, 9, the value head, the library and the value report.
#
#   scripts/suite_bundle.sh SUITE TARGET_PERCENT      e.g. scripts/suite_bundle.sh libero_spatial 81
#
# TARGET_PERCENT is the reactive success of the paper's Octo on that suite (Neary et al., Table 1: object 37,
# spatial 81, goal 88, libero_10 38, libero_90 57). Every step is skipped when its output exists, so a stopped
# run resumes where it stopped. Knobs (environment): OUT (build/assets), PER_TASK demos per task (50: 10 left
# libero_spatial at 8-12 % after 1500 steps, docs/design.md), EVERY steps between validations (1000), MAX_STEPS the
# cosine schedule's length (10000, the strong libero_object bundle's), VAL random resets per task per
# validation (5), VALUE_EPISODES episodes per value init state (6: 0 noise-free, the rest with arm noise), NAME the
# bundle's name (SUITE; compact_NAME), MAX_DEMOS demos per task used for training (all), TAG the folder name of the
# training run, the reports and the build (NAME; another TAG for another PER_TASK or MAX_STEPS, so that a run never
# resumes or reuses another's: the bundle lands in OUT/builds/TAG/compact_NAME),
# DART the std of the arm-action noise of as many more demonstrations per task, from fresh resets (seed 1), each
# step labelled with the expert's noise-free action (`demos generate --labels clean`; unset: none), trained on
# beside the others (the library keeps to the noise-free ones),
# TEXT_NORM the compact VLA's instruction map (none: the raw embeddings; whiten: `train-policy --text-norm`),
# TEXT_TOKENS the per-token instruction embeddings it reads besides the pooled one (`train-policy --text-tokens`; 0),
# GRIPPER_LEVELS 2 (open / closed) or 3 (open, half open, closed: `train-policy --gripper-levels`; 2),
# MOVE_FROM_START 1: the frames before each demonstration's first motion learn that motion (`--move-from-start`),
# TASKS the task ids the bundle is built and measured on (all; libero_90: its 10 sampled tasks, `docs/design.md`),
# UNSEEN the ones among them built without demonstrations (the shipped libero_90 bundle: 6, built before the
# expert could open that drawer; a rebuild can leave UNSEEN unset): no demos
# are tried for them, the policy never sees their instructions, its validations run them with
# --allow-suite-mismatch, and the chosen checkpoint's config.json lists them as `evaluated_unseen`, so that the
# bundle's evaluation, value rollouts and grid row run them without that flag, counted as they come out (the
# paper's Octo ran all ten), while any other instruction it never saw is still refused.
# A build whose best validation misses the target by more than 10 points stops there (exit 3), before the
# evaluation and the value data: add demonstrations or steps and run it again under another TAG. One whose
# evaluation lands outside the target's ±10 points stops after it (exit 4). A finished build writes the bundle's
# MODEL_CARD.md (`scripts/model_card.py`) from its reports and the wall time of each step (timings.jsonl).
set -euo pipefail
SUITE=$1
TARGET=$2
given=$(for v in NAME TAG PER_TASK EVERY MAX_STEPS VAL VALUE_EPISODES MAX_DEMOS DART TEXT_NORM TEXT_TOKENS GRIPPER_LEVELS MOVE_FROM_START TASKS UNSEEN; do
  [ -z "${!v:-}" ] || printf '%s=%s ' "$v" "${!v}"; done)  # (the model card's rebuild line)
OUT=${OUT:-build/assets}
PER_TASK=${PER_TASK:-50}
EVERY=${EVERY:-1000}
MAX_STEPS=${MAX_STEPS:-10000}
VAL=${VAL:-5}
VALUE_EPISODES=${VALUE_EPISODES:-6}
name=${NAME:-$SUITE}
MAX_DEMOS=${MAX_DEMOS:-}
TEXT_NORM=${TEXT_NORM:-none}
TEXT_TOKENS=${TEXT_TOKENS:-0}
GRIPPER_LEVELS=${GRIPPER_LEVELS:-2}
DART=${DART:-}
TASKS=${TASKS:-}
tasks=(${TASKS:+--tasks "$TASKS"})
unseen=(${UNSEEN:+--allow-suite-mismatch})  # the validations' checkpoints do not list them
demo_tasks=("${tasks[@]}")
if [ -n "${UNSEEN:-}" ]; then
  [ -n "$TASKS" ] || { echo "UNSEEN needs TASKS (the task ids the bundle is built on)" >&2; exit 2; }
  demo_tasks=(--tasks "$(python -c 'import sys; u = sys.argv[2].split(","); print(",".join(t for t in sys.argv[1].split(",") if t not in u))' "$TASKS" "$UNSEEN")")
fi
demos="$OUT/${SUITE}_fast_${PER_TASK}${TASKS:+_tasks}.hdf5"  # (one TASKS set per suite and OUT)
dart="$OUT/${SUITE}_fast_${PER_TASK}${TASKS:+_tasks}_dart${DART}.hdf5"
tag=${TAG:-$name}
run="$OUT/runs/$tag"               # the training run (resumable) and a copy of it at every validation
reports="$OUT/reports/$tag"
# The chosen checkpoint and its value data, per TAG too: keyed by NAME, a rebuild under another TAG skipped its own
# choice and took the previous build's checkpoint (and resumed its value rollouts), found under the same name.
build="$OUT/builds/$tag"
mkdir -p "$run" "$reports" "$build"
# The success rate, in whole percent, of an eval-policy report.
percent() { python -c "import json,sys; print(round(100*json.load(open(sys.argv[1]))['success_rate']))" "$1"; }
# Each step's wall time, for the model card's cost line (a resumed build adds the pieces it ran again).
timed() {
  local step=$1 t0=$SECONDS
  shift
  "$@"
  printf '{"step": "%s", "seconds": %d}\n' "$step" $((SECONDS - t0)) >>"$reports/timings.jsonl"
}

[ -f "$demos" ] || timed demonstrations vvlaps demos generate --suite "$SUITE" "${demo_tasks[@]}" --per-task "$PER_TASK" --render fast --seed 0 \
  --workers 2 --out "$demos"
[ -z "$DART" ] || [ -f "$dart" ] || timed "DART demonstrations" vvlaps demos generate --suite "$SUITE" "${demo_tasks[@]}" \
  --per-task "$PER_TASK" --render fast --seed 1 --noise "$DART" --labels clean --workers 2 --out "$dart"
training_data=("$demos" ${DART:+"$dart"})

# Validation: train in EVERY-step pieces of one MAX_STEPS schedule; after each, random-reset success. Stop once two
# validations in a row are above TARGET + 10 (more training only moves away from the target).
above=0
for ((s = EVERY; s <= MAX_STEPS; s += EVERY)); do
  val="$reports/val_$s.json"
  if [ ! -f "$val" ]; then
    # Up to step s, from wherever the run stands: stopped during a validation, the run is at s already, and
    # another --stop-after EVERY would have trained on to s + EVERY and validated that as s.
    at=$(python -c "import json,sys; print(json.load(open(sys.argv[1]))['step'])" "$run/train/train_state.json" \
      2>/dev/null || echo 0)
    ((at >= s)) || timed training vvlaps train-policy --data "${training_data[@]}" --out "$run/train" --steps "$MAX_STEPS" \
      --stop-after $((s - at)) --checkpoint-every "$EVERY" --seed 0 --threads 2 --text-norm "$TEXT_NORM" \
      --text-tokens "$TEXT_TOKENS" --gripper-levels "$GRIPPER_LEVELS" \
      ${MAX_DEMOS:+--max-demos-per-task "$MAX_DEMOS"} ${MOVE_FROM_START:+--move-from-start}
    rm -rf "$run/step_$s" && cp -r "$run/train" "$run/step_$s"
    timed validation vvlaps eval-policy --policy "$run/step_$s" --suite "$SUITE" "${tasks[@]}" "${unseen[@]}" --random-resets "$VAL" --workers 2 --out "$val"
  fi
  rate=$(percent "$val")
  echo "[$name] validation after $s steps: $rate % (target $TARGET %)"
  if ((rate > TARGET + 10)); then above=$((above + 1)); else above=0; fi
  ((above >= 2)) && break
done

# The validated step count closest to the target (the fewer steps on a tie), written down with every rate.
choice="$reports/choice.json"
python - "$reports" "$TARGET" "$choice" <<'EOF'
import json, pathlib, sys
reports, target, out = pathlib.Path(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
rates = {int(p.stem[4:]): 100 * json.loads(p.read_text())["success_rate"] for p in reports.glob("val_*.json")}
best = min(rates, key=lambda s: (abs(rates[s] - target), s))
json.dump({"target_percent": target, "validation_percent": dict(sorted(rates.items())), "chosen_steps": best},
          open(out, "w"), indent=1)
print(f"chosen: {best} steps ({rates[best]:.0f} % on validation, target {target:.0f} %)")
EOF
read -r steps miss < <(python -c "import json,sys; d=json.load(open(sys.argv[1])); s=d['chosen_steps']
print(s, int(abs(d['validation_percent'][str(s)] - d['target_percent']) > 10))" "$choice")
if ((miss)); then
  echo "[$name] no validated step count within 10 points of $TARGET % (see $choice): more demonstrations (PER_TASK) or steps (MAX_STEPS), under another TAG" >&2
  exit 3
fi
ck="$build/compact_$name"
if [ ! -f "$ck/model.safetensors" ]; then
  rm -rf "$ck" && cp -r "$run/step_$steps" "$ck"
  rm -f "$ck/optimizer.safetensors" "$ck/train_state.json"  # training state: not shipped
  # The UNSEEN tasks' instructions, so that the bundle runs on them without --allow-suite-mismatch (the grid's
  # libero_90 row) while every other unseen instruction is still refused.
  [ -z "${UNSEEN:-}" ] || python - "$ck/config.json" "$SUITE" "$UNSEEN" <<'EOF'
import json, sys
from vvlaps.sim.suites import suite_instructions
path, suite, unseen = sys.argv[1:]
meta = json.load(open(path))
meta["evaluated_unseen"] = [suite_instructions(suite)[int(t)] for t in unseen.split(",")]
open(path, "w").write(json.dumps(meta, indent=2) + "\n")
EOF
fi
# Evaluated once, on the fixed init states.
[ -f "$reports/eval.json" ] || timed evaluation vvlaps eval-policy --policy "$ck" --suite "$SUITE" "${tasks[@]}" \
  --init-states 0-9 --workers 2 --out "$reports/eval.json"
# Outside the paper's band the bundle is not paper-matched: stop before the value data (~20-30 min) is spent on it.
rate=$(percent "$reports/eval.json")
if ((rate > TARGET + 10 || rate < TARGET - 10)); then
  echo "[$name] evaluated at $rate %, outside $TARGET ± 10 % ($reports/eval.json): not paper-matched; report it and build again under another TAG" >&2
  exit 4
fi
[ -f "$build/$name.value.h5" ] || timed "value rollouts" vvlaps collect --policy "$ck" --suite "$SUITE" "${tasks[@]}" --init-states 0,3,6,9 \
  --episodes-per-state "$VALUE_EPISODES" --out "$build/$name.value.h5"
[ -f "$build/$name.heldout.h5" ] || timed "held-out rollouts" vvlaps collect --policy "$ck" --suite "$SUITE" "${tasks[@]}" --init-states 1,2,4,5,7,8 \
  --episodes-per-state 1 --out "$build/$name.heldout.h5"
[ -f "$ck/value_head/value_head.safetensors" ] || timed "value head" vvlaps train-value --data "$build/$name.value.h5" \
  --out "$ck/value_head" --policy "$ck"
[ -f "$ck/library.npy" ] || timed library vvlaps build-library --rollouts "$build/$name.value.h5" "$demos" --k 2000 \
  --out "$ck/library.npy"
[ -d "$reports/value" ] || timed "value report" vvlaps value-report --head "$ck/value_head" --data "$build/$name.value.h5" \
  --heldout "$build/$name.heldout.h5" --out "$reports/value"
python "$(dirname "$0")/model_card.py" "$ck" "$reports" --suite "$SUITE" --target "$TARGET" \
  --command "${given}scripts/suite_bundle.sh $SUITE $TARGET"
echo "bundle in $ck (reports in $reports); copy it to src/vvlaps/assets/ to ship it"
