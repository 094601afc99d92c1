#!/usr/bin/env bash
# The one prepared GPU check, for a session that is lent a device machine
# (the `device` tool): verify the GPU engine against the CPU engine on real hardware and
# benchmark it, in one call. Run from the repository root, e.g. with the device tool:
#
#   carry: [".gl", "target/release/mc-study"]     (build the binary here first:
#                                                  cargo build --release)
#   command: bash scripts/device_check.sh
#
# .gl holds the Vulkan loader's .deb files where the machine lacks them (see the device
# tool's README). Everything printed also goes to $OUT/device_check.txt.
set -uo pipefail
out="${OUT:-/tmp}/device_check.txt"
{
  if ls .gl/*.deb >/dev/null 2>&1; then
    for f in .gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
  fi
  if [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
    export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
  fi
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>&1 || true
  B=./target/release/mc-study
  if [ ! -x "$B" ]; then cargo build --release 2>&1 | tail -2; fi
  set -x
  # Run by run where backlash is off; the randomized study with its conditioning probe.
  "$B" verify studies/paper_delay_sweep.toml --adapter NVIDIA
  "$B" verify studies/gain_delay.toml --samples 3 --adapter NVIDIA \
    --set 'random."plant.alpha"={dist="uniform",min=0.0,max=0.0}'
  # By distribution where backlash is active.
  "$B" verify studies/quickstart.toml --adapter NVIDIA
  # Throughput: CPU on 2048 instances (all cores), GPU from 1e3 to 1e6 instances, 1 s each.
  "$B" bench --instances 2048 --duration 1 --gpu 1000,10000,100000,1000000 --adapter NVIDIA
} 2>&1 | tee "$out"
