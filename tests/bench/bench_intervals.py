"""Calibration of the study's verdict rule on simulated studies of its own design.

    python tests/bench/bench_intervals.py [--reps 20000] [--bootstrap-reps 1000] [--csv FILE]

For 3 and 5 training seeds x 50 paired episodes, per-seed sd of the difference 0.05-0.30, success
rates 0.5-0.99, with and without collapsing seeds (gazegoal.study.intervals.Design), and a true difference
at each of the study's margins (0 and -0.10), it prints per design each interval's coverage of the
true difference, its false-support rate (the difference at the margin called "supported"; the rule
allows 2.5 %) and its power 0.15 above the margin: the rule's t-interval at its calibrated level
(97 %), the t-interval at 95 %, and, on a subset (a bootstrap per simulated study), the two-level
percentile bootstrap the study used first. Monte Carlo error of a rate p over R studies:
sqrt(p (1 - p) / R), 0.0011 at 2.5 % and R = 20,000.
"""

import argparse
import csv
import itertools
import sys
import time

import numpy as np
from tqdm import tqdm

from gazegoal.study.intervals import (CONFIDENCE, ERROR, Design, bootstrap, centre_of_a, episode_diffs, simulate,
                                     t_bounds)

MARGINS = (0.0, -0.10)  # H1, H2, H4, H5; H3 and D
SEEDS = (3, 5)
SIGMAS = (0.05, 0.10, 0.15, 0.20, 0.30)
BASES = (0.5, 0.7, 0.9, 0.99)
COLLAPSE = (0.0, 0.1)
POWER_STEP = 0.15
T_LEVELS = {f"t {CONFIDENCE:.0%} (the rule)": CONFIDENCE, "t 95%": 0.95}


def rates(low: np.ndarray, high: np.ndarray, design: Design, margin: float) -> dict:
    return {"coverage": float(np.mean((low <= design.effect) & (design.effect <= high))),
            "supported": float(np.mean(low > margin))}


def t_rates(design: Design, margin: float, reps: int, rng) -> dict[str, dict]:
    """Each t-interval's rates on the same ``reps`` simulated studies."""
    counts = simulate(design, reps, rng)
    means = (counts[..., 0] - counts[..., 1]) / design.episodes
    return {name: rates(*t_bounds(means, level)[1:], design, margin) for name, level in T_LEVELS.items()}


def bootstrap_rates(design: Design, margin: float, reps: int, rng) -> dict:
    counts = simulate(design, reps, rng)
    bounds = np.array([bootstrap(episode_diffs(c, design.episodes), resamples=1000, seed=i)[1:]
                       for i, c in enumerate(counts)])
    return rates(bounds[:, 0], bounds[:, 1], design, margin)


def reachable(design: Design) -> bool:
    try:
        centre_of_a(design)
    except ValueError:  # no rate of A reaches that difference from this base
        return False
    return True


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reps", type=int, default=20_000, help="simulated studies per design (t-intervals)")
    parser.add_argument("--bootstrap-reps", type=int, default=1000, help="simulated studies per design (bootstrap)")
    parser.add_argument("--csv", default="", help="also write every design's rates to this file")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    start, rows = time.perf_counter(), []
    grid = [(margin, design) for margin in MARGINS
            for seeds, sigma, base, collapse in itertools.product(SEEDS, SIGMAS, BASES, COLLAPSE)
            if reachable(design := Design(seeds=seeds, effect=margin, sigma=sigma, base=base, collapse=collapse))]
    for margin, design in tqdm(grid, desc="t-intervals"):
        above = Design(**{**design.__dict__, "effect": margin + POWER_STEP})
        power = t_rates(above, margin, args.reps, rng) if reachable(above) else {}
        for name, at in t_rates(design, margin, args.reps, rng).items():
            rows.append({"interval": name, "margin": margin, **design.__dict__, **at,
                         "power": power[name]["supported"] if power else float("nan")})
    few = [(m, d) for m, d in grid if d.collapse == 0 and d.base in (0.7, 0.9) and d.sigma in (0.05, 0.15, 0.30)]
    for margin, design in tqdm(few, desc="bootstrap"):
        rows.append({"interval": "bootstrap", "margin": margin, **design.__dict__,
                     **bootstrap_rates(design, margin, args.bootstrap_reps, rng), "power": float("nan")})
    print(f"{'interval':18} {'margin':>6} {'seeds':>5} {'sigma':>5} {'base':>5} {'coll.':>5} "
          f"{'coverage':>8} {'false support':>13} {'power +0.15':>11}")
    for r in rows:
        print(f"{r['interval']:18} {r['margin']:+6.2f} {r['seeds']:5d} {r['sigma']:5.2f} {r['base']:5.2f} "
              f"{r['collapse']:5.2f} {r['coverage']:8.3f} {r['supported']:13.4f} {r['power']:11.3f}")
    print(f"\nsummary (the rule allows false support {ERROR:.1%}):")
    for name in (*T_LEVELS, "bootstrap"):
        reps = args.bootstrap_reps if name == "bootstrap" else args.reps
        for seeds in SEEDS:
            mine = [r for r in rows if r["interval"] == name and r["seeds"] == seeds]
            worst = max(mine, key=lambda r: r["supported"])
            powers = [r["power"] for r in mine if not np.isnan(r["power"])]
            print(f"{name:18} {seeds} seeds, {len(mine):3d} designs: false support mean {np.mean([r['supported'] for r in mine]):.4f}, "
                  f"max {worst['supported']:.4f} (sigma {worst['sigma']}, base {worst['base']}, margin {worst['margin']:+.2f}; "
                  f"MC error {np.sqrt(ERROR * (1 - ERROR) / reps):.4f}); coverage {min(r['coverage'] for r in mine):.3f}-"
                  f"{max(r['coverage'] for r in mine):.3f}" + (f"; power +0.15 mean {np.mean(powers):.3f}" if powers else ""))
    print(f"{time.perf_counter() - start:.0f} s")
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
