#!/usr/bin/env bash
# The rank stage's evidence gate (min_relative_evidence) swept on three simulated sorties: persons found and
# false candidates per flight minute for each value (docs/tracking.md, "The evidence gate").
#   bash benchmarks/gate_sweep.sh [OUT_DIR]      (default out/gate; ~15 min on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-out/gate}
MA=.venv/bin/mission-analyzer
mkdir -p "$OUT"
for s in 7 11 13; do
  m=$OUT/mission-s$s
  dur=90; [ "$s" = 13 ] && dur=60
  [ -f "$m/mission.json" ] || "$MA" -q simulate --out "$m" --seed "$s" --duration "$dur" --force
  for g in 0.0 0.3 0.4 0.5 0.6; do
    cfg=$OUT/gate-$g.toml   # sar-default's [rank] table with one value changed
    { printf '[pipeline]\nname = "gate-%s"\n\n' "$g"
      awk '/^\[rank\]/{f=1} f&&/^\[/&&!/^\[rank\]/{f=0} f' pipelines/sar-default.toml \
        | sed "s/^min_relative_evidence = [0-9.]*/min_relative_evidence = $g/"; } > "$cfg"
    "$MA" -q run "$m/sortie.mp4" --out "$OUT/s$s-g$g" --pipeline "$cfg" --force
    echo "seed $s gate $g: $("$MA" evaluate "$OUT/s$s-g$g" --truth "$m/truth" | grep -E '^persons found|^missed|^candidates:' | tr '\n' ' ')"
  done
done
