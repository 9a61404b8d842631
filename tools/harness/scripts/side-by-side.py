#!/usr/bin/env python3
"""Per-goal side-by-side table of `pushctl eval` results (docs/twin.md's tables are made with it).

    side-by-side.py THRESHOLD_INDEX NAME=OUT/results.json [NAME=...] [--lockstep NAME=OUT/results.json]

A cell: runs within the suite's threshold THRESHOLD_INDEX of the runs, the mean accuracy and time
of all runs, and for a live run (real time, twin) the p99 of the state's age and of cycle start to
the command on the ROS side (the largest of the runs' own p99s). `--lockstep` adds the lockstep
aggregates a live evaluation wrote beside its runs. Standard library only.
"""
import collections
import json
import sys


def runs_by_goal(path):
    by = collections.OrderedDict()
    for r in json.load(open(path))["runs"]:
        by.setdefault(tuple(r["goal"]), []).append(r)
    return by


def cell(runs, k):
    ok = sum(r["success_at"][k] for r in runs)
    acc = sum(r["accuracy_m"] for r in runs) / len(runs)
    t = sum(r["time_s"] for r in runs) / len(runs)
    text = f"{ok}/{len(runs)}, {acc:.3f} m, {t:.1f} s"
    coll = sum(r["collision"] for r in runs)
    if coll:
        text += f", {coll} collisions"
    cycles = [r["cycles"] for r in runs if r.get("cycles")]
    age = [c["state_age_ms_p99"] for c in cycles if "state_age_ms_p99" in c]
    ros = [c["to_ros_ms_p99"] for c in cycles if "to_ros_ms_p99" in c]
    missed = sum(c["missed_periods"] for c in cycles)
    if age and ros:
        text += f"; p99 {max(age):.1f} / {max(ros):.1f} ms"
    if cycles:
        text += f"; {missed} missed"
    return text


def main(argv):
    k = int(argv[1])
    cols, lockstep = [], None
    args = iter(argv[2:])
    for a in args:
        if a == "--lockstep":
            name, path = next(args).split("=", 1)
            lockstep = (name, json.load(open(path))["lockstep"])
        else:
            name, path = a.split("=", 1)
            cols.append((name, runs_by_goal(path)))
    names = [n for n, _ in cols] + ([lockstep[0]] if lockstep else [])
    print("| goal | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for g in cols[0][1]:
        row = [cell(c[g], k) for _, c in cols]
        if lockstep:
            a = next(x for x in lockstep[1] if tuple(x["goal"]) == g)
            row.append(
                f"{round(a['success_rate_at'][k] * a['runs'])}/{a['runs']}, {a['accuracy_m']['mean']:.3f} m, {a['time_s']['mean']:.1f} s"
            )
        print(f"| ({g[0]:g}, {g[1]:g}) | " + " | ".join(row) + " |")


if __name__ == "__main__":
    main(sys.argv)
