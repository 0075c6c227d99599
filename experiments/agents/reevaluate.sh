#!/usr/bin/env bash
# Evaluate every stored run (final model) and every baseline again on today's defaults and
# compare the 50 held-out returns with the stored ones (eval/episodes.csv): after a change of
# the physics defaults this says whether the stored results still stand.
#
#   bash experiments/agents/reevaluate.sh STUDY_DIR [OUT_DIR]      # default OUT_DIR: /tmp/reeval
#
# STUDY_DIR: a 10,000-set study of today's defaults (bash experiments/full_study.sh DIR).
# Prints one line per folder; the new evaluations stay in OUT_DIR.
set -uo pipefail
cd "$(dirname "$0")/../.."
STUDY="$1"
OUT="${2:-/tmp/reeval}"
R=experiments/agents/runs
compare() {
python - "$1" "$2" <<'PY'
import sys, pandas as pd, numpy as np
a = pd.read_csv(f"{sys.argv[1]}/episodes.csv"); b = pd.read_csv(f"{sys.argv[2]}/episodes.csv")
col = "episode_return"
same = bool((a[col].to_numpy() == b[col].to_numpy()).all())
print(f"{sys.argv[1]}: stored {a[col].mean():.6f} final-defaults {b[col].mean():.6f} "
      f"identical {same} max|diff| {float(np.abs(a[col] - b[col]).max()):.3g}", flush=True)
PY
}
for run in "$R"/*-seed*; do
  [ -f "$run/eval/episodes.csv" ] || continue
  n=$(basename "$run")
  brake-env evaluate "$run" --episodes 50 --study "$STUDY" --out "$OUT/$n" > /dev/null 2>&1
  compare "$run/eval" "$OUT/$n"
done
for folder in "$R"/random-* "$R"/cmaes-*; do
  [ -f "$folder/evaluation.json" ] || continue
  n=$(basename "$folder")
  env=${n#*-}; env=${env%-random}
  options=()
  [[ "$n" == *-random ]] && options=(--env-option randomize_context=true)
  brake-env evaluate --baseline "${n%%-*}" --env "$env" "${options[@]}" --episodes 50 \
    --study "$STUDY" --out "$OUT/$n" > /dev/null 2>&1
  compare "$folder" "$OUT/$n"
done
