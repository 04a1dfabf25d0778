#!/usr/bin/env bash
# Copies the small outputs of a finished results folder into a reference-run folder of the
# repository: REPORT.md, summary.json, config.json, timing*.json, the figures and every CSV
# (per-iteration rows of each exploration cell, the trials, the yardstick, the speed study,
# Q3's table, gate runs' verdicts and 𝔘 per terrain, Q4's oracle gates and fitted bicycles, the appendix's tables and dataset-free
# outputs) — not the models, episodes or
# datasets. Adds machine.json: the CPU model, core count and ISA flags of this machine (run it
# on the machine that produced the folder).
#
#   scripts/reference-run.sh results docs/reference-run/quick
set -euo pipefail
src=${1:?usage: reference-run.sh RESULTS DEST}
dest=${2:?usage: reference-run.sh RESULTS DEST}
[ -f "$src/REPORT.md" ] || { echo "error: $src has no REPORT.md (run \`experiments report --out $src\`)" >&2; exit 1; }
rm -rf "$dest"
mkdir -p "$dest"
dest=$(cd "$dest" && pwd)
cd "$src"
find . \( -name 'REPORT.md' -o -name 'summary.json' -o -name 'config.json' -o -name 'timing*.json' \
    -o -name '*.svg' -o -name '*.csv' -o -path './safe/gates.json' -o -path './safe/mechanism.json' \
    -o -path './wheeled/*/gates.json' -o -path './wheeled/*/bicycle.json' \) \
    ! -name 'dataset.csv' ! -path './wheeled/*/config.json' -print0 |
  while IFS= read -r -d '' f; do
    mkdir -p "$dest/$(dirname "$f")"
    cp "$f" "$dest/$f"
  done
cd - > /dev/null
cpu=$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')
cores=$(nproc)
isa=$(grep -m1 '^flags' /proc/cpuinfo | tr ' ' '\n' | grep -E '^(avx2|fma|avx512f|avx512_bf16|amx_tile)$' | sort -u | paste -sd, -)
printf '{\n  "cpu": "%s",\n  "cores": %s,\n  "isa": "%s",\n  "copied": "%s"\n}\n' \
  "$cpu" "$cores" "$isa" "$(date -u +%Y-%m-%dT%H:%M:%SZ)" > "$dest/machine.json"
du -sh "$dest"
