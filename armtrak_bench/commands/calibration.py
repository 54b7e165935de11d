"""The self-calibration report on UTD-MHAD (docs/sync_and_calibration.md):
``python -m armtrak_bench.commands.calibration --report utd_mhad``."""

from __future__ import annotations

import argparse
import sys

from armtrak_bench.datasets.calibration import CalibrationOptions
from armtrak_bench.errors import ConfigError, DataError
from armtrak_bench.reporting.calibration_report import report_utd_mhad


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m armtrak_bench.commands.calibration",
                                     description="Self-calibration report (docs/sync_and_calibration.md).")
    parser.add_argument("--report", choices=["utd_mhad"], required=True)
    parser.add_argument("--every", type=int, default=1, help="every n-th trial")
    for name, f in CalibrationOptions.__dataclass_fields__.items():
        if f.type in ("float", "int"):
            parser.add_argument(f"--{name.replace('_', '-')}", type=float if f.type == "float" else int, default=f.default)
    parser.add_argument("--model", default="scalar", choices=["scalar", "per_axis"])
    args = parser.parse_args(argv)
    knobs = {k: getattr(args, k) for k in CalibrationOptions.__dataclass_fields__ if hasattr(args, k)}
    try:
        report_utd_mhad(CalibrationOptions(**knobs), args.every)
    except (ConfigError, DataError) as exc:
        print(f"calibration: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
