#!/usr/bin/env bash
# The full agent runs of issue 9, one after another, committing each run's small result files
# (run.json, eval.csv, evaluations, the evaluation folders) as soon as it finishes, so that an
# interruption loses at most the run in progress.  Rerunning resumes: finished runs are skipped
# by `brake-env train` and re-evaluated only when their evaluation is missing.
#
#   bash experiments/agents/run_all.sh STUDY_DIR [SEEDS...]     # default seeds: 0 1 2
set -euo pipefail
cd "$(dirname "$0")/../.."
STUDY="$1"; shift
SEEDS="${*:-0 1 2}"
R=experiments/agents/runs
mkdir -p "$R"

commit() {   # commit only the given paths, retrying while another git process holds the lock
  local message="$1"; shift
  for _ in 1 2 3 4 5; do
    git add -f -- "$@" && git commit -q -m "$message" -- "$@" && return 0
    sleep 5
  done
  echo "could not commit $*" >&2
}

small_files() {   # the run's files worth keeping in git (no checkpoints, no TensorBoard logs)
  find "$1" -maxdepth 2 \( -name run.json -o -name eval.csv -o -name evaluations.npz \) -print
  find "$1" -maxdepth 1 -type d -name 'eval*' -print
}

RANDOM="--env-option randomize_context=true"

baseline() {   # baseline ENV NAME SUFFIX [ENV OPTIONS...]
  local env="$1" name="$2" suffix="$3"; shift 3
  local out="$R/$name-$env$suffix"
  if [ ! -f "$out/evaluation.json" ]; then
    brake-env evaluate --baseline "$name" --env "$env" "$@" --episodes 50 --study "$STUDY" \
      --out "$out"
    commit "agents: $name baseline on $env$suffix (50 held-out episodes)" "$out"
  fi
}

train_and_evaluate() {   # train_and_evaluate ALGO ENV SUFFIX SEED [ENV OPTIONS...]
  local algo="$1" env="$2" suffix="$3" seed="$4"; shift 4
  local run="$R/$algo-$env$suffix-seed$seed"
  local start
  start=$(date +%s)
  brake-env train --algo "$algo" --env "$env" "$@" --seed "$seed" --out "$run" --no-progress
  if [ ! -f "$run/eval-best/evaluation.json" ]; then
    brake-env evaluate "$run" --episodes 50 --study "$STUDY" --out "$run/eval"
    brake-env evaluate "$run" --model best --episodes 50 --study "$STUDY" --out "$run/eval-best"
    # shellcheck disable=SC2046
    commit "agents: $algo on $env$suffix, seed $seed ($(( $(date +%s) - start )) s with evaluation)" \
      $(small_files "$run")
  fi
}

for env in BrakePosture-v0 BrakeCrash-v0; do
  baseline "$env" random ""
  baseline "$env" cmaes ""
done
for env in BrakePosture-v0 BrakeCrash-v0; do
  for algo in ppo sac; do
    for seed in $SEEDS; do
      train_and_evaluate "$algo" "$env" "" "$seed"
    done
  done
done
# randomised contexts (50 held-out contexts; CMA-ES searches each one: about 15 minutes)
# shellcheck disable=SC2086
baseline BrakePosture-v0 random -random $RANDOM
# shellcheck disable=SC2086
baseline BrakePosture-v0 cmaes -random $RANDOM
for algo in ppo sac; do
  for seed in $SEEDS; do
    # shellcheck disable=SC2086
    train_and_evaluate "$algo" BrakePosture-v0 -random "$seed" $RANDOM
  done
done
python - "$R" <<'PY'
import json, sys
from pathlib import Path
runs = Path(sys.argv[1])
levels = {label: {name: json.loads((runs / f"{name}-{folder}" / "evaluation.json").read_text())
                  ["mean_return"] for name in ("cmaes", "random")}
          for label, folder in (("BrakePosture-v0", "BrakePosture-v0"),
                                ("BrakeCrash-v0", "BrakeCrash-v0"),
                                ("BrakePosture-v0 (randomised context)",
                                 "BrakePosture-v0-random"))}
(runs / "levels.json").write_text(json.dumps(levels, indent=2) + "\n")
PY
python experiments/agents/plot_curves.py "$R"
commit "agents: learning curves and results table" "$R"
