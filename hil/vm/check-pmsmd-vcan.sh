#!/usr/bin/env bash
# Host check after the VM: what pmsmd reported over vcan (hil/vm/pmsmd-vcan.sh) is what was
# asked: running at 1000 rpm within +-5 % with the 2 N m load measured, the same after the
# controller switch with the new controller named, ready or disabled after quick stop and
# disable, no fault active or latched (masks and names), and the loop's counters printed.
# Usage: check-pmsmd-vcan.sh <guest output dir>
set -euo pipefail

root="${1:-${PMSM_VM_OUT:?output dir of the VM run}}"
dir="$root/pmsmd-vcan"
python3 - "$dir" <<'PY'
import json, sys
d = sys.argv[1]
def load(name):
    with open(f"{d}/{name}") as f:
        return json.load(f)
problems = []
def check(ok, what):
    if not ok:
        problems.append(what)
loaded, switched, end = (load(n) for n in ("status-loaded.json", "status-switched.json", "status-end.json"))
for name, s in (("loaded", loaded), ("switched", switched)):
    check(s["state"] == "running", f"{name}: state {s['state']}, not running")
    check(abs(s["speed_rpm"] - 1000.0) <= 50.0, f"{name}: speed {s['speed_rpm']:.1f} rpm outside 1000 +- 5 %")
    check(abs(s["load_nm"] - 2.0) <= 0.2, f"{name}: load {s['load_nm']:.3f} N m, not 2")
check(switched["controller"] == "ftc-ftdo-plus", f"controller after the switch: {switched['controller']}")
check(end["state"] in ("ready", "disabled"), f"end state {end['state']}")
check(end["faults"].get("latched") is None, f"a fault is latched at the end: {end['faults']}")
for name, s in (("loaded", loaded), ("switched", switched), ("end", end)):
    f = s["faults"]
    # The daemon reports the masks and names (docs/faults.md); none set in this session.
    check(f.get("latched_mask") == 0 and f.get("active_mask") == 0 and f.get("active") == [],
          f"{name}: faults active or latched: {f}")
lp = end["loop"]
print(f"check-pmsmd-vcan: {lp['periods']} periods, {lp['overruns']} overruns, {lp['missed_periods']} missed, "
      f"{lp['lost_feedback']} lost and {lp['late_feedback']} late feedbacks, wake-up latency "
      f"p50 {lp['wake_latency_us']['p50']:.1f} us, p99 {lp['wake_latency_us']['p99']:.1f} us")
print(f"check-pmsmd-vcan: loaded {loaded['speed_rpm']:.1f} rpm, after the switch {switched['speed_rpm']:.1f} rpm, "
      f"warnings at the end {end['faults'].get('warnings')}")
if problems:
    for p in problems:
        print("check-pmsmd-vcan:", p, file=sys.stderr)
    sys.exit(1)
PY
