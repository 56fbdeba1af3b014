#!/usr/bin/env bash
# The detectors on simulated sorties (docs/detectors.md): each pipeline's [detect] with sar-default's other
# stages, run and evaluated on seed 7 (the demo mission) and seed 11.
#   bash benchmarks/detectors_on_sorties.sh [OUT_DIR]      (default out/det-demo; ~10 min on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/det-demo}
MA=.venv/bin/mission-analyzer
for p in sar-default examples/hotspot-plain.toml sar-learned sar-cascade; do
  n=$(basename "$p" .toml)
  for s in 7 11; do
    m=$OUT/mission-s$s
    [ -f "$m/mission.json" ] || "$MA" -q simulate --out "$m" --seed "$s" --force
    "$MA" -q run "$m/sortie.mp4" --out "$OUT/$n-s$s" --pipeline "$p" --force
    echo "== $n seed $s"
    "$MA" evaluate "$OUT/$n-s$s" --truth "$m/truth" | head -7
  done
done
