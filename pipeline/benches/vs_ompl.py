#!/usr/bin/env python3
"""digit-planner against OMPL's RRT* on the same inflated grids, side by side in one run.

    pip install ompl            # the peer planner (the `ompl` wheel on PyPI)
    python3 pipeline/benches/vs_ompl.py [SEEDS]

Not run in CI. It first runs `cargo run --release -p pipeline --example hard_maps -- DIR SEEDS`,
which generates the maps (mazes with corridors of 0.9, 1.0, 1.5 and 2 m; 8 x 8 rooms like Moving
AI's 64room maps with doors of 0.9, 1.0 and 1.2 m; clutter of 5, 10, 20 and 30 %; city streets;
thin and diagonal walls; a spiral), two start/goal pairs per map on opposite diagonals, plans on
each with our defaults and writes each case's inflated traversability grid. A case where no
8-connected chain of whole traversable, barrier-safe squares joins start and goal is counted
under "chains" and not timed (our planner answers exit 2 for it at once). Then, for the same cases and the same number of
seeds, OMPL's RRT* plans a point in the plane with range 0.4 m and goal bias 0.05, in
first-solution mode (it stops at its first exact solution or after 5 s). Its state validity
checker is one array lookup in the precomputed boolean grid and its motion check steps at the
grid's resolution, so the harness does not slow the peer down.

Printed per family: success rates, median first-solution times and their ratio (ours / OMPL),
and path lengths over the string-pulled shortest 8-connected path (ours after the default 1,000
refining iterations, OMPL's first solution). Then the geometric mean of the ratios.
"""

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile

from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou


def ompl_run(case, grid):
    w, h, res = case["width"], case["height"], case["resolution_m"]
    ox, oy = case["origin"]
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, ox)
    bounds.setHigh(0, ox + w * res)
    bounds.setLow(1, oy)
    bounds.setHigh(1, oy + h * res)
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)

    def valid(state):
        c = int((state[0] - ox) / res)
        r = int((state[1] - oy) / res)
        return 0 <= c < w and 0 <= r < h and grid[r * w + c] == 1

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(res / space.getMaximumExtent())
    start, goal = space.allocState(), space.allocState()
    start[0], start[1] = case["start"]
    goal[0], goal[1] = case["goal"]
    ss.setStartAndGoalStates(start, goal, 0.25)
    planner = og.RRTstar(si)
    planner.setRange(0.4)
    planner.setGoalBias(0.05)
    ss.setPlanner(planner)
    # First-solution mode: RRT* stops once its path meets the objective's cost threshold,
    # and an infinite threshold is met by the first solution.
    objective = ob.PathLengthOptimizationObjective(si)
    objective.setCostThreshold(ob.Cost(math.inf))
    ss.setOptimizationObjective(objective)
    pdef = ss.getProblemDefinition()
    ptc = ob.plannerOrTerminationCondition(
        ob.timedPlannerTerminationCondition(5.0),
        ob.exactSolnPlannerTerminationCondition(pdef),
    )
    solved = ss.solve(ptc)
    exact = bool(solved) and pdef.hasExactSolution()
    ms = ss.getLastPlanComputationTime() * 1e3
    length = ss.getSolutionPath().length() if exact else float("nan")
    return exact, ms, length


def main():
    ou.setLogLevel(ou.LOG_WARN)
    # OMPL takes one seed per process, before any sampling: the runs follow from it.
    ou.RNG.setSeed(1)
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
    out = tempfile.mkdtemp(prefix="vs_ompl_")
    subprocess.run(
        ["cargo", "run", "--release", "-q", "-p", "pipeline", "--example", "hard_maps", "--", out, str(seeds)],
        cwd=root,
        check=True,
    )
    cases = json.load(open(os.path.join(out, "cases.json")))
    families = {}
    for case in cases:
        grid = open(os.path.join(out, f"case_{case['case']}.grid"), "rb").read()
        ref = case["reference_length_m"]
        f = families.setdefault(case["family"], {"ours": [], "ompl": [], "chains": 0, "cases": 0})
        f["cases"] += 1
        if not case["chain_exists"]:
            # No chain of whole traversable, barrier-safe squares: the success bar does not
            # apply, and OMPL would only spend its 5 s; counted, not timed.
            continue
        f["chains"] += 1
        for run in case["ours"]:
            f["ours"].append((run["solved"], run.get("first_solution_ms", math.nan),
                              run.get("path_length_m", math.nan) / ref if ref else math.nan))
            ok, ms, length = ompl_run(case, grid)
            f["ompl"].append((ok, ms, length / ref if ref else math.nan))
    print(f"{'family':12} {'chains':>7} {'ours ok':>8} {'OMPL ok':>8} {'ours ms':>9} {'OMPL ms':>9} {'ratio':>7} {'ours len':>9} {'OMPL len':>9}")
    ratios = []
    for name, f in sorted(families.items()):
        def med(runs, i):
            vals = [r[i] for r in runs if r[0]]
            return statistics.median(vals) if vals else math.nan
        ours_ms, ompl_ms = med(f["ours"], 1), med(f["ompl"], 1)
        ratio = ours_ms / ompl_ms if f["ours"] else math.nan
        ratios.append(ratio)
        rate = lambda runs: f"{sum(r[0] for r in runs)}/{len(runs)}"
        print(f"{name:12} {f['chains']:>3}/{f['cases']:<3} {rate(f['ours']):>8} {rate(f['ompl']):>8} {ours_ms:9.2f} {ompl_ms:9.2f} {ratio:7.2f} "
              f"{med(f['ours'], 2):9.3f} {med(f['ompl'], 2):9.3f}")
    good = [r for r in ratios if r > 0 and math.isfinite(r)]
    print(f"geometric mean of the time ratios: {math.exp(sum(map(math.log, good)) / len(good)):.2f}; "
          f"worst family ratio {max(good):.2f}")


if __name__ == "__main__":
    main()
