# Sourced by the guest scripts that run pmsmd against pmsm-emu over vcan (pmsmd-vcan.sh,
# pmsmd-faults.sh, soak.sh): start_drive_and_daemon starts the drive, then the daemon, and returns once the
# daemon answers status; it sets $emu and $daemon. The caller defines fail() and ctl(),
# and sets $iface, $out and $sock.

start_drive_and_daemon() {
    # The loop (FIFO 80) and the drive (FIFO 79) share the guest's one CPU: the kernel's RT
    # throttling (95 % of each second by default) may stall both at once for 50 ms.
    # PMSM_RT_UNTHROTTLE=1 turns it off (on one vCPU under icount that starved the shell:
    # the loop and the drive took the whole CPU); the default keeps the kernel's setting.
    if [ "${PMSM_RT_UNTHROTTLE:-0}" = 1 ] && [ -w /proc/sys/kernel/sched_rt_runtime_us ]; then
        echo "RT throttling was $(cat /proc/sys/kernel/sched_rt_runtime_us) us/s; now off"
        echo -1 >/proc/sys/kernel/sched_rt_runtime_us
    fi
    # PMSM_EMU_ARGS: more pmsm-emu flags, split on blanks (e.g. `--inject drop=0.01`).
    # shellcheck disable=SC2086
    pmsm-emu --bus "$iface" --mode free-running --rt-priority 79 ${PMSM_EMU_ARGS:-} \
        >"$out/emu.txt" 2>&1 &
    emu=$!
    # The drive first: pmsmd starts only once a drive answers its boot-up heartbeat (a
    # drive started later would announce itself and join, but pmsmd gives up after 2 s).
    tries=0
    until grep -q '^pmsm-emu: node' "$out/emu.txt" 2>/dev/null; do
        kill -0 "$emu" 2>/dev/null || fail "pmsm-emu exited at start"
        tries=$((tries + 1))
        [ "$tries" -lt 300 ] || fail "pmsm-emu did not start within 30 s"
        sleep 0.1
    done
    sleep 0.3
    pmsmd --can "$iface" --socket "$sock" --rt-priority 80 --no-mlock >"$out/pmsmd.log" 2>&1 &
    daemon=$!
    tries=0
    until ctl status >/dev/null 2>&1; do
        kill -0 "$daemon" 2>/dev/null || fail "pmsmd exited at start"
        tries=$((tries + 1))
        [ "$tries" -lt 300 ] || fail "pmsmd did not answer on $sock within 30 s"
        sleep 0.1
    done
}
