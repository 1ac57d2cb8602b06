"""``snpd reproduce``: the paper's experiment (Figs 5-7), regularized against unregularized."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register", "cmd_reproduce"]


def cmd_reproduce(args: argparse.Namespace) -> int:
    from snpd.experiments.config import load_scenario
    from snpd.experiments.reproduce import reproduce
    from snpd.report.tables import comparison_table

    overrides: dict = {}
    if args.duration is not None:
        overrides["duration"] = args.duration
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.camera is not None:
        overrides["camera_kind"] = args.camera
    scenario = load_scenario(args.config, overrides)
    base = Path(args.config).parent if args.config else None
    print(f"snpd reproduce: {scenario.duration:g} s, seed {scenario.seed}, camera '{scenario.camera_kind}', "
          f"lambda {scenario.controller.neuron_x.lam:g} vs 0 -> {args.out}")
    summary = reproduce(scenario, args.out, base)
    print(comparison_table(summary))
    print(f"\nwrote {args.out}/fig5_errors.png, fig6_weights.png, fig7_controls.png, summary.json "
          f"and the run folders regularized/, unregularized/")
    return 0


def register(subparsers) -> None:  # noqa: ANN001 - argparse's private subparsers action
    rep = subparsers.add_parser(
        "reproduce", help="run the paper's experiment (Figs 5-7), regularized vs unregularized",
        description="Run the paper's Sec. 5 experiment twice (lambda from the config, default 0.001, "
        "and lambda = 0) from the same seed and start, and write figures, time series and summaries.",
    )
    rep.add_argument("--out", default="runs/paper", help="output folder (default: runs/paper)")
    rep.add_argument("--duration", type=float, help="seconds to simulate (default 50, as the paper)")
    rep.add_argument("--seed", type=int, help="random seed (default 0)")
    rep.add_argument("--config", help="YAML file overriding any parameter (see README)")
    rep.add_argument("--camera", choices=["model", "render"], help="camera: fast noise model (default) or rendered frames + AprilTag detection")
    rep.set_defaults(func=cmd_reproduce)
