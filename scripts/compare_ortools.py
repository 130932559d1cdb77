#!/usr/bin/env python3
"""datamule's `search` against Google OR-Tools' routing solver on one
objective (datamule's cost model), over a set of instances: random
networks of 30 to 200 sinks (uniform and clustered), the paper's weights
and time-weighted ones, tight lateness and waiting bounds, batteries,
tight base capacities, and Cape Town.

For each instance: the cooperative greedy, `search` with a 10 ms and a 1 s
budget, OR-Tools (guided local search, --ortools-seconds, default 30),
every plan costed by `datamule evaluate` / `datamule plan --json`, and the
exact optimum where `exact` reaches (8 sinks, 3 UAVs).

Usage: compare_ortools.py DATAMULE [--ortools-seconds S] [--only NAME,...] [--out DIR]
Run through scripts/compare-ortools.sh, which installs OR-Tools in a venv.
"""

import argparse
import json
import os
import random
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def uavs_toml(n, bases, speeds, battery=None, memory=None):
    out = []
    for u in range(n):
        out.append("[[uav]]")
        out.append(f'id = "U{u + 1}"')
        out.append(f'base = "B{u % bases + 1}"')
        out.append(f"speed = {speeds[u % len(speeds)]:.1f}")
        if battery is not None:
            out.append(f"battery = {battery:.1f}")
        if memory is not None:
            out.append(f"memory = {memory}")
    return "\n".join(out) + "\n"


def generated(name, seed, sinks, bases, uavs, weight, area, extra="", revisit=(0.0, 5.0), battery=None, nearest=3):
    side = area
    return (
        f'name = "{name}"\n[cost]\nalpha = {weight}\nbeta = {weight}\ngamma = 1.0\n{extra}'
        f'[links]\nsink_sink = "complete"\nbase_sink = {{ nearest = {nearest} }}\n'
        f"[generate]\nseed = {seed}\nsinks = {sinks}\nbases = {bases}\narea = [{side:.1f}, {side:.1f}]\n"
        f"energy = [1.0, 20.0]\nrevisit = [{revisit[0]}, {revisit[1]}]\n"
        + uavs_toml(uavs, bases, [500.0, 600.0, 700.0, 800.0], battery=battery)
    )


def clustered(name, seed, sinks, bases, uavs, weight, area):
    rng = random.Random(seed)
    centres = [(rng.uniform(0.1, 0.9) * area, rng.uniform(0.1, 0.9) * area) for _ in range(max(3, sinks // 25))]
    lines = [f'name = "{name}"', "[cost]", f"alpha = {weight}", f"beta = {weight}", "gamma = 1.0"]
    lines += ["[links]", 'sink_sink = "complete"', "base_sink = { nearest = 3 }"]
    for b in range(bases):
        lines += ["[[base]]", f'id = "B{b + 1}"', f"pos = [{rng.uniform(0, area):.1f}, {rng.uniform(0, area):.1f}]"]
    for s in range(sinks):
        cx, cy = centres[rng.randrange(len(centres))]
        x = min(max(rng.gauss(cx, area * 0.05), 0.0), area)
        y = min(max(rng.gauss(cy, area * 0.05), 0.0), area)
        lines += ["[[sink]]", f'id = "{s + 1}"', f"pos = [{x:.1f}, {y:.1f}]"]
        lines += [f"revisit = {rng.uniform(0, 5):.3f}", f"energy = {rng.uniform(1, 20):.3f}"]
    return "\n".join(lines) + "\n" + uavs_toml(uavs, bases, [500.0, 600.0, 700.0, 800.0])


def instances():
    """(name, scenario text) of every instance."""
    out = []
    # The paper's density: 30 sinks per km^2.
    area = lambda n: 1000.0 * (n / 30.0) ** 0.5
    for n, u, b in [(30, 4, 5), (50, 4, 5), (100, 6, 8), (200, 8, 10)]:
        out.append((f"uniform-{n}", generated(f"uniform-{n}", 100 + n, n, b, u, 0.5, area(n))))
    for n, u, b in [(100, 6, 8), (200, 8, 10)]:
        out.append((f"clustered-{n}", clustered(f"clustered-{n}", 200 + n, n, b, u, 0.5, area(n))))
    for n, u, b, w in [(30, 4, 5, 50), (50, 4, 5, 50), (100, 6, 8, 50), (200, 8, 10, 50), (100, 6, 8, 200)]:
        out.append((f"uniform-{n}-w{w}", generated(f"uniform-{n}-w{w}", 300 + n, n, b, u, w, area(n))))
    out.append(("clustered-200-w100", clustered("clustered-200-w100", 400, 200, 10, 8, 100, area(200))))
    # Tight bounds: data ready at once and at most 1 min late; or no waiting
    # allowed and data maturing at 0.5 min.
    out.append(("late-1min-30", generated("late-1min-30", 1912, 30, 5, 4, 0.5, 1000.0,
                                          extra="[bounds]\nmax_late = 1.0\n", revisit=(0.0, 0.0))))
    out.append(("wait-0-50", generated("wait-0-50", 51, 50, 5, 4, 0.5, area(50),
                                       extra="[bounds]\nmax_wait = 0.0\n", revisit=(0.5, 0.5))))
    out.append(("battery-100", generated("battery-100", 61, 100, 8, 6, 0.5, area(100), battery=3500.0)))
    out.append(("capacity-1-100", generated("capacity-1-100", 71, 100, 8, 6, 0.5, area(100), nearest=1)))
    out.append(("cape-town", open(os.path.join(ROOT, "scenarios", "cape-town.toml")).read()))
    fresh = open(os.path.join(ROOT, "scenarios", "cape-town.toml")).read()
    fresh = fresh.replace("alpha = 0.5", "alpha = 100.0").replace("beta = 0.5", "beta = 100.0")
    out.append(("cape-town-w100", fresh.replace('name = "cape-town"', 'name = "cape-town-w100"')))
    out.append(("tiny", open(os.path.join(ROOT, "scenarios", "tiny.toml")).read()))
    return out


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw).stdout


def plan_key(plan_json):
    r = plan_json["rounds"][0]
    return len(r["unvisited"]), r["cost"]["total"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("datamule")
    ap.add_argument("--ortools-seconds", type=float, default=30.0)
    ap.add_argument("--only", default="")
    ap.add_argument("--out", default=os.path.join(ROOT, "target", "compare-ortools"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    only = set(filter(None, a.only.split(",")))
    rows = []
    for name, text in instances():
        if only and name not in only:
            continue
        path = os.path.join(a.out, f"{name}.toml")
        open(path, "w").write(text.replace("[runtime]", "[runtime]"))
        dm = lambda *args: run([a.datamule, *args])
        model = dm("model", path)
        model_path = os.path.join(a.out, f"{name}.model.json")
        open(model_path, "w").write(model)
        m = json.loads(model)
        greedy = json.loads(dm("plan", path, "--json"))
        res = {}
        for label, ms in [("search10ms", 10), ("search1s", 1000)]:
            t = time.time()
            pj = json.loads(dm("plan", path, "--solver", "search", "--budget-ms", str(ms), "--json"))
            res[label] = (plan_key(pj), pj["elapsed_us"] / 1e6)
        routes_path = os.path.join(a.out, f"{name}.ortools.json")
        run([sys.executable, os.path.join(HERE, "ortools_solve.py"), model_path, routes_path,
             "--seconds", str(a.ortools_seconds)])
        ort = json.load(open(routes_path))
        ev = json.loads(dm("evaluate", path, routes_path, "--json"))
        exact = None
        if len(m["sinks"]) <= 8 and len(m["uavs"]) <= 3:
            exact = plan_key(json.loads(dm("plan", path, "--solver", "exact", "--json")))
        row = {
            "instance": name,
            "sinks": len(m["sinks"]),
            "uavs": len(m["uavs"]),
            "greedy": plan_key(greedy),
            "search10ms": res["search10ms"][0],
            "search10ms_s": res["search10ms"][1],
            "search1s": res["search1s"][0],
            "search1s_s": res["search1s"][1],
            "ortools": plan_key(ev),
            "ortools_own": ort["objective"],
            "ortools_s": ort["seconds"],
            "exact": exact,
        }
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    json.dump(rows, open(os.path.join(a.out, "results.json"), "w"), indent=1)
    print_table(rows)


def fmt(key):
    u, z = key
    return f"{z:.1f}" + (f" ({u} unv.)" if u else "")


def ratio(a, b):
    if a[0] != b[0]:
        return "unv. " + ("fewer" if a[0] < b[0] else "MORE")
    return f"{a[1] / b[1]:.3f}"


def print_table(rows):
    print("| instance | sinks x UAVs | greedy Z | search 10 ms | search 1 s | OR-Tools (s) | 10 ms / OR | 1 s / OR | greedy / OR | exact |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    r1, r10 = [], []
    for r in rows:
        o = tuple(r["ortools"])
        s1, s10, g = tuple(r["search1s"]), tuple(r["search10ms"]), tuple(r["greedy"])
        if s1[0] == o[0]:
            r1.append(s1[1] / o[1])
        if s10[0] == o[0]:
            r10.append(s10[1] / o[1])
        ex = fmt(r["exact"]) if r["exact"] else "-"
        print(f"| {r['instance']} | {r['sinks']} x {r['uavs']} | {fmt(g)} | {fmt(s10)} | {fmt(s1)} ({r['search1s_s']:.2f} s) "
              f"| {fmt(o)} ({r['ortools_s']:.0f} s) | {ratio(s10, o)} | {ratio(s1, o)} | {ratio(g, o)} | {ex} |")
    if r1:
        print(f"\nsearch 1 s / OR-Tools: mean {sum(r1) / len(r1):.3f}, max {max(r1):.3f} over {len(r1)} instances")
    if r10:
        print(f"search 10 ms / OR-Tools: mean {sum(r10) / len(r10):.3f}, max {max(r10):.3f} over {len(r10)} instances")


if __name__ == "__main__":
    main()
