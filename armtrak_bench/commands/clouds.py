"""Cloud-size distribution, the paper's Fig. 5: how much of the sphere a point cloud covers.

    python -m armtrak_bench.commands.clouds [--n 2000 --seed 0 --spacing-deg 3
                                        --out results/figures/cloud_size_cdf.png]

Samples the five angles uniformly inside the range of motion, computes each posture's exact
cloud (and the lookup-table cloud of Algorithm 1 for each --lookup STEP:QUANT), prints the
fraction of the whole sphere each covers (median, 90th percentile, share of clouds under a
quarter of the sphere) beside the paper's figures, and saves the CDF plot.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from armtrak_bench.arm.model import ArmLengths, forward_kinematics, sample_in_range
from armtrak_bench.errors import ArmtrakError, ConfigError
from armtrak_bench.paths import PROJECT_ROOT, RESULTS_DIR
from armtrak_bench.arm.point_cloud import CloudLookupTable, exact_cloud
from armtrak_bench.arm.sphere_grid import make_elbow_grid

PAPER_MEDIAN = 0.083
"""ArmTrak (MobiSys 2016), Fig. 5: median cloud size, fraction of the sphere."""
PAPER_UNDER_QUARTER = 0.90
"""ArmTrak Fig. 5: share of clouds smaller than a quarter of the sphere."""

DEFAULT_OUT = RESULTS_DIR / "figures" / "cloud_size_cdf.png"


def summarise(fractions: np.ndarray) -> dict[str, float]:
    f = np.asarray(fractions, dtype=float)
    return {
        "median": float(np.median(f)),
        "p90": float(np.percentile(f, 90)),
        "under_quarter": float(np.mean(f < 0.25)),
        "empty": float(np.mean(f == 0)),
    }


def _parse_lookup(spec: str) -> list[tuple[float, float, str]]:
    out = []
    for item in filter(None, spec.split(",")):
        parts = item.split(":")
        try:
            step, quant = float(parts[0]), float(parts[1])
            shoulder = parts[2] if len(parts) == 3 else "angles"
            if len(parts) > 3 or shoulder not in ("angles", "grid"):
                raise ValueError
        except (ValueError, IndexError):
            raise ConfigError("clouds_cli", "--lookup", f"{item!r} is not STEP:QUANT[:angles|grid]",
                              "e.g. --lookup 10:10,10:20:grid (angle step and quantisation in "
                              "degrees, and where t1, t2 come from)") from None
        out.append((step, quant, shoulder))
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.clouds", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, default=2000, help="postures sampled (default 2000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the posture sample (default 0)")
    p.add_argument("--spacing-deg", type=float, default=3.0, help="elbow grid spacing, degrees (default 3)")
    p.add_argument("--lookup", default="10:10,10:20:grid",
                   help="lookup-table variants STEP:QUANT[:angles|grid] (degrees; 'angles' is the "
                        "paper's enumeration, 'grid' takes t1, t2 from the elbow grid), comma-"
                        "separated; '' for none (default 10:10,10:20:grid)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="figure path (PNG)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.n < 1:
            raise ConfigError("clouds_cli", "--n", f"{args.n} < 1", "sample at least one posture")
        lookups = _parse_lookup(args.lookup)
        from armtrak_bench.evaluation.results import check_output_file

        check_output_file(args.out, "--out", "command line", "give --out a PNG file path that you can write")
        grid = make_elbow_grid(spacing_deg=args.spacing_deg)
    except ArmtrakError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    rng = np.random.default_rng(args.seed)
    arm = ArmLengths(upper_arm=0.30, forearm=0.25)  # cloud directions do not depend on lengths
    theta = sample_in_range(rng, args.n)
    r_watch = forward_kinematics(theta, arm).r_watch
    t0 = time.perf_counter()
    exact = exact_cloud(grid, r_watch)
    t_exact = time.perf_counter() - t0
    print(f"elbow grid: {args.spacing_deg:g} deg spacing, {grid.n_sphere} points on the sphere, "
          f"{grid.n} reachable ({grid.n / grid.n_sphere:.1%}); {args.n} postures, seed {args.seed}")

    rows = [("exact (analytic inverse)", exact.sum(axis=1) / grid.n_sphere, f"{t_exact:.1f} s")]
    agreement = []
    for step, quant, shoulder in lookups:
        t0 = time.perf_counter()
        table = CloudLookupTable.build(grid, angle_step_deg=step, quant_deg=quant, shoulder=shoulder)
        masks = table.query(r_watch)
        t_lookup = time.perf_counter() - t0
        name = f"lookup {step:g}:{quant:g}:{shoulder}"
        rows.append((name, masks.sum(axis=1) / grid.n_sphere,
                     f"{t_lookup:.1f} s incl. build ({table.quantiser.n_cells} cells, "
                     f"{table.n_postures} postures)"))
        both = (masks & exact).sum()
        agreement.append((name, both / max(1, exact.sum()), both / max(1, masks.sum())))

    print(f"\n{'cloud':34s} {'median':>8s} {'p90':>8s} {'<1/4 sphere':>12s}  time")
    print(f"{'paper (ArmTrak Fig. 5)':34s} {PAPER_MEDIAN:8.1%} {'':>8s} {'~' + format(PAPER_UNDER_QUARTER, '.0%'):>12s}")
    for name, frac, note in rows:
        s = summarise(frac)
        print(f"{name:34s} {s['median']:8.1%} {s['p90']:8.1%} {s['under_quarter']:12.1%}  {note}")
    for name, recall, precision in agreement:
        print(f"{name} vs exact: recall {recall:.1%} (exact points the lookup has), "
              f"precision {precision:.1%} (lookup points in the exact cloud)")

    _plot(rows, args.out)
    shown = args.out.resolve()
    try:
        shown = shown.relative_to(PROJECT_ROOT)
    except ValueError:
        pass
    print(f"\nfigure: {shown}")
    return 0


def _plot(rows, out: Path) -> None:
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import seaborn as sns

    sns.set_theme(style="whitegrid", context="paper")
    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=150)
    for name, frac, _ in rows:
        sns.ecdfplot(x=100 * np.asarray(frac), ax=ax, label=name)
    ax.axvline(100 * PAPER_MEDIAN, color="k", ls="--", lw=1, label="paper: median 8.3%")
    ax.axhline(0.5, color="grey", ls=":", lw=0.8)
    ax.plot([25], [PAPER_UNDER_QUARTER], "kx", ms=7, label="paper: 90% under 1/4 sphere")
    ax.set_xlabel("point-cloud size, % of the sphere")
    ax.set_ylabel("fraction of postures (CDF)")
    ax.set_xlim(0, 60)
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title("Point-cloud size for uniformly sampled postures (cf. ArmTrak Fig. 5)", fontsize=9)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
