"""The command line of ``armtrak_bench.simulation.torso_motion`` (whose docstring is the help).

    python -m armtrak_bench.commands.torso_motion --help
"""

from __future__ import annotations

import argparse
import sys

from armtrak_bench.simulation.torso_motion import TorsoSpec
from armtrak_bench.reporting.torso_measurements import WALKING_SPEED_MPS, measure_mocap, measure_utd_mhad, shoulder_accel_check
import armtrak_bench.reporting.torso_measurements as _lib


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.torso_motion",
                                description="Measure the torso, skeleton, clock and mounting numbers of "
                                            "the real data that conf/dataset/sim_real.yaml uses.")
    p.add_argument("--what", choices=["mocap", "utd_mhad", "all"], default="all")
    p.add_argument("--per-clip", action="store_true", help="print every mocap clip's numbers too")
    p.add_argument("--check", metavar="SIM_YAML", help="instead: compare the torso model of this dataset yaml "
                   "(e.g. conf/dataset/sim_real.yaml) with the clips: shoulder acceleration rms, full band and < 2.5 Hz")
    p.add_argument("--posture", action="store_true", help="instead: the arm-posture distribution of the mocap "
                   "performers it is fitted on (mean and covariance of the joint angles' free coordinate x: "
                   "dataset.posture), beside the held-out performers', UTD-MHAD's and today's simulated free-form")
    p.add_argument("--no-utd-mhad", action="store_true", help="with --posture: skip UTD-MHAD (faster)")
    p.add_argument("--posture-held-out", nargs=2, metavar=("SIM_STORE", "REAL_STORE"),
                   help="instead: Spearman rho of the real-suite estimators between sim_real (cells in SIM_STORE) "
                        "and the mocap clips of the performers the posture was NOT fitted on (cells in REAL_STORE). "
                        "Only the posture fit is held out: sim_real's torso is measured on all 27 clips, its "
                        "truth_skeleton and mounting_error_deg on all UTD-MHAD trials")
    args = p.parse_args(argv)
    if args.posture_held_out:
        from armtrak_bench.reporting.posture_measurements import held_out_rank_correlation

        res = held_out_rank_correlation(*args.posture_held_out)
        for (orient, metric), r in res.items():
            print(f"{orient:13s} {metric:16s} rho {r['rho']:+.2f}  held-out mocap (cm): "
                  + ", ".join(f"{e} {v:.2f}" for e, v in r["held_out_cm"].items())
                  + f"  (pooled-median approximation off by <= {r['approx_max_err_cm']:.2f} cm over all clips)")
        return 0
    if args.posture:
        from armtrak_bench.reporting.posture_measurements import measure_posture, print_posture

        print_posture(measure_posture(include_utd_mhad=not args.no_utd_mhad))
        return 0
    if args.check:
        from omegaconf import OmegaConf

        spec = TorsoSpec(**OmegaConf.to_container(OmegaConf.load(args.check)).get("torso", {}))
        r = shoulder_accel_check(spec)
        print("left-shoulder acceleration rms (forward, left, up), m/s^2:")
        for k, v in r.items():
            print(f"  {k:11s} " + ", ".join(f"{x:.2f}" for x in v))
        return 0
    if args.what in ("mocap", "all"):
        m = measure_mocap()
        if args.per_clip:
            print(f"{'clip':40s} {'speed':>6s} {'f_b':>5s} {'bounce':>7s} {'sway':>6s} {'lean':>5s} {'yawrate':>7s} {'wander':>6s}")
            for name, c in m["clips"].items():
                print(f"{name:40s} {c['hip_speed_mps']:6.2f} {c['bounce_hz']:5.2f} {c['bounce_m']:7.4f} "
                      f"{c['sway_m']:6.4f} {c['lean_rms_deg']:5.1f} {c['yaw_rate_rms_dps']:7.1f} {c['wander_rms_m']:6.3f}")
        print(f"mocap: {m['n_walking']} walking clips (hip speed > {WALKING_SPEED_MPS} m/s), "
              f"{m['n_standing']} standing")
        print("mocap: left-shoulder acceleration rms (forward, left, up), median over clips, m/s^2: "
              + ", ".join(f"{v:.3f}" for v in m["shoulder_accel_rms_median"]))
        print("sim_real torso knobs (dataset.torso.*):")
        for k, v in m["preset"].items():
            print(f"  {k}: {v:.4g}")
    if args.what in ("utd_mhad", "all"):
        u = measure_utd_mhad()
        print(f"UTD-MHAD ({u['n_trials']} trials, {u['n_sync_estimates']} sync estimates):")
        for k, v in u.items():
            if k not in ("n_trials", "n_sync_estimates"):
                print(f"  {k}: {v:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
