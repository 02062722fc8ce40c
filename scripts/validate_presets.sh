#!/usr/bin/env bash
# Compare search presets on seeded random-reset episodes (validation: never the evaluation's fixed init states).
#
#   scripts/validate_presets.sh OUT_DIR "TASK:SEED ..." "VARIANT ..." [BUDGET] [POLICY]
#
# A VARIANT is a search preset (PRESET), or LABEL=HEAD_DIR: the `paper` preset (or $PRESET) searching with that
# value head instead of the policy's own. Runs `vvlaps run --planner vvlaps --reset-seed SEED` for every
# (task, seed) x variant, two episodes at a time (as the grid runs them), one JSON per episode in OUT_DIR (an
# episode already there is skipped: rerun to resume), then prints and writes OUT_DIR/summary.md and summary.json.
set -euo pipefail
out=${1:?OUT_DIR}
episodes=${2:?'"TASK:SEED ..."'}
presets=${3:?'"PRESET ..."'}
budget=${4:-60}
policy=${5:-compact:libero_object_weak}
suite=${SUITE:-libero_object}
mkdir -p "$out"
export MUJOCO_GL=${MUJOCO_GL:-egl} PYOPENGL_PLATFORM=${PYOPENGL_PLATFORM:-egl} OMP_NUM_THREADS=1
labels=""  # set here, not in the loop below: a pipeline's loop runs in a subshell
for p in $presets; do labels="$labels ${p%%=*}"; done
for p in $presets; do
  label=${p%%=*}
  case $p in
    *=*) args="--preset ${PRESET:-paper} --value ${p#*=}" ;;
    *) args="--preset $p" ;;
  esac
  for e in $episodes; do
    f="$out/${label}_t${e%%:*}_s${e##*:}.json"
    [ -s "$f" ] || echo "${e%%:*} ${e##*:} $f $args"
  done
done | xargs -r -P 2 -L 1 sh -c 't=$0 s=$1 o=$2; shift 2; vvlaps run --suite '"$suite"' --policy '"$policy"' \
  --planner vvlaps --budget '"$budget"' --task "$t" --reset-seed "$s" --out "$o" "$@" | tail -n 1'
python3 - "$out" "$labels" <<'EOF'
import json, sys
from pathlib import Path

out, presets = Path(sys.argv[1]), sys.argv[2].split()
rows = {}
for f in sorted(out.glob("*.json")):
    if f.name.startswith("summary"):
        continue
    r = json.loads(f.read_text())
    preset = f.name.rsplit("_t", 1)[0]
    ds = r["decision_stats"]
    rows.setdefault(preset, []).append({
        "task": r["task_id"], "reset_seed": r["reset_seed"], "success": r["success"],
        "root_level_timeout": r["root_level_timeout"], "wall_s": r["wall_time_s"],
        "iterations": sum(d["iterations"] for d in ds), "max_depth": max((d["max_depth"] for d in ds), default=0),
    })
lines = ["| variant | episodes | successes | root-level timeouts | iterations / episode | max depth (mean) |",
         "|---|---:|---:|---:|---:|---:|"]
for p in presets:
    rs = rows.get(p, [])
    if not rs:
        continue
    n = len(rs)
    lines.append(f"| {p} | {n} | {sum(r['success'] for r in rs)} | {sum(r['root_level_timeout'] for r in rs)} | "
                 f"{sum(r['iterations'] for r in rs) / n:.1f} | {sum(r['max_depth'] for r in rs) / n:.1f} |")
(out / "summary.md").write_text("\n".join(lines) + "\n")
(out / "summary.json").write_text(json.dumps(rows, indent=2) + "\n")
print("\n".join(lines))
EOF
