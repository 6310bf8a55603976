"""The flyer in closed loop over seeded runs: success (at the goal, never in collision on the
simulation's samples), replan times, fallbacks; and the first plan replayed open loop on the same runs.

    python scripts/bench_closed_loop.py --seed S [--runs 50] [--disturbance 1.0] [--jobs 2] [--out F.json]

Run i of seed S is instance 1000 S + i of the flyer (escp_drake/control/spacecraft_loop.py).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def run(seed: int, disturbance: float, robot: str = "spacecraft") -> dict:
    from escp_drake.control.moving_discs import unicycle_closed_loop
    from escp_drake.control.spacecraft_loop import spacecraft_closed_loop

    out = {"seed": seed}
    for closed in (True, False):
        if robot == "spacecraft":
            r = spacecraft_closed_loop(seed=seed, disturbance=disturbance, closed=closed)
            attitude, clearance = r.attitude_error, r.min_signed_distance
        elif robot == "unicycle":
            r = unicycle_closed_loop(seed=seed, closed=closed)
            attitude, clearance = r.heading_error, r.min_clearance
        else:
            from escp_drake.control.arm_loop import arm_closed_loop

            r = arm_closed_loop(seed=seed, closed=closed)
            attitude, clearance = r.goal_error, min(r.min_clearance, r.min_scene_distance)
        out["closed" if closed else "open"] = {
            "success": r.success,
            "reached": r.reached,
            "position_error": getattr(r, "position_error", r.goal_error if robot == "manipulator" else None),
            "attitude_error": attitude,
            "min_signed_distance": clearance,
            "statistics": r.statistics,
            "wall_time": r.wall_time,
        }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--disturbance", type=float, default=1.0, help="spacecraft: push size (1: 5 %% of the bounds)")
    ap.add_argument("--robot", choices=["spacecraft", "unicycle", "manipulator"], default="spacecraft")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rows = []
    with ProcessPoolExecutor(args.jobs) as pool:
        seeds = [1000 * args.seed + i for i in range(args.runs)]
        for row in pool.map(run, seeds, [args.disturbance] * args.runs, [args.robot] * args.runs):
            rows.append(row)
            c, o = row["closed"], row["open"]
            print(
                f"{row['seed']}: closed {c['success']} (pos {c['position_error']:.3f} m, att "
                f"{c['attitude_error']:.3f} rad, min sd {c['min_signed_distance']:.3f} m, fallbacks "
                f"{c['statistics']['fallbacks']}); open {o['success']} (pos {o['position_error']:.3f} m)",
                flush=True,
            )
    warm = [r["closed"]["statistics"] for r in rows]
    p50 = np.median([s["p50"] for s in warm if s["p50"] is not None])
    p99 = np.median([s["p99"] for s in warm if s["p99"] is not None])
    closed = sum(r["closed"]["success"] for r in rows)
    print(
        f"\n{args.robot}, seed {args.seed}, disturbance {args.disturbance}: closed loop {closed}"
        f"/{len(rows)}, open loop {sum(r['open']['success'] for r in rows)}/{len(rows)}; warm replans: median "
        f"of the runs' p50 {p50 * 1e3:.0f} ms, of their p99 {p99 * 1e3:.0f} ms; fallbacks "
        f"{sum(s['fallbacks'] for s in warm)} in {sum(s['replans'] for s in warm)} replans"
    )
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
