#!/usr/bin/env bash
# The one prepared GPU check, for a machine with a GPU and no Rust toolchain (a session
# lent a device machine): verify the GPU engine against the CPU engine on real hardware
# and benchmark it, in one call. Run from the repository root with the binary built here
# (cargo build --release) and carried along:
#
#   carry: [".gl", "target/release/mc-study"]
#   command: bash scripts/device_check.sh
#
# It fails fast, with a message, when the binary is missing or was built from another
# shaders/step.wgsl than the tree's; prints the binary's hash and the adapter and refuses
# an adapter that is not Vulkan; runs every step under a timeout; and exits non-zero if
# any step fails. .gl may hold the Vulkan loader's .deb files where the machine lacks
# them. Everything printed also goes to $OUT/device_check.txt.
#
# Settings (environment):
#   ADAPTER   adapter name to ask for (default NVIDIA; `llvmpipe` runs it on lavapipe)
#   QUICK=1   small sizes and 1 s runs (what CI runs on lavapipe, about a minute)
#   B         the binary (default ./target/release/mc-study)
#
# Run time on a data-centre GPU, by the sizes below: the verifies take well under a
# minute; the 1 s benchmark about 1e11 instance-steps, the 8 s one 1.1e11, the three
# workgroup sizes 262 144 runs of 1 s each, 7.9e10 (at the ~1e10 instance-steps/s the
# kernel is estimated at, some 30 s in all), plus the CPU engine's part (2048 runs of 1 s
# and of 8 s on all cores, about 10 s): a few minutes in all, and each step is cut off by
# its timeout (at most 90 s per verify, 120 and 180 s for the two benchmarks, 60 s per workgroup size).
set -uo pipefail
ADAPTER="${ADAPTER:-NVIDIA}"
B="${B:-./target/release/mc-study}"
out="${OUT:-/tmp}/device_check.txt"
failed=0

main() {
  echo "device check: adapter ${ADAPTER}, $(date -u +%Y-%m-%dT%H:%M:%SZ)"
  if [ ! -x "$B" ]; then
    echo "FAIL: no binary at $B: build it with \`cargo build --release\` and carry target/release/mc-study"
    return 2
  fi
  if ! "$B" shader | cmp -s - shaders/step.wgsl; then
    echo "FAIL: $B was built from another shaders/step.wgsl than this tree's: rebuild it (cargo build --release) and carry it again"
    return 2
  fi
  echo "binary: $(sha256sum "$B" | cut -c1-16)…  ($("$B" --version))"
  if ls .gl/*.deb >/dev/null 2>&1; then
    for f in .gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
  fi
  if [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
    export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
  fi
  command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
  # The adapter, from a run of one instance; only Vulkan is what the engine is built for.
  local probe
  probe=$(timeout 60 "$B" bench --instances 1 --duration 0.01 --gpu 1 --adapter "$ADAPTER" 2>&1)
  local rc=$?
  local adapter
  adapter=$(printf '%s\n' "$probe" | sed -n 's/^GPU engine on \(.*\), workgroups of .*/\1/p')
  if [ $rc -ne 0 ] || [ -z "$adapter" ]; then
    printf '%s\n' "$probe"
    echo "FAIL: no adapter matching \`${ADAPTER}\` could run the engine (exit $rc)"
    return 2
  fi
  echo "adapter: $adapter"
  case "$adapter" in
    *Vulkan*) ;;
    *) echo "FAIL: the adapter is not a Vulkan one ($adapter): the numbers would not be the engine's"; return 2 ;;
  esac

  local d1=1 d8=8 sizes="1000,10000,100000,1000000" long="262144,1048576" cpu=2048 short=()
  if [ "${QUICK:-0}" = 1 ]; then
    d1=0.2 d8=1 sizes="256,1024" long="2048" cpu=128 short=(--set sim.duration=1.0 --set sim.window=0.5)
  fi
  # Run by run where backlash is off (paper sweep; the rigid arm); the randomized study
  # without a gap, then by distribution where backlash is active.
  step 90 "$B" verify studies/paper_delay_sweep.toml --adapter "$ADAPTER" "${short[@]}"
  step 90 "$B" verify studies/quickstart.toml --adapter "$ADAPTER" --set plant.transmission=rigid "${short[@]}"
  step 90 "$B" verify studies/gain_delay.toml --samples 3 --adapter "$ADAPTER" \
    --set 'random."plant.alpha"={dist="uniform",min=0.0,max=0.0}' "${short[@]}"
  step 90 "$B" verify studies/quickstart.toml --adapter "$ADAPTER" "${short[@]}"
  # Throughput: the CPU engine on all cores against the GPU engine, short and 8 s runs.
  step 120 "$B" bench --instances "$cpu" --duration "$d1" --gpu "$sizes" --adapter "$ADAPTER"
  step 180 "$B" bench --instances "$cpu" --duration "$d8" --gpu "$long" --adapter "$ADAPTER"
  # Other workgroup sizes (the shader's WG override; results must not change): one verify,
  # and the kernel's rate at the first long size.
  MC_STUDY_WORKGROUP=256 step 90 "$B" verify studies/paper_delay_sweep.toml --adapter "$ADAPTER" "${short[@]}"
  for wg in 32 128 256; do
    MC_STUDY_WORKGROUP=$wg step 60 "$B" bench --instances 16 --duration "$d1" --gpu "${long%%,*}" --adapter "$ADAPTER"
  done
  if [ $failed -ne 0 ]; then
    echo "FAIL: $failed step(s) failed"
    return 1
  fi
  echo "PASS: every step"
}

# Runs a step under a timeout of $1 seconds; a failure (or a verify that does not PASS)
# is counted, and the remaining steps still run.
step() {
  local limit=$1
  shift
  echo "+ $*"
  local t0=$SECONDS
  local log
  log=$(timeout "$limit" "$@" 2>&1)
  local rc=$?
  printf '%s\n' "$log"
  if [ $rc -eq 124 ]; then
    echo "FAIL: timed out after ${limit} s"
    failed=$((failed + 1))
  elif [ $rc -ne 0 ]; then
    echo "FAIL: exit $rc"
    failed=$((failed + 1))
  elif [ "$2" = verify ] && ! printf '%s\n' "$log" | grep -q '^PASS'; then
    echo "FAIL: verify did not pass"
    failed=$((failed + 1))
  fi
  echo "  ($((SECONDS - t0)) s)"
}

mkdir -p "$(dirname "$out")"
main 2>&1 | tee "$out"
exit "${PIPESTATUS[0]}"
