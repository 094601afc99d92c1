#!/usr/bin/env bash
# The scale benchmark: runs studies/scale.toml (100 cells of short runs, one controller) at
# each size in RUNS and prints, per size, the runs per second (integration alone, and end
# to end: integration, writing the results folder and drawing the report) and the peak
# resident memory of the process, then how the peak grew with the run count. The memory
# must not grow with the number of runs (README, "How big a study can be").
#
#   scripts/scale_bench.sh                       # 1e6 and 1e7 runs, backend auto
#   RUNS="100000 1000000" BACKEND=gpu scripts/scale_bench.sh
#   RUNS=1000000 TABLES="csv parquet none" scripts/scale_bench.sh
#
# Env: BIN (default target/release/mc-study), RUNS (multiples of 100), BACKEND (cpu, gpu,
# auto), TABLES (the per-run table's forms to run each size with, `--instances`: csv,
# parquet, none; default csv), OUT (where the results folders go; default a temporary
# folder, removed after).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release/mc-study}
RUNS=${RUNS:-"1000000 10000000"}
BACKEND=${BACKEND:-auto}
TABLES=${TABLES:-csv}
if [[ -z "${OUT:-}" ]]; then
  OUT=$(mktemp -d)
  trap 'rm -rf "$OUT"' EXIT
fi
if [[ ! -x "$BIN" ]]; then
  echo "scale_bench: $BIN is missing: build it with cargo build --release" >&2
  exit 2
fi
printf '%-10s %-8s %-10s %-14s %-14s %-9s %s\n' runs table wall_s "runs/s (int.)" "runs/s (e2e)" peak_MiB table_MB
first_peak=""
for n in $RUNS; do
for table in $TABLES; do
  if (( n % 100 != 0 || n == 0 )); then
    echo "scale_bench: $n is not a positive multiple of 100 (the study has 100 cells)" >&2
    exit 2
  fi
  log="$OUT/run-$n.log"
  t0=$(date +%s.%N)
  if ! "$BIN" run studies/scale.toml --set "study.samples=$((n / 100))" \
      --backend "$BACKEND" --instances "$table" --out "$OUT/scale-$n" --force 2>"$log" >/dev/null; then
    echo "scale_bench: the run of $n runs failed:" >&2
    tail -5 "$log" >&2
    exit 1
  fi
  t1=$(date +%s.%N)
  line=$(grep '^done in' "$log")
  int_s=$(sed -E 's/^done in ([0-9.]+) s.*/\1/' <<<"$line")
  peak=$(sed -E 's/.*peak memory ([0-9]+) MiB.*/\1/' <<<"$line")
  got=$(sed -E 's/.* of ([0-9]+) runs diverged.*/\1/' <<<"$line")
  if [[ "$got" != "$n" ]]; then
    echo "scale_bench: asked for $n runs, the run made $got" >&2
    exit 1
  fi
  bytes=0
  for f in "$OUT/scale-$n"/instances.csv "$OUT/scale-$n"/instances.parquet; do
    if [[ -f "$f" ]]; then bytes=$(stat -c %s "$f"); fi
  done
  awk -v n="$n" -v t="$table" -v a="$t0" -v b="$t1" -v i="$int_s" -v p="$peak" -v s="$bytes" \
    'BEGIN { w = b - a; printf "%-10d %-8s %-10.1f %-14.3e %-14.3e %-9d %.1f\n", n, t, w, n / i, n / w, p, s / 1e6 }'
  rm -rf "$OUT/scale-$n"
  if [[ -z "$first_peak" ]]; then
    first_peak=$peak
  else
    awk -v a="$first_peak" -v b="$peak" 'BEGIN { printf "peak memory %.2fx (%+d MiB) the first run'"'"'s\n", b / a, b - a }'
  fi
done
done
