#!/usr/bin/env python3
"""Solve a datamule model (`datamule model SCENARIO`) with Google OR-Tools'
routing solver and write the routes for `datamule evaluate`.

The model is datamule's (docs/model.md) expressed in OR-Tools' terms:
- one vehicle per UAV, starting at its base, ending at a dummy end node;
  the arc into the end costs the UAV's delivery from the last sink
  (k * the shortest delivery path to any base), 0 from the start (a UAV
  that collects nothing stays home);
- arc costs per vehicle: k_u * distance over P, plus gamma * e_j into sink j;
- a time dimension per vehicle (distance / speed, plus the service time of
  the node left), whose slack is the waiting: each sink's service starts no
  earlier than r_j (its data matures), slack costs alpha per minute, and a
  soft upper bound at r_j costs beta per minute late;
- hard bounds: L_j as the time window's end (r_j + L_j), W_j as a bound on
  the waiting at j (the slack of j's predecessor);
- battery as a dimension of flight energy (delivery included), memory as a
  capacity of bytes;
- every sink optional at a penalty far above any plan's cost, so that
  fewer unvisited sinks come first.
Base capacities and the rule that no two delivery paths share an
intermediate sink are not expressed (OR-Tools has one end per vehicle);
`datamule evaluate` delivers OR-Tools' routes within them.

Usage: ortools_solve.py MODEL.json ROUTES.json [--seconds S]
"""

import argparse
import json
import math
import sys
import time

from ortools.constraint_solver import pywrapcp, routing_enums_pb2

COST_SCALE = 1000.0  # cost units per datamule cost unit
TIME_SCALE = 100.0  # time units per minute
BIG = 10**12  # penalty of an unvisited sink, in scaled cost units


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("routes")
    ap.add_argument("--seconds", type=float, default=30.0)
    a = ap.parse_args()
    m = json.load(open(a.model))
    nb, ns, nu = len(m["bases"]), len(m["sinks"]), len(m["uavs"])
    dist = m["dist"]  # bases first, then sinks
    inf = float("inf")

    def d(i, j):
        v = dist[i][j]
        return inf if v is None else v

    # OR-Tools nodes: sinks 0..ns, then a start per UAV, then one end per UAV.
    starts = [ns + u for u in range(nu)]
    ends = [ns + nu + u for u in range(nu)]
    n = ns + 2 * nu
    # The datamule node of each OR-Tools node (None for the ends).
    node_of = [nb + s for s in range(ns)] + [m["uavs"][u]["base"] for u in range(nu)] + [None] * nu
    deliver = [min((x for x in m["delivery"][s] if x is not None), default=inf) for s in range(ns)]

    manager = pywrapcp.RoutingIndexManager(n, nu, starts, ends)
    routing = pywrapcp.RoutingModel(manager)
    solver = routing.solver()

    def leg(i, j):
        """Metres from OR-Tools node i to j, inf where not allowed."""
        if j >= ns + nu:  # into an end
            if i >= ns:
                return 0.0 if i < ns + nu else inf
            return deliver[i]
        if j >= ns:  # into a start
            return inf
        if i >= ns + nu:
            return inf
        return d(node_of[i], node_of[j])

    def scaled(x):
        return int(round(x)) if math.isfinite(x) else BIG

    cost_cbs, time_cbs, energy_cbs = [], [], []
    for u, uav in enumerate(m["uavs"]):
        k, v = uav["energy_per_m"], uav["speed"]

        def cost(fi, ti, k=k):
            i, j = manager.IndexToNode(fi), manager.IndexToNode(ti)
            c = k * leg(i, j)
            if j < ns:
                c += m["gamma"] * m["sinks"][j]["energy"]
            return scaled(c * COST_SCALE)

        def tm(fi, ti, v=v):
            i, j = manager.IndexToNode(fi), manager.IndexToNode(ti)
            x = leg(i, j)
            service = m["sinks"][i]["service"] if i < ns else 0.0
            if j >= ns + nu:
                return 0
            return scaled((x / v + service) * TIME_SCALE)

        def en(fi, ti, k=k):
            i, j = manager.IndexToNode(fi), manager.IndexToNode(ti)
            return scaled(k * leg(i, j) * COST_SCALE)

        ci = routing.RegisterTransitCallback(cost)
        routing.SetArcCostEvaluatorOfVehicle(ci, u)
        cost_cbs.append(ci)
        time_cbs.append(routing.RegisterTransitCallback(tm))
        energy_cbs.append(routing.RegisterTransitCallback(en))

    horizon = int(1e9)
    routing.AddDimensionWithVehicleTransits(time_cbs, horizon, horizon, True, "time")
    td = routing.GetDimensionOrDie("time")
    alpha = m["alpha"] * COST_SCALE / TIME_SCALE
    beta = m["beta"] * COST_SCALE / TIME_SCALE
    if alpha > 0:
        td.SetSlackCostCoefficientForAllVehicles(int(round(alpha)))
    wait_bound = [horizon] * (routing.Size() + nu)
    for s, sink in enumerate(m["sinks"]):
        idx = manager.NodeToIndex(s)
        r = int(math.ceil(sink["revisit"] * TIME_SCALE))
        hi = horizon if sink["max_late"] is None else int(math.floor((sink["revisit"] + sink["max_late"]) * TIME_SCALE))
        td.CumulVar(idx).SetRange(r, max(r, hi))
        if beta > 0:
            td.SetCumulVarSoftUpperBound(idx, r, int(round(beta)))
        if sink["max_wait"] is not None:
            wait_bound[idx] = int(math.floor(sink["max_wait"] * TIME_SCALE))
        routing.AddDisjunction([idx], BIG)
    if any(b < horizon for b in wait_bound):
        for i in range(routing.Size()):
            if routing.IsEnd(i):
                continue
            solver.Add(td.SlackVar(i) <= solver.Element(wait_bound, routing.NextVar(i)))

    batteries = [uav["battery"] for uav in m["uavs"]]
    if any(b is not None for b in batteries):
        caps = [scaled((b if b is not None else 1e12) * COST_SCALE) for b in batteries]
        routing.AddDimensionWithVehicleTransitAndCapacity(energy_cbs, 0, caps, True, "energy")
    memories = [uav["memory"] for uav in m["uavs"]]
    if any(x is not None for x in memories):
        demand = [m["sinks"][i]["bytes"] if i < ns else 0 for i in range(n)]
        di = routing.RegisterUnaryTransitCallback(lambda fi: demand[manager.IndexToNode(fi)])
        caps = [x if x is not None else 2**62 for x in memories]
        routing.AddDimensionWithVehicleCapacity(di, 0, caps, True, "memory")

    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(int(a.seconds * 1000))
    t0 = time.time()
    sol = routing.SolveWithParameters(params)
    took = time.time() - t0
    if sol is None:
        print("OR-Tools found no solution", file=sys.stderr)
        sys.exit(1)
    routes = {}
    for u, uav in enumerate(m["uavs"]):
        idx = routing.Start(u)
        seq = []
        idx = sol.Value(routing.NextVar(idx))
        while not routing.IsEnd(idx):
            seq.append(m["sinks"][manager.IndexToNode(idx)]["id"])
            idx = sol.Value(routing.NextVar(idx))
        routes[uav["id"]] = seq
    objective = sol.ObjectiveValue() / COST_SCALE
    unvisited = sum(1 for s in range(ns) if sol.Value(routing.NextVar(manager.NodeToIndex(s))) == manager.NodeToIndex(s))
    objective -= unvisited * BIG / COST_SCALE
    json.dump({"routes": routes, "objective": objective, "solver": "ortools", "seconds": took}, open(a.routes, "w"))


if __name__ == "__main__":
    main()
