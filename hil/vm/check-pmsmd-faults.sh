#!/usr/bin/env bash
# Host check after the VM: what pmsmd reported over vcan through the faults of
# hil/vm/pmsmd-faults.sh. a: Fault(interface-down, code 19) with the gates off while the
# link was down, pmsmd answering every status, pmsm-emu waiting for the interface, back in
# band after clear + enable; b: no fault and in band under a flood of foreign ids; after
# random ids either still in band with no fault, or a fault latched (never running with a
# latched fault or out of band); c: hand-made frames counted in bad_frames, none acted on;
# d: under pmsm-emu --inject (1 % of the drive's frames dropped, 0.2 % another DLC) in band
# with no fault for a second, lost_feedback and bad_frames rising.
# A stall of the loop for the drive-heartbeat timeout or longer (counted in
# missed_periods) latches heartbeat-lost, as it must; it fails the check as one problem,
# the stall, instead of the case's verdict it spoils.
# Prints each case's detection time (periods, guest ms) and counters.
# Usage: check-pmsmd-faults.sh <guest output dir>
set -euo pipefail

root="${1:-${PMSM_VM_OUT:?output dir of the VM run}}"
dir="$root/pmsmd-faults"
python3 - "$dir" <<'PY'
import glob, json, os, sys
d = sys.argv[1]
def load(name):
    with open(f"{d}/{name}.json") as f:
        return json.load(f)
events = {}
with open(f"{d}/events.txt") as f:
    for line in f:
        name, ms = line.split()
        events[name] = int(ms)
problems = []
def check(ok, what):
    if not ok:
        problems.append(what)
def in_band(s, band=50.0):
    return s["state"] == "running" and abs(s["speed_rpm"] - 1000.0) <= band
def say(*a):
    print("check-pmsmd-faults:", *a)
INTERFACE_DOWN = 19
HEARTBEAT_LOST = 4
GATES_OFF = ("fault", "disabled", "ready")
def stalled(prev, s, case):
    """s latched heartbeat-lost after a stall of the loop counted since prev: the stall is
    the problem (reported once), not the case's own verdict."""
    latched = s["faults"].get("latched") or {}
    stall = s["loop"]["missed_periods"] - prev["loop"]["missed_periods"]
    # The loop's configured drive heartbeat timeout, in periods (status loop.*).
    timeout = s["loop"]["drive_heartbeat_timeout_periods"]
    if s["state"] != "fault" or latched.get("code") != HEARTBEAT_LOST or stall < timeout:
        return False
    say(f"{case}: the loop was held off for {stall} periods ({stall * 0.05:.0f} ms, counted as "
        f"missed periods) and latched heartbeat-lost at period {latched.get('period')}")
    problems.append(f"{case}: a stall of the loop of {stall} periods ({stall * 0.05:.0f} ms): a real-time "
                    f"loop held off for the heartbeat timeout or longer")
    return True

with open(f"{d}/start-trips.txt") as ft:
    start_trips = int(ft.read().strip() or 0)
if start_trips:
    say(f"start: {start_trips} trip(s) before the first speed --wait held: "
        + ", ".join(str(load(f"start-trip-{i}")["faults"].get("latched")) for i in range(1, start_trips + 1)))
# a. link down / up
before = load("a-before")
downs = [load(f"a-down-{i}") for i in range(5)]
check(in_band(before), f"a: not in band before the link went down: {before['state']} {before['speed_rpm']:.1f} rpm")
faulted = [s for s in downs if s["state"] == "fault"]
check(len(faulted) >= 4, f"a: {len(faulted)} of 5 statuses during the link-down in Fault")
check(all(s["state"] in GATES_OFF for s in downs[1:]), f"a: gates on while down: {[s['state'] for s in downs]}")
first = None
if faulted:
    f = faulted[-1]["faults"]
    first = f.get("latched")
    check(first is not None and first["code"] == INTERFACE_DOWN,
          f"a: first fault {first}, expected interface-down ({INTERFACE_DOWN})")
    check(f["latched_mask"] >> (INTERFACE_DOWN - 1) & 1 == 1, f"a: interface-down not latched: {f}")
up = load("a-up")
after = load("a-after")
check(in_band(after), f"a: not back in band after clear + enable: {after['state']} {after['speed_rpm']:.1f} rpm")
check(after["faults"].get("latched") is None, f"a: fault latched after recovery: {after['faults']}")
with open(f"{d}/emu.txt") as fe:
    emu = fe.read()
check("the interface is down" in emu, "a: pmsm-emu did not report the interface down")
check("the interface is back" in emu, "a: pmsm-emu did not report the interface back")
if first is not None:
    snap = faulted[-1]["faults"].get("snapshot") or {}
    # Both in the loop's period index (loop.period counts the periods overruns skipped).
    det_periods = first["period"] - before["loop"]["period"]
    say(f"a: link down -> Fault({first['name']}) latched at period {first['period']}, "
        f"<= {det_periods} periods ({det_periods * 0.05:.1f} ms) after the last status before the down "
        f"(an upper bound: it includes that status call); snapshot {snap}")
say(f"a: statuses while down: {[s['state'] for s in downs]}; at link up +300 ms: {up['state']} "
    f"active {up['faults'].get('active')}, latched mask {up['faults'].get('latched_mask'):#x}")
say(f"a: back in band {events['a-in-band'] - events['link-up']} ms (guest) after the link came up "
    f"(300 ms wait, clear, enable, speed --wait); {after['speed_rpm']:.1f} rpm")
say(f"a: pmsm-emu: {[l for l in emu.splitlines() if 'interface' in l]}")

# b. floods
fd, fa = load("b-foreign-during"), load("b-foreign-after")
for name, s in (("during", fd), ("after", fa)):
    check(in_band(s), f"b: foreign flood {name}: {s['state']} {s['speed_rpm']:.1f} rpm, not running in band")
    check(s["faults"]["latched_mask"] == 0, f"b: foreign flood {name}: fault latched {s['faults']}")
say(f"b: foreign ids: {fa['speed_rpm']:.1f} rpm, no fault; bad frames {after['loop']['bad_frames']} -> "
    f"{fa['loop']['bad_frames']}, frames received {after['bus']['frames_received']} -> {fa['bus']['frames_received']}, "
    f"bus errors {fa['bus']['errors']}")
rnd = load("b-random-after")
rf = rnd["faults"]
if rnd["state"] == "running":
    check(rf["latched_mask"] == 0 and abs(rnd["speed_rpm"] - 1000.0) <= 50.0,
          f"b: running after the random flood but {rnd['speed_rpm']:.1f} rpm, latched {rf['latched_mask']:#x}")
    verdict = f"control kept, {rnd['speed_rpm']:.1f} rpm"
else:
    check(rnd["state"] == "fault" and rf.get("latched") is not None,
          f"b: random flood left state {rnd['state']} without a latched fault: {rf}")
    verdict = f"Fault({(rf.get('latched') or {}).get('name')}), latched mask {rf['latched_mask']:#x}"
check(rnd["loop"]["bad_frames"] > fa["loop"]["bad_frames"],
      f"b: the random flood raised no bad_frames ({fa['loop']['bad_frames']} -> {rnd['loop']['bad_frames']})")
ba = load("b-after")
check(in_band(ba) or stalled(rnd, ba, "b"), f"b: not in band after the floods: {ba['state']} {ba['speed_rpm']:.1f}")
say(f"b: random ids (ours included, 1 s): {verdict}; bad frames {fa['loop']['bad_frames']} -> "
    f"{rnd['loop']['bad_frames']}, lost feedback {fa['loop']['lost_feedback']} -> {rnd['loop']['lost_feedback']}, "
    f"bus errors {rnd['bus']['errors']}")

# c. hand-made frames
ca = load("c-after")
cf = ca["faults"]
added = ca["loop"]["bad_frames"] - ba["loop"]["bad_frames"]
# To pmsmd: 4 wrong lengths and 3 bad CRC-16s (the 0x011 ones go to the drive).
check(added >= 7, f"c: bad_frames rose by {added}, expected at least 7")
if stalled(rnd, ca, "c"):
    verdict = "spoilt by the stall above"
elif ca["state"] == "running":
    check(cf["latched_mask"] == 0 and abs(ca["speed_rpm"] - 1000.0) <= 50.0,
          f"c: running but {ca['speed_rpm']:.1f} rpm, latched {cf['latched_mask']:#x}")
    verdict = f"control kept, {ca['speed_rpm']:.1f} rpm, nothing latched"
else:
    code = (cf.get("latched") or {}).get("code")
    # Only the stale Feedback may conflict with the drive's own answer.
    check(ca["state"] == "fault" and code == 21, f"c: state {ca['state']}, fault {cf}: expected running or conflicting-frames")
    verdict = f"Fault({(cf.get('latched') or {}).get('name')}) (the stale Feedback met its period)"
end = load("end")
check(in_band(end), f"c: not in band at the end: {end['state']} {end['speed_rpm']:.1f}")
say(f"c: hand-made frames: bad frames +{added}; {verdict}")
lp = end["loop"]
say(f"loop: {lp['periods']} periods, {lp['overruns']} overruns, {lp['missed_periods']} missed, "
    f"{lp['lost_feedback']} lost and {lp['late_feedback']} late feedbacks, {lp['bad_frames']} bad frames, "
    f"{end['faults']['count']} faults latched in all")
# d. pmsm-emu --inject
dd = lambda name: load(f"d/{name}")
d0, d1 = dd("d-before"), dd("d-after")
with open(f"{d}/d/start-trips.txt") as ft:
    d_trips = int(ft.read().strip() or 0)
for name, s in (("before", d0), ("after", d1)):
    check(in_band(s), f"d: {name}: {s['state']} {s['speed_rpm']:.1f} rpm, not running in band")
lost = d1["loop"]["lost_feedback"] - d0["loop"]["lost_feedback"]
bad = d1["loop"]["bad_frames"] - d0["loop"]["bad_frames"]
periods = d1["loop"]["periods"] - d0["loop"]["periods"]
check(d1["faults"]["latched_mask"] == 0, f"d: fault latched under --inject: {d1['faults']}")
check(lost > 0, f"d: no Feedback lost in {periods} periods at drop=0.01")
check(bad > 0, f"d: no bad frame in {periods} periods at length=0.002")
say(f"d: pmsm-emu --inject drop=0.01,length=0.002,seed=7: {d1['speed_rpm']:.1f} rpm, no fault "
    f"({d_trips} trip(s) cleared before speed --wait held); over {periods} periods "
    f"{lost} Feedbacks lost ({100.0 * lost / max(periods, 1):.2f} %), {bad} bad frames")
if problems:
    for p in problems:
        print("check-pmsmd-faults:", p, file=sys.stderr)
    sys.exit(1)
say("PASS")
PY
