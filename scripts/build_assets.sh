#!/usr/bin/env bash
# Rebuild the shipped compact-VLA bundles (src/vvlaps/assets/compact_*) from nothing but this repository.
# Measured on 2 CPU cores: demos ~45 min, training ~76 min (strong) + ~6 min (weak), and per bundle: value
# rollouts ~30 min, the head, library and report ~5 min, the reactive evaluation ~10 min; the weak head's two
# refinement rounds ~20 min.
# `make assets` runs it; OUT=... chooses where the intermediate files go (~5 GB of demonstrations).
set -euo pipefail
OUT=${OUT:-build/assets}
SUITE=libero_object
mkdir -p "$OUT/reports"  # vvlaps creates the files and folders it is given, not their parents
vvlaps demos generate --suite $SUITE --per-task 50 --render fast --seed 0 --out "$OUT/object_fast_50.hdf5"
vvlaps train-policy --data "$OUT/object_fast_50.hdf5" --out "$OUT/compact_libero_object" --steps 10000 --seed 0
# Deliberately weaker, for planning experiments: 1 demonstration per task, 700 steps on 1 thread (the step count
# chosen on seeded random resets, `eval-policy --random-resets 5`: 50 %, never on the fixed init states).
# Its own 10-per-task file (the same seeds as the first 10 of the 50) feeds its library.
vvlaps demos generate --suite $SUITE --per-task 10 --render fast --seed 0 --out "$OUT/object_fast_10.hdf5"
vvlaps train-policy --data "$OUT/object_fast_10.hdf5" --out "$OUT/compact_libero_object_weak" --steps 700 \
  --max-demos-per-task 1 --seed 0 --threads 1
for name in libero_object libero_object_weak; do
  ck="$OUT/compact_$name"
  k=3  # episodes per init state: episode 0 noise-free, 1-2 with seeded arm-action noise
  demos=$([ $name = libero_object ] && echo object_fast_50 || echo object_fast_10)
  # Value data from the paper's init states 0, 3, 6, 9; held-out rollouts from the other six for the report.
  vvlaps collect --policy "$ck" --suite $SUITE --init-states 0,3,6,9 --episodes-per-state $k --out "$OUT/$name.value.h5"
  vvlaps collect --policy "$ck" --suite $SUITE --init-states 1,2,4,5,7,8 --episodes-per-state 1 \
    --out "$OUT/$name.heldout.h5"
  vvlaps train-value --data "$OUT/$name.value.h5" --out "$ck/value_head" --policy "$ck"
  # The library: this policy's successful rollouts plus the expert demonstrations (2000 medoids need > 2000 chunks).
  vvlaps build-library --rollouts "$OUT/$name.value.h5" "$OUT/$demos.hdf5" --k 2000 --out "$ck/library.npy"
  vvlaps value-report --head "$ck/value_head" --data "$OUT/$name.value.h5" --heldout "$OUT/$name.heldout.h5" \
    --out "$OUT/reports/$name"
  vvlaps eval-policy --policy "$ck" --suite $SUITE --init-states 0-9 --out "$OUT/reports/$name/eval.json"
  rm -f "$ck/optimizer.safetensors" "$ck/train_state.json"  # training state: not shipped
done
# The weak bundle's default head: the paper's, refined twice on V-VLAPS's own searches (seeded random resets; it
# became the default on random-reset validation, MODEL_CARD.md); the paper's head stays as value_head_paper.
ck="$OUT/compact_libero_object_weak"
mv "$ck/value_head" "$ck/value_head_paper"
vvlaps refine-value --policy "$ck" --head "$ck/value_head_paper" --data "$OUT/libero_object_weak.value.h5" \
  --out "$OUT/refine_weak" --rounds 2 --episodes-per-task 6 --budget 60 --heldout "$OUT/libero_object_weak.heldout.h5"
cp -r "$OUT/refine_weak/round_2/value_head" "$ck/value_head"
echo "bundles in $OUT/compact_*; copy them to src/vvlaps/assets/ to ship them"

# The paper-matched bundles of the five-suite table (`vvlaps grid --preset paper-cpu`), each with the knobs it
# was built with (`vvlaps.policies.registry.BUILDABLE_BUNDLES`, one source for them); each takes ~1.5-2.5 h.
# A build whose validation or evaluation misses its target stops with exit 3 or 4 (`scripts/suite_bundle.sh`):
# that bundle is then not rebuilt, and the others still are.
export OUT
python - <<'PY' | while read -r cmd; do env $cmd || echo "not rebuilt: $cmd (exit $?)" >&2; done
from vvlaps.policies.registry import BUILDABLE_BUNDLES, shipped_bundles
for name, cmd in BUILDABLE_BUNDLES.items():
    if name in shipped_bundles():  # only those that ship: the others have not met their band yet
        print(cmd)
PY
echo "paper-matched bundles in $OUT/builds/*/compact_*; copy them to src/vvlaps/assets/ to ship them"
