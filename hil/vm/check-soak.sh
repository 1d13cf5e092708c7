#!/usr/bin/env bash
# Judges a soak run (hil/vm/soak.sh) from the files it left: every telemetry sample
# accounted for (each window's period advance = samples + lost + loop-dropped), each
# injected fault detected with its expected code and cleared back to control, the speed
# in its band (5 % of the set-point, at least 50 rpm) in every window outside the fault
# and profile-change windows, the drive running outside them and at the end; prints the
# faults and the loop's statistics. A stall of the loop of at least the heartbeat timeout
# fails the run, printed with the guest's kernel log. The last line
# is the verdict: `soak: PASS|FAIL ...`, exit status 0|1 to match.
# Usage: check-soak.sh <dir>   (a VM output root holding soak/, or the soak's own dir)
set -euo pipefail

root="${1:-${PMSM_VM_OUT:?output dir of the soak}}"
dir="$root"
[[ -f "$dir/events.txt" ]] || dir="$root/soak"
python3 - "$dir" <<'PY'
import csv, json, sys
d = sys.argv[1]
problems = []
def say(*a):
    print("soak:", *a)
try:
    run = open(f"{d}/run.txt").read().split()
    seed, duration = run[1], run[3]
    start_trips = int(run[5]) if len(run) > 5 else 0
    frame_faults = run[run.index("frame_faults") + 1] if "frame_faults" in run else "none"
    events = [l.split() for l in open(f"{d}/events.txt") if l.strip()]
    rows = list(csv.DictReader(open(f"{d}/telemetry.csv")))
    end = json.load(open(f"{d}/end.json"))
    # The loop's configured drive heartbeat timeout, in periods (status loop.*).
    heartbeat_timeout_periods = int(end["loop"]["drive_heartbeat_timeout_periods"])
    if heartbeat_timeout_periods <= 0:
        raise ValueError(f"loop.drive_heartbeat_timeout_periods is {heartbeat_timeout_periods}")
except (OSError, IndexError, KeyError, ValueError) as e:
    print(f"soak: FAIL the run left no usable files in {d}: {e}")
    sys.exit(1)

# Telemetry accounting.
received = lost = dropped = unaccounted = 0
for prev, row in zip(rows, rows[1:]):
    s, l, g = int(row["samples"]), int(row["lost"]), int(row["loop_dropped"])
    received += s; lost += l; dropped += g
    unaccounted += int(row["period"]) - int(prev["period"]) - (s + l + g)
span = int(rows[-1]["period"]) - int(rows[0]["period"]) if len(rows) > 1 else 0
if len(rows) < 2:
    problems.append("fewer than two telemetry windows")
if unaccounted != 0:
    problems.append(f"{unaccounted} telemetry samples unaccounted for")
say(f"telemetry: {len(rows)} windows over {span} periods: {received} received, {lost} lost by the "
    f"client, {dropped} dropped by the loop, {unaccounted} unaccounted")

# Faults and the windows excluded from the band. Event periods are the loop's period index
# (status loop.period), the index the telemetry windows carry.
def missed_in_step(kv):
    """The periods the loop missed in the event's step (status missed_periods), if any: a
    stall there explains the fault the step met."""
    stall = int(kv.get("stall", "0"))
    return f"; the loop missed {stall} periods ({stall * 0.05:.0f} ms) in this step" if stall else ""
excluded = []
faults = []
for e in events:
    kind, p0, p1 = e[0], int(e[1]), int(e[2])
    excluded.append((p0, p1))
    if kind == "unexpected":
        kv = dict(x.split("=", 1) for x in e[3:])
        doing = "back to" if kv.get("during") == "recovery" else "at a change to"
        where = f"{doing} {kv['speed']} rpm, {kv['load']} N m (periods {p0}..{p1})"
        problems.append(f"a fault nobody injected: code {kv['code']} {where}{missed_in_step(kv)}")
        continue
    if kind == "fault":
        kv = dict(x.split("=", 1) for x in e[3:])
        faults.append(kv | {"p0": p0, "p1": p1})
detected = cleared = 0
for f in faults:
    ok_code = f["code"] == f["expect"]
    detected += ok_code
    back = f["state"] == "fault"
    cleared += back
    periods = int(f["latched_at"]) - f["p0"] if f["latched_at"] != "0" else None
    say(f"fault {f['kind']} (held {f['hold_ms']} ms): code {f['code']} (expected {f['expect']}), latched "
        f"<= {periods} periods after the status before it, seen {f['detect_ms']} ms after the injection, "
        f"back in band {f['recover_ms']} ms later")
    if not ok_code:
        problems.append(f"{f['kind']}: code {f['code']}, expected {f['expect']}{missed_in_step(f)}")
    if not back:
        problems.append(f"{f['kind']}: no fault seen (state {f['state']})")
if not faults:
    problems.append("no fault injected (run too short)")

# Stalls of the loop in the telemetry: the periods an overrun skipped have no sample and
# are counted in the window's loop_dropped, so a window with at least the heartbeat
# timeout of them spans one long hold-off, from its period on.
stall_spans = [(int(r["period"]), int(r["period"]) + int(r["loop_dropped"])) for r in rows
               if int(r["loop_dropped"]) >= heartbeat_timeout_periods]

# The band, outside the excluded windows; there, the drive must be running.
checked = out = not_running = 0
worst = 0.0
for row in rows:
    p = int(row["period"])
    if any(a <= p <= b + 1000 for a, b in excluded):
        continue
    if row["state"] != "running":
        not_running += 1
        if not_running <= 5:
            say(f"not running at period {p}, outside the steps: state {row['state']}, "
                f"fault code {row['fault_code']}")
        continue
    try:
        ref = float(row["speed_ref_rpm"])
        lo, hi = float(row["speed_rpm_min"]), float(row["speed_rpm_max"])
    except (KeyError, ValueError):
        continue
    band = max(50.0, 0.05 * abs(ref))
    dev = max(abs(lo - ref), abs(hi - ref))
    worst = max(worst, dev)
    checked += 1
    if dev > band:
        out += 1
        if out <= 5:
            say(f"out of band at period {p}: {lo:.1f} .. {hi:.1f} rpm around {ref:.1f}")
if out:
    problems.append(f"{out} of {checked} windows out of band")
if not_running:
    problems.append(f"{not_running} windows not running outside the fault and profile steps")
if checked == 0:
    problems.append("no window to judge the band on")
say(f"band: {checked} windows judged, {out} out of band, largest deviation {worst:.1f} rpm")

lp = end["loop"]
# The recording ended before the final status (the daemon's shutdown is not judged).
if rows and "period" in lp and int(rows[-1]["period"]) > lp["period"]:
    problems.append(f"telemetry recorded up to period {rows[-1]['period']}, after the final status "
                    f"at period {lp['period']}: the recording was not stopped before the end")
# The end: running, nothing latched.
end_latched = end["faults"].get("latched") or {}
if end["state"] != "running" or end_latched:
    problems.append(f"the run ended in state {end['state']} with {end_latched or 'nothing'} latched")
lat = lp["wake_latency_us"]
say(f"loop: {lp['periods']} periods, {lp['overruns']} overruns, {lp['missed_periods']} missed, "
    f"{lp['lost_feedback']} lost and {lp['late_feedback']} late feedbacks, {lp['bad_frames']} bad frames, "
    f"{lp['telemetry_dropped']} telemetry dropped, wake-up latency p50 {lat['p50']:.1f} p99 {lat['p99']:.1f} "
    f"max {lat['max']:.1f} us, {end['faults']['count']} faults latched, bus errors {end['bus']['errors']}")
# The background frame faults: frames of another length reach the loop, are counted as
# bad lengths and rejected (a fault from them would have been "a fault nobody injected").
frames = lp.get("frames", {})
if frame_faults != "none":
    say(f"background frame faults {frame_faults}: {frames.get('bad_length', 0)} frames of "
        f"another length rejected, {lp['lost_feedback']} lost and {lp['late_feedback']} late "
        f"feedbacks in all")
    if "length=" in frame_faults and frames.get("bad_length", 0) == 0:
        problems.append(f"{frame_faults} injected, yet the loop counted no frame of another length")
if stall_spans:
    # A real-time loop held off for its drive heartbeat timeout is a failure, whatever
    # held it (a drive controller would have lost its drive).
    problems.append(f"{len(stall_spans)} stall(s) of the loop of at least the heartbeat timeout: "
                    + ", ".join(f"periods {a}..{b} ({(b - a) * 0.05:.0f} ms)" for a, b in stall_spans))
    # What the guest kernel logged, to help explain a stall.
    try:
        kmsg = [l.rstrip() for l in open(f"{d}/dmesg.txt") if l.strip()]
    except OSError:
        kmsg = []
    say(f"guest kernel log: {len(kmsg)} lines" + (", the last ones:" if kmsg else ""))
    for l in kmsg[-10:]:
        say("  " + l)
if start_trips:
    say(f"start: {start_trips} trip(s) before the first speed --wait held (cleared, retried)")
for p in problems:
    say("problem:", p)
verdict = "PASS" if not problems else "FAIL"
print(f"soak: {verdict} seed {seed}, {duration} s: {span} periods, {received} samples received, "
      f"{lost + dropped} counted dropped, {unaccounted} unaccounted; {len(faults)} faults injected, "
      f"{detected} detected with their code, {cleared} cleared; "
      + (f"{len(stall_spans)} stall(s) of the loop >= the heartbeat timeout "
         f"({heartbeat_timeout_periods} periods); " if stall_spans else "")
      + f"{checked - out}/{checked} windows in band "
      f"(worst {worst:.1f} rpm); {lp['overruns']} overruns, {lp['lost_feedback']} lost feedbacks")
sys.exit(0 if not problems else 1)
PY
