#!/usr/bin/env bash
# Runs the vcan test suites inside small qemu VMs (the host kernel has no CAN).
#
# This script installs the host tools the VM needs (hil/vm/deps.sh, shared with
# scripts/test.sh) and runs `cargo xtask vm` (the crate xtask/), which builds the guest
# payload, packs the initramfs, boots each suite and prints a summary ending in the line
# "vm: N passed, M failed". The exit code is non-zero if any entry failed. What a suite
# is, the PMSM_VM_* settings and what the harness does: hil/vm/README.md.
#
# Environment (all optional):
#   PMSM_VM_SUITE         one suite file             (all of them: suite.txt, suite-icount.txt)
#   PMSM_VM_CACHE         kernel cache               ($HOME/.cache/pmsm-hil/vm)
#   PMSM_VM_TARGET_DIR    cargo target dir           (target/vm)
#   PMSM_VM_OUT           results                    (<target dir>/out[-<suite>])
#   PMSM_VM_TIMEOUT       seconds for boot + suite   (900)
#   PMSM_VM_TEST_TIMEOUT  seconds per guest entry    (600)
#   PMSM_VM_MEM           guest memory, MiB          (512)
#   PMSM_VM_CPUS          guest CPUs                 (2, or the suite's "vm cpus=")
#   PMSM_VM_ICOUNT        qemu -icount argument      (none, or the suite's "vm icount=")
#   PMSM_VM_CMDLINE       extra guest kernel parameters
#   PMSM_VM_KERNEL_PKG    kernel package             (what linux-image-amd64 depends on)
#   PMSM_GUEST_<NAME>     exported as <NAME> in the guest
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source-path=SCRIPTDIR/..
# shellcheck source=hil/vm/deps.sh
. "$repo/hil/vm/deps.sh"

fail() {
    echo "vcan-vm: error: $*" >&2
    echo "vm: 0 passed, 1 failed"
    exit 1
}

pmsm_ensure_apt qemu-system-x86:qemu-system-x86_64 busybox-static:/bin/busybox \
    can-utils:candump xz-utils:xz || fail "cannot install the VM's host tools"
if ldd /bin/busybox 2>/dev/null | grep -q '=>'; then
    # The dynamic "busybox" package is installed; busybox-static replaces it.
    pmsm_apt_install busybox-static || fail "/bin/busybox is dynamically linked; the guest needs busybox-static"
fi
# The kernel package is looked up with apt-cache: make sure it has package lists.
[[ -n "${PMSM_VM_KERNEL_PKG:-}" ]] || pmsm_apt_lists_ready || true
command -v cargo >/dev/null || fail "cargo not found"

# `cargo xtask vm`, from any working directory (relative PMSM_VM_* paths stay relative
# to it).
exec cargo run --quiet --manifest-path "$repo/Cargo.toml" --package xtask -- vm "$@"
