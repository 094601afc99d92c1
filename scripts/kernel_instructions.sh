#!/usr/bin/env bash
# The CPU engine's instructions, counted (docs/engines.md, "Fewer instructions"): on a
# shared host, timings move by more than most single changes gain, while instruction
# counts are deterministic. Builds mc-study with line tables (into target/lines), runs a
# 64-instance × 0.5 s study (320 000 instance-steps, adrc_predictor, backlash circle) on
# one thread under callgrind, and prints the kernel's instructions (`lanes::run_*`, with
# the per-sample work inlined into it), per instance-step, and their split by the
# innermost function of this crate each instruction was inlined from (`addr2line -i`).
#
#   scripts/kernel_instructions.sh            # build, count, attribute
#   TOP=60 scripts/kernel_instructions.sh     # more rows
#
# Needs valgrind, binutils (addr2line) and python3. Env: TOP (rows shown, default 30),
# KEEP (a folder to keep callgrind's output in; default a temporary one, removed after).
set -euo pipefail
cd "$(dirname "$0")/.."
TOP=${TOP:-30}
for t in valgrind addr2line python3; do
  command -v "$t" >/dev/null || { echo "kernel_instructions.sh needs $t" >&2; exit 1; }
done
CARGO_PROFILE_RELEASE_DEBUG=line-tables-only cargo build --release --target-dir target/lines >&2
BIN=target/lines/release/mc-study
W=${KEEP:-$(mktemp -d)}
[ -n "${KEEP:-}" ] || trap 'rm -rf "$W"' EXIT
mkdir -p "$W"
cat > "$W/count.toml" <<'TOML'
[study]
name = "count"
samples = 64
controllers = ["adrc_predictor"]
[sim]
duration = 0.5
[random]
"plant.m2" = { dist = "uniform", min = 0.55, max = 0.65 }
TOML
valgrind --tool=callgrind --dump-instr=yes --callgrind-out-file="$W/callgrind.out" \
  "$BIN" run "$W/count.toml" --out "$W/out" --force --threads 1 --instances none \
  >/dev/null 2>"$W/valgrind.log"
python3 - "$W/callgrind.out" "$BIN" "$TOP" "$(pwd)/src" <<'PY'
import collections, re, subprocess, sys
out, binary, top, src = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
STEPS = 64 * 5000  # instances × plant steps (0.5 s at h = 1e-4)
names, costs, pos, last = {}, collections.Counter(), None, None
in_kernel = skip = False
for line in open(out):
    line = line.rstrip("\n")
    if line.startswith("positions:"):
        pos = line.split()[1:]
        last = [0] * len(pos)
        continue
    m = re.match(r"^(c?fn)=\((\d+)\)(?: (.*))?$", line)
    if m:
        if m.group(3):
            names[m.group(2)] = m.group(3)
        if m.group(1) == "fn":
            in_kernel = re.search(r"engine::lanes::run_(avx512|avx2|baseline)$", names.get(m.group(2), "")) is not None
        continue
    if line.startswith("calls="):
        skip = True  # the next cost line is the call's inclusive cost
        continue
    if not line or not (line[0].isdigit() or line[0] in "+-*"):
        continue
    parts = line.split()
    vals = []
    for k, p in enumerate(parts[: len(pos)]):
        if p == "*":
            vals.append(last[k])
        elif p[0] in "+-":
            vals.append(last[k] + (1 if p[0] == "+" else -1) * int(p[1:], 0))
        else:
            vals.append(int(p, 0))
    last = vals
    if skip:
        skip = False
        continue
    if in_kernel and len(parts) > len(pos):
        costs[vals[0]] += int(parts[len(pos)])
total = sum(costs.values())
if total == 0:
    sys.exit("no kernel instructions found (is lanes::run_* inlined away?)")
addrs = sorted(costs)
lines = subprocess.run(["addr2line", "-a", "-i", "-f", "-C", "-e", binary] + [hex(a) for a in addrs],
                       capture_output=True, text=True, check=True).stdout.split("\n")
chains, cur, i = {}, None, 0
while i < len(lines):
    if lines[i].startswith("0x"):
        cur = int(lines[i], 16)
        chains[cur] = []
        i += 1
    elif lines[i] and i + 1 < len(lines):
        chains[cur].append((lines[i], lines[i + 1]))
        i += 2
    else:
        i += 1
by_fn = collections.Counter()
for a, c in costs.items():
    ours = [f for f, loc in chains.get(a, []) if loc.startswith(src)]
    by_fn[re.sub(r"<.*", "", ours[0]).split("::")[-1] if ours else "(outside src)"] += c
print(f"kernel: {total:,} instructions, {total / STEPS:.0f} per instance-step")
for f, c in by_fn.most_common(top):
    print(f"{100 * c / total:6.2f} %  {f}")
PY
