#!/usr/bin/env bash
# Runs the vcan test suite inside a small qemu VM (the host kernel has no CAN).
#
# What it does:
#   1. builds the guest payload listed in hil/vm/suite.txt (static release binaries,
#      --target x86_64-unknown-linux-gnu, feature-gated vcan tests, shell scripts);
#   2. fetches Debian's stock kernel package once (apt-get download) and caches the kernel
#      and the CAN modules outside the repository;
#   3. packs an initramfs: busybox, the modules, candump/cansend/canplayer/cangen with
#      their libraries, the payload, /init = hil/vm/init.sh;
#   4. boots it under TCG; the guest brings up vcan0 and vcan1, runs the suite and
#      reports each entry through marker lines on the serial console, sends the files
#      the tests wrote back as a tar.gz on a second serial port, and powers off;
#   5. unpacks those files into <out>/guest/<entry>/, runs the suite's host checks and
#      prints a summary ending in the line "vm: N passed, M failed".
# Without PMSM_VM_SUITE it runs every suite, one VM boot each, in this order:
#   hil/vm/suite.txt         the guest's clock is the host's (2 CPUs, multi-threaded TCG);
#   hil/vm/suite-icount.txt  the guest's clock counts its own instructions (qemu -icount):
#                            what a period costs no longer depends on the shared host's load;
# and ends with the line "vm: N passed, M failed" over all of them.
# Exits non-zero if any entry fails, an entry or the suite never finishes, the files do not
# come back intact, or qemu runs past the timeout.
#
# Suite file format: see the top of hil/vm/suite.txt. To add a vcan test: give the crate
# a feature "vcan", gate a test file with #![cfg(feature = "vcan")], add
# "test <package> vcan" to the suite.
#
# Environment (all optional):
#   PMSM_VM_SUITE         one suite file             (all of them, see above)
#   PMSM_VM_CACHE         kernel cache               ($HOME/.cache/pmsm-hil/vm)
#   PMSM_VM_TARGET_DIR    cargo target dir           (target/vm)
#   PMSM_VM_OUT           results                    (<target dir>/out[-<suite>])
#   PMSM_VM_TIMEOUT       seconds for boot + suite   (900)
#   PMSM_VM_TEST_TIMEOUT  seconds per guest entry    (600)
#   PMSM_VM_MEM           guest memory, MiB          (512)
#   PMSM_VM_CPUS          guest CPUs                 (2, or the suite's "vm cpus=")
#   PMSM_VM_ICOUNT        qemu -icount argument      (none, or the suite's "vm icount=")
#   PMSM_VM_CMDLINE       extra guest kernel parameters (see vm_cmdline below)
#   PMSM_VM_KERNEL_PKG    kernel package             (what linux-image-amd64 depends on)
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source-path=SCRIPTDIR/..
# shellcheck source=hil/vm/deps.sh
. "$repo/hil/vm/deps.sh"

export CARGO_TARGET_DIR="${PMSM_VM_TARGET_DIR:-$repo/target/vm}"
all_suites=("$repo/hil/vm/suite.txt" "$repo/hil/vm/suite-icount.txt")

# No suite named: run each in its own VM, one after the other, and add up their counts.
if [[ -z "${PMSM_VM_SUITE:-}" ]]; then
    total_passed=0 total_failed=0 results=()
    suite_log="$(mktemp)"
    trap 'rm -f "$suite_log"' EXIT
    for one in "${all_suites[@]}"; do
        name="$(basename "$one" .txt)"
        echo "vcan-vm: === suite $name"
        rc=0
        PMSM_VM_SUITE="$one" "${BASH_SOURCE[0]}" 2>&1 | tee "$suite_log" || rc=$?
        counts="$(grep '^vm: ' "$suite_log" | tail -n1 || true)"
        if [[ "$counts" =~ ^vm:\ ([0-9]+)\ passed,\ ([0-9]+)\ failed$ ]]; then
            total_passed=$((total_passed + BASH_REMATCH[1]))
            total_failed=$((total_failed + BASH_REMATCH[2]))
            # A suite that failed without counting a failure still failed once.
            ((rc == 0 || BASH_REMATCH[2] > 0)) || total_failed=$((total_failed + 1))
        else
            total_failed=$((total_failed + 1))
        fi
        results+=("$name: ${counts:-vm: no count} (exit $rc)")
    done
    echo
    echo "=== vcan VM suites"
    printf '  %s\n' "${results[@]}"
    echo "vm: $total_passed passed, $total_failed failed"
    ((total_failed == 0))
    exit
fi

suite="$PMSM_VM_SUITE"
suite_name="$(basename "$suite" .txt)"
cache="${PMSM_VM_CACHE:-$HOME/.cache/pmsm-hil/vm}"
if [[ "$suite_name" == suite ]]; then
    out="${PMSM_VM_OUT:-$CARGO_TARGET_DIR/out}"
else
    out="${PMSM_VM_OUT:-$CARGO_TARGET_DIR/out-${suite_name#suite-}}"
fi
vm_timeout="${PMSM_VM_TIMEOUT:-900}"
test_timeout="${PMSM_VM_TEST_TIMEOUT:-600}"
vm_mem="${PMSM_VM_MEM:-512}"
vm_cpus="${PMSM_VM_CPUS:-2}"
# Extra guest kernel parameters. None by default: the real-time set-up of
# docs/realtime.md (isolcpus=1 nohz_full=1 rcu_nocbs=1 irqaffinity=0
# preempt=full) made the free-running loop's wake-ups later under TCG, not
# earlier (docs/realtime.md, "Under plain TCG").
vm_cmdline="${PMSM_VM_CMDLINE-}"
vm_icount="${PMSM_VM_ICOUNT-}"
guest_env=() # "NAME=value" from the suite's env lines
env_word="^[A-Z][A-Z0-9_]*=[^'[:space:]]*\$"
triple=x86_64-unknown-linux-gnu
guest_modules=(can can-raw can-dev vcan)
can_tools=(candump cansend canplayer cangen)
marker='@@PMSM-VM'

say() { echo "vcan-vm: $*"; }
die() {
    echo "vcan-vm: error: $*" >&2
    echo "vm: 0 passed, 1 failed"
    exit 1
}

for n in "$vm_timeout" "$test_timeout" "$vm_mem" "$vm_cpus"; do
    [[ "$n" =~ ^[1-9][0-9]*$ ]] || die "timeouts, memory and cpus must be positive integers (got '$n')"
done
[[ -f "$suite" ]] || die "no suite file $suite"

pmsm_ensure_apt qemu-system-x86:qemu-system-x86_64 busybox-static:/bin/busybox \
    can-utils:candump xz-utils:xz || die "cannot install the VM's host tools"
for tool in cargo python3 dpkg-deb gzip timeout md5sum; do
    command -v "$tool" >/dev/null || die "$tool not found"
done
busybox=/bin/busybox
if ldd "$busybox" 2>/dev/null | grep -q '=>'; then
    # The dynamic "busybox" package is installed; busybox-static replaces it.
    pmsm_apt_install busybox-static || die "$busybox is dynamically linked; the guest needs busybox-static"
fi

# ---------------------------------------------------------------- kernel (cached)

kernel_package() {
    if [[ -n "${PMSM_VM_KERNEL_PKG:-}" ]]; then
        echo "$PMSM_VM_KERNEL_PKG"
        return
    fi
    pmsm_apt_lists_ready || return 0
    apt-cache depends linux-image-amd64 2>/dev/null |
        awk '$1 == "Depends:" && $2 ~ /^linux-image-[0-9]/ { print $2; exit }'
}

# Echoes "dep1,dep2" for a module file, from its .modinfo strings (reads it all: no SIGPIPE).
module_depends() {
    tr '\0' '\n' <"$1" | awk -F= '$1 == "depends" && !seen { print $2; seen = 1 }'
}

# Unpacks vmlinuz and the modules (with their dependencies, decompressed) into $1.
extract_kernel() { # <deb> <dest>
    local deb="$1" dest="$2" tmp
    tmp="$(mktemp -d "$cache/.x.XXXXXX")"
    dpkg-deb -x "$deb" "$tmp"
    local moddir
    moddir="$(find "$tmp/lib/modules" -mindepth 1 -maxdepth 1 -type d | head -n1)"
    [[ -n "$moddir" ]] || die "no lib/modules in $deb"
    mkdir -p "$dest/modules"
    cp "$tmp"/boot/vmlinuz-* "$dest/vmlinuz"
    basename "$moddir" >"$dest/release"

    declare -A path_of=()
    local f name
    while IFS= read -r f; do
        name="$(basename "$f")"
        name="${name%%.ko*}"
        path_of[${name//-/_}]="$f"
    done < <(find "$moddir/kernel" -name '*.ko*')

    declare -A done_=()
    local order=()
    visit() {
        local key="${1//-/_}" src plain dep
        [[ -n "${done_[$key]:-}" ]] && return 0
        src="${path_of[$key]:-}"
        [[ -n "$src" ]] || die "module $1 is not in $deb"
        plain="$dest/modules/$key.ko"
        case "$src" in
        *.ko) cp "$src" "$plain" ;;
        *.ko.xz) xz -dc "$src" >"$plain" ;;
        *.ko.gz) gzip -dc "$src" >"$plain" ;;
        *.ko.zst) zstd -qdc "$src" >"$plain" ;;
        *) die "unknown module compression: $src" ;;
        esac
        done_[$key]=1
        local deps
        deps="$(module_depends "$plain")"
        for dep in ${deps//,/ }; do visit "$dep"; done
        order+=("$key")
    }
    local m
    for m in "${guest_modules[@]}"; do visit "$m"; done
    printf '%s\n' "${order[@]}" >"$dest/modules.order"
    echo "${guest_modules[*]}" >"$dest/modules.wanted"
    rm -rf "$tmp"
}

prepare_kernel() {
    mkdir -p "$cache"
    rm -rf "$cache"/.x.* # left by an interrupted run
    local pkg dest
    pkg="$(kernel_package)"
    if [[ -z "$pkg" ]]; then
        # Offline: fall back to the newest kernel already cached.
        dest="$(find "$cache" -mindepth 1 -maxdepth 1 -type d -name 'linux-image-*' | sort -V | tail -n1)"
        [[ -n "$dest" && -f "$dest/vmlinuz" ]] || die "cannot find the kernel package (apt lists?) and nothing is cached"
        say "apt unavailable; using cached $(basename "$dest")"
        kernel_dir="$dest"
        return
    fi
    dest="$cache/$pkg"
    if [[ -f "$dest/vmlinuz" && -f "$dest/modules.order" &&
        "$(cat "$dest/modules.wanted" 2>/dev/null)" == "${guest_modules[*]}" ]]; then
        kernel_dir="$dest"
        return
    fi
    local deb
    deb="$(find "$cache" -maxdepth 1 -name "${pkg}_*.deb" | sort -V | tail -n1)"
    if [[ -z "$deb" ]]; then
        say "downloading $pkg (about 70 MB, once) into $cache"
        (cd "$cache" && apt-get download -qq -o APT::Sandbox::User=root "$pkg" </dev/null) ||
            die "apt-get download $pkg failed"
        deb="$(find "$cache" -maxdepth 1 -name "${pkg}_*.deb" | sort -V | tail -n1)"
        [[ -n "$deb" ]] || die "apt-get download left no ${pkg}_*.deb"
        # A newer kernel ABI replaces the cached one.
        find "$cache" -mindepth 1 -maxdepth 1 -name 'linux-image-*' \
            ! -name "${pkg}_*.deb" ! -name "$pkg" -exec rm -rf {} +
    fi
    rm -rf "$dest.new"
    extract_kernel "$deb" "$dest.new"
    rm -rf "$dest"
    mv "$dest.new" "$dest"
    kernel_dir="$dest"
}

# ---------------------------------------------------------------- payload

root="$CARGO_TARGET_DIR/initramfs/root"
entries=()     # guest entries: "kind<TAB>name<TAB>guest path<TAB>args"
host_checks=() # "name<TAB>path<TAB>args"
declare -A entry_seen=()

add_entry() { # <kind> <name> <guest path> <args>
    [[ -z "${entry_seen[$2]:-}" ]] || die "two suite entries are named $2"
    entry_seen[$2]=1
    entries+=("$1"$'\t'"$2"$'\t'"$3"$'\t'"$4")
}

# Lists "kind<TAB>target<TAB>src<TAB>executable" from cargo's JSON messages on stdin.
cargo_artifacts() {
    python3 -c '
import json, sys
for line in sys.stdin:
    try:
        msg = json.loads(line)
    except ValueError:
        continue
    if msg.get("reason") != "compiler-artifact" or not msg.get("executable"):
        continue
    target = msg["target"]
    if "test" in target["kind"]:
        kind = "testfile"
    elif "bin" in target["kind"] and not msg["profile"]["test"]:
        kind = "bin"
    else:
        continue
    print("\t".join((kind, target["name"], target["src_path"], msg["executable"])))
'
}

static_cargo() { # cargo subcommand and args; JSON messages on stdout
    RUSTFLAGS="-C target-feature=+crt-static" CARGO_PROFILE_RELEASE_DEBUG="${CARGO_PROFILE_RELEASE_DEBUG:-0}" \
        cargo "$@" --release --target "$triple" --message-format=json-render-diagnostics </dev/null
}

install_bin() { # <host executable>
    local exe="$1" name
    name="$(basename "$exe")"
    install -m 755 "$exe" "$root/payload/bin/$name"
    copy_libs "$exe"
    # CARGO_BIN_EXE_<name> in the test binaries points here.
    mkdir -p "$root$(dirname "$exe")"
    ln -sfn "/payload/bin/$name" "$root$exe"
}

# Copies the shared libraries an executable needs (none for static-pie binaries).
copy_libs() {
    local lib
    while read -r lib; do
        [[ -e "$root$lib" ]] && continue
        mkdir -p "$root$(dirname "$lib")"
        cp -L "$lib" "$root$lib"
    done < <(ldd "$1" 2>/dev/null | grep -o '/[^ ]*' || true)
}

features_arg() { # "-" or "" means none
    if [[ -n "$1" && "$1" != "-" ]]; then
        printf '%s\n' --features "$1"
    fi
}

build_test_line() { # <package> <features> <args>
    local package="$1" features="$2" args="$3" kind target src exe found=0
    [[ -n "$package" && -n "$features" ]] || die "suite: 'test' needs a package and features"
    say "building tests of $package (features $features) for the guest"
    local list
    # shellcheck disable=SC2046
    list="$(static_cargo test --no-run -p "$package" $(features_arg "$features") | cargo_artifacts)" ||
        die "building the tests of $package failed"
    local gate
    gate="^[[:space:]]*#!\[cfg\(.*feature[[:space:]]*=[[:space:]]*\"($(tr ',' '|' <<<"$features"))\""
    while IFS=$'\t' read -r kind target src exe; do
        [[ -n "$kind" ]] || continue
        if [[ "$kind" == bin ]]; then
            install_bin "$exe"
        elif grep -Eq "$gate" "$src"; then
            install -m 755 "$exe" "$root/payload/tests/$package.$target"
            copy_libs "$exe"
            add_entry rust "$package.$target" "/payload/tests/$package.$target" "$args"
            found=$((found + 1))
        fi
    done <<<"$list"
    ((found > 0)) || die "suite: $package has no test file gated by #![cfg(feature = \"...\")] for $features"
}

build_bin_line() { # <package> <features>
    local package="$1" features="$2" kind target src exe found=0
    [[ -n "$package" ]] || die "suite: 'bin' needs a package"
    say "building binaries of $package for the guest"
    local list
    # shellcheck disable=SC2046
    list="$(static_cargo build --bins -p "$package" $(features_arg "$features") | cargo_artifacts)" ||
        die "building the binaries of $package failed"
    while IFS=$'\t' read -r kind target src exe; do
        [[ "$kind" == bin ]] || continue
        install_bin "$exe"
        found=$((found + 1))
    done <<<"$list"
    ((found > 0)) || die "suite: $package has no binaries"
}

repo_file() { # <suite path> -> absolute path, must exist
    if [[ -n "$1" && "$1" != /* && -f "$repo/$1" ]]; then
        echo "$repo/$1"
    else
        echo "vcan-vm: error: suite: no file '$1' in the repository" >&2
        return 1
    fi
}

# "vm cpus=N icount=ARG": how this suite's VM boots. The environment's PMSM_VM_CPUS and
# PMSM_VM_ICOUNT win over the suite.
suite_vm_line() { # <line>
    local word key value
    for word in ${1#vm}; do
        key="${word%%=*}" value="${word#*=}"
        [[ "$word" == *=* && -n "$value" ]] || die "suite: 'vm' takes key=value words in: $1"
        case "$key" in
        cpus)
            [[ "$value" =~ ^[1-9][0-9]*$ ]] || die "suite: vm cpus must be a positive integer in: $1"
            [[ -n "${PMSM_VM_CPUS:-}" ]] || vm_cpus="$value"
            ;;
        icount) [[ -n "${PMSM_VM_ICOUNT+set}" ]] || vm_icount="$value" ;;
        *) die "suite: unknown vm setting '$key' in: $1" ;;
        esac
    done
}

build_payload() {
    rm -rf "$root"
    mkdir -p "$root"/{bin,sbin,usr/bin,usr/sbin,lib/modules,etc,proc,sys,dev,tmp,root,out} \
        "$root"/payload/{bin,tests,scripts,share}
    local line kind a b rest args name src
    while IFS= read -r line || [[ -n "$line" ]]; do
        line="${line%%#*}"
        read -r kind a b rest <<<"$line" || true
        [[ -n "${kind:-}" ]] || continue
        case "$kind" in
        test)
            args=""
            if [[ "${rest:-}" == "--"* ]]; then
                args="${rest#--}"
            elif [[ -n "${rest:-}" ]]; then
                die "suite: test arguments go after '--' in: $line"
            fi
            build_test_line "$a" "${b:-}" "${args# }"
            ;;
        bin) build_bin_line "$a" "${b:-}" ;;
        script)
            src="$(repo_file "$a")" || die "bad suite line: $line"
            name="$(basename "$a" .sh)"
            install -m 755 "$src" "$root/payload/scripts/$(basename "$a")"
            add_entry script "$name" "/payload/scripts/$(basename "$a")" "$(echo "${b:-} ${rest:-}" | xargs)"
            ;;
        file)
            src="$(repo_file "$a")" || die "bad suite line: $line"
            install -m 644 "$src" "$root/payload/share/$(basename "$a")"
            ;;
        vm) suite_vm_line "$line" ;;
        env)
            [[ "${a:-}" =~ $env_word && -z "${b:-}" ]] ||
                die "suite: 'env' takes one NAME=value (no spaces or quotes) in: $line"
            guest_env+=("$a")
            ;;
        host)
            repo_file "$a" >/dev/null || die "bad suite line: $line"
            host_checks+=("host:$(basename "$a" .sh)"$'\t'"$a"$'\t'"$(echo "${b:-} ${rest:-}" | xargs)")
            ;;
        *) die "suite: unknown entry kind '$kind' in: $line" ;;
        esac
    done <"$suite"
    ((${#entries[@]} > 0)) || die "suite $suite has no guest entries"
    printf '%s\n' "${entries[@]}" | tr '\t' ' ' >"$root/payload/suite.run"
}

pack_initramfs() {
    install -m 755 "$busybox" "$root/bin/busybox"
    local applet
    for applet in $("$busybox" --list); do
        [[ -e "$root/bin/$applet" ]] || ln -s busybox "$root/bin/$applet"
    done
    install -m 755 "$repo/hil/vm/init.sh" "$root/init"

    local module
    while read -r module; do
        install -m 644 "$kernel_dir/modules/$module.ko" "$root/lib/modules/$module.ko"
    done <"$kernel_dir/modules.order"
    cp "$kernel_dir/modules.order" "$root/payload/modules.order"

    local tool path
    for tool in "${can_tools[@]}"; do
        path="$(command -v "$tool")" || die "$tool not found (package can-utils)"
        install -m 755 "$path" "$root/usr/bin/$tool"
        copy_libs "$path"
    done

    printf 'root:x:0:0:root:/root:/bin/sh\n' >"$root/etc/passwd"
    printf 'root:x:0:\n' >"$root/etc/group"
    printf '127.0.0.1 localhost\n::1 localhost\n' >"$root/etc/hosts"
    printf 'PMSM_VM_TEST_TIMEOUT=%s\n' "$test_timeout" >"$root/payload/env"
    # Experiment knobs for guest tests: every PMSM_GUEST_<NAME>=value of the host
    # environment becomes an exported <NAME>=value in the guest.
    # The suite's env lines first, so that the host's knobs can override them.
    local kv
    for kv in "${guest_env[@]}"; do
        printf "export %s='%s'\n" "${kv%%=*}" "${kv#*=}" >>"$root/payload/env"
    done
    env | grep -E '^PMSM_GUEST_[A-Z0-9_]+=' | sed -E "s/^PMSM_GUEST_([A-Z0-9_]+)=(.*)$/export \\1='\\2'/" >>"$root/payload/env" || true

    initramfs="$CARGO_TARGET_DIR/initramfs/initramfs.cpio.gz"
    (cd "$root" && find . -print | "$busybox" cpio -o -H newc 2>/dev/null) | gzip -1 >"$initramfs"
    say "initramfs $(du -h "$initramfs" | cut -f1) ($(du -sh "$root" | cut -f1) unpacked), kernel $(cat "$kernel_dir/release")"
}

# ---------------------------------------------------------------- boot and report

boot() {
    rm -rf "$out"
    mkdir -p "$out"
    console="$out/console.log"
    data="$out/ttyS1.bin"
    local clock="the host clock"
    [[ -z "$vm_icount" ]] || clock="-icount $vm_icount"
    say "booting the VM: $vm_cpus CPUs, $clock (timeout ${vm_timeout}s); guest output follows"
    local start end
    start=$(date +%s.%N)
    set +e
    timeout --foreground -k 10 "$vm_timeout" \
        qemu-system-x86_64 -accel tcg -cpu max -m "$vm_mem" -smp "$vm_cpus" \
        ${vm_icount:+-icount "$vm_icount"} \
        -display none -monitor none -no-reboot -nic none \
        -kernel "$kernel_dir/vmlinuz" -initrd "$initramfs" \
        -append "console=ttyS0 quiet panic=-1 mitigations=off $vm_cmdline" \
        -serial stdio -serial "file:$data" </dev/null 2>&1 | tee "$console"
    qemu_rc=${PIPESTATUS[0]}
    set -e
    end=$(date +%s.%N)
    vm_secs=$(awk -v a="$start" -v b="$end" 'BEGIN { printf "%.1f", b - a }')
}

markers() { tr -d '\r' <"$console" | grep -a -o "$marker .*" || true; }

# ", P of N tests passed" from the libtest result lines an entry printed, if it printed any.
test_cases() { # <entry name>
    tr -d '\r' <"$console" | awk -v begin="$marker BEGIN $1" -v end="$marker END $1 rc=" '
        { at = index($0, begin) }
        at && substr($0, at) == begin { on = 1; next }
        index($0, end) { on = 0 }
        on && /^test result:/ {
            seen = 1
            for (i = 1; i < NF; i++) {
                if ($(i + 1) ~ /^passed;/) p += $i
                if ($(i + 1) ~ /^failed;/) f += $i
            }
        }
        END { if (seen) printf ", %d of %d tests passed", p, p + f }'
}

report() {
    local passed=0 failed=0 lines=() problems=()
    local all
    all="$(markers)"
    if ((qemu_rc == 124 || qemu_rc == 137)); then
        problems+=("qemu ran past the ${vm_timeout}s timeout")
    elif ((qemu_rc != 0)); then
        problems+=("qemu exited with $qemu_rc")
    fi
    if grep -q "^$marker SETUP-FAILED" <<<"$all"; then
        problems+=("guest setup failed: $(grep "^$marker SETUP-FAILED" <<<"$all" | head -n1 | cut -d' ' -f3-)")
    fi
    grep -q "^$marker SUITE-DONE" <<<"$all" || problems+=("the guest never reported the end of the suite")

    local entry kind name path args end rc secs cases uptime
    for entry in "${entries[@]}"; do
        IFS=$'\t' read -r kind name path args <<<"$entry"
        end="$(grep "^$marker END $name rc=" <<<"$all" | tail -n1 || true)"
        if [[ -z "$end" ]]; then
            failed=$((failed + 1))
            lines+=("FAIL  $name (did not finish)")
            continue
        fi
        rc="$(sed -E 's/.* rc=([0-9]+).*/\1/' <<<"$end")"
        secs="$(sed -E 's/.* secs=([0-9.]+).*/\1/' <<<"$end")"
        cases="$(test_cases "$name")"
        if [[ "$rc" == 0 ]]; then
            passed=$((passed + 1))
            lines+=("pass  $name (${secs}s$cases)")
        else
            failed=$((failed + 1))
            lines+=("FAIL  $name (exit $rc, ${secs}s$cases)")
        fi
    done

    # The guest's files: a tar.gz of exactly <bytes> bytes with that md5 on ttyS1.
    local output bytes md5 have_output=0
    output="$(grep "^$marker OUTPUT bytes=" <<<"$all" | tail -n1 || true)"
    if [[ -n "$output" ]]; then
        bytes="$(sed -E 's/.* bytes=([0-9]+).*/\1/' <<<"$output")"
        md5="$(sed -E 's/.* md5=([0-9a-f]+).*/\1/' <<<"$output")"
        if [[ "$(head -c "$bytes" "$data" | md5sum | cut -d' ' -f1)" == "$md5" ]] &&
            mkdir -p "$out/guest" && head -c "$bytes" "$data" | tar -xzf - -C "$out/guest"; then
            have_output=1
        else
            problems+=("the guest's files came back damaged ($bytes bytes expected, $(wc -c <"$data") received)")
        fi
    else
        problems+=("the guest's files never came back")
    fi

    local check
    for check in "${host_checks[@]}"; do
        IFS=$'\t' read -r name path args <<<"$check"
        if ((have_output == 0)); then
            failed=$((failed + 1))
            lines+=("FAIL  $name (no guest output)")
            continue
        fi
        echo "--- $name"
        local check_rc=0
        # shellcheck disable=SC2086 # args are word-split on purpose
        (cd "$repo" && PMSM_VM_OUT="$out/guest" bash "$path" "$out/guest" $args) || check_rc=$?
        if ((check_rc == 0)); then
            passed=$((passed + 1))
            lines+=("pass  $name")
        else
            failed=$((failed + 1))
            lines+=("FAIL  $name (exit $check_rc)")
        fi
    done

    echo
    uptime="$(grep "^$marker POWEROFF uptime=" <<<"$all" | sed -E 's/.*uptime=([0-9.]+).*/\1/' | tail -n1 || true)"
    echo "=== vcan VM summary (qemu ran ${vm_secs}s, guest up ${uptime:-?}s at poweroff; console log and files in $out)"
    printf '  %s\n' "${lines[@]}"
    local problem
    for problem in "${problems[@]}"; do echo "  PROBLEM: $problem"; done
    # A broken run with every entry accounted for must still count as a failure.
    if ((${#problems[@]} > 0 && failed == 0)); then failed=1; fi
    echo "vm: $passed passed, $failed failed"
    ((failed == 0))
}

prepare_kernel
build_payload
pack_initramfs
boot
report
