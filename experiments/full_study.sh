#!/usr/bin/env bash
# Reproduce the full random-activation baseline study (SPEC.md section 8) and its report.
#
#   bash experiments/full_study.sh [OUT_DIR]        # default OUT_DIR: /tmp/study_full
#
# 10,000 stimulation sets from seed 0, default parameters and the default half-sine pulse, on all
# cores (about 2 minutes on the 2-core reference machine, see experiments/README.md).  The study
# is resumable: if it is interrupted, run this script again with the same OUT_DIR.  The outputs
# (about 2 MB of parquet, CSV, PNG) stay in OUT_DIR; do not commit them.
set -euo pipefail
OUT="${1:-/tmp/study_full}"

/usr/bin/time -f "study: %e s wall, %M KB max RSS" \
    brake-env study --n 10000 --seed 0 --out "$OUT"
brake-env report "$OUT"

python - "$OUT" <<'PY'
import json, sys
s = json.load(open(f"{sys.argv[1]}/study.json"))
t, c = s["timing"], s["counts"]
print(f"trials.parquet sha256 {s['files']['trials_sha256']}")
print(f"wall time {t['wall_time_s']:.1f} s (all runs {t['total_wall_time_s']:.1f} s), "
      f"{t['trials_per_second']:.1f} trials/s, {100 * t['simulation_fraction']:.1f} % in simulation")
print(f"accepted {c['accepted']} of {c['total']}, crashed {c['crashed']}, unstable {c['unstable']}")
PY
