"""The ``snpd`` command: adaptive leader-follower formation control with a regularized-EKF SNPD."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from snpd.errors import ParameterError


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from snpd.experiments.config import load_scenario
    from snpd.experiments.reproduce import reproduce
    from snpd.report.figures import comparison_table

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


def _cmd_sweep(args: argparse.Namespace) -> int:
    from snpd.experiments.config import ConfigError
    from snpd.experiments.batch import compiled_available, control_steps, resolve_engine
    from snpd.errors import ParameterError
    from snpd.experiments.sweep import PRESETS, expand, load_sweep, run_sweep
    from snpd.report.sweep_figures import aggregate, plot_sweep, read_results, write_aggregate

    if (args.config is None) == (args.preset is None):
        raise ConfigError("--config/--preset", None, "give exactly one of --config FILE or --preset NAME")
    if args.workers < 1:
        raise ConfigError("--workers", args.workers, "must be >= 1")
    if args.preset is not None and args.preset not in PRESETS:
        raise ConfigError("--preset", args.preset, f"unknown preset; known: {', '.join(PRESETS)}")
    spec = load_sweep(args.preset if args.preset else args.config)
    name = args.preset or Path(args.config).stem
    out = Path(args.out or f"runs/sweep-{name}")
    runs, scenarios = expand(spec)  # validates every run before anything starts
    try:
        engine = resolve_engine(args.engine, control_steps(scenarios))
    except ParameterError as exc:
        raise ConfigError("--engine", exc.value, exc.reason) from exc
    if args.scheduler:
        where = f"Dask scheduler {args.scheduler}"
    else:
        where = f"{args.workers} thread(s)" if engine == "compiled" else f"{args.workers} worker process(es)"
    print(f"snpd sweep: {len(runs)} runs ({len(runs) // len(spec.seeds)} points x {len(spec.seeds)} seeds), "
          f"{scenarios[0].duration:g} s each, {engine} engine on {where} -> {out}")
    if args.engine == "auto" and not compiled_available():
        print("  (numba is not installed: pip install 'snpd[fast]' for the compiled engine, about 10x faster)")
    results = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                        chunk_size=args.chunk, progress=not args.no_progress, engine=engine,
                        expanded=(runs, scenarios))
    params, rows = read_results(results)
    agg = aggregate(params, rows)
    write_aggregate(agg, out / "summary.csv")
    figs = plot_sweep(agg, params, out, scenarios[0].duration)
    cols = params + ["n", "failure_fraction", "failure_time_median_s", "final_w1_x_mean", "saturation_last_10s_mean"]
    heads = [c.rsplit(".", 1)[-1] for c in params] + ["runs", "failed", "t_fail (med)", "w1_x (mean)", "sat. last 10 s"]
    width = max(12, *(len(h) for h in heads))
    print("  ".join(f"{h:>{width}}" for h in heads))
    for row in agg:
        print("  ".join(f"{'-' if row[c] is None else format(row[c], '.4g'):>{width}}" for c in cols))
    print(f"\nwrote {results}, {out / 'summary.csv'} and {len(figs)} figures in {out}")
    return 0


def _cmd_disturbance(args: argparse.Namespace) -> int:
    from snpd.experiments.config import read_config_file, scenario_from_dict, merge
    from snpd.experiments.disturbance import DEFAULT_DURATION, run_disturbance

    data = read_config_file(args.config) if args.config else {}
    overrides: dict = {"duration": args.duration or data.get("duration", DEFAULT_DURATION)}
    if args.camera:
        overrides["camera_kind"] = args.camera
    if args.seed is not None:
        overrides["seed"] = args.seed
    scenario = scenario_from_dict(merge(data, overrides))
    print(f"snpd experiment disturbance: {scenario.duration:g} s, camera '{scenario.camera_kind}' vs wheel odometry -> {args.out}")
    top = run_disturbance(scenario, args.out, Path(args.config).parent if args.config else None)
    for label in ("camera", "odometry"):
        d = top[label]["disturbance"]
        print(f"  poses from {label:9s}: true error after the slip {100 * d['true_rms_after_m']:.1f} cm RMS, "
              f"believed {100 * d['believed_rms_after_m']:.1f} cm")
    r = top["odometry_over_camera_true_rms_after"]
    print(f"  odometry / camera true error after the slip: {r:.1f}x" if r else "")
    print(f"wrote {args.out}/disturbance.png, summary.json and the run folders camera/, odometry/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="snpd", description="Adaptive leader-follower formation control with a regularized-EKF SNPD."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    rep = sub.add_parser(
        "reproduce", help="run the paper's experiment (Figs 5-7), regularized vs unregularized",
        description="Run the paper's Sec. 5 experiment twice (lambda from the config, default 0.001, "
        "and lambda = 0) from the same seed and start, and write figures, time series and summaries.",
    )
    rep.add_argument("--out", default="runs/paper", help="output folder (default: runs/paper)")
    rep.add_argument("--duration", type=float, help="seconds to simulate (default 50, as the paper)")
    rep.add_argument("--seed", type=int, help="random seed (default 0)")
    rep.add_argument("--config", help="YAML file overriding any parameter (see README)")
    rep.add_argument("--camera", choices=["model", "render"], help="camera: fast noise model (default) or rendered frames + AprilTag detection")
    rep.set_defaults(func=_cmd_reproduce)
    sw = sub.add_parser(
        "sweep", help="many runs over a grid or random ranges of parameters, in parallel",
        description="Run a parameter sweep (see snpd.experiments.sweep for the YAML format) into a results table, "
        "aggregated statistics and figures. Results are written as runs finish; --resume continues.",
    )
    sw.add_argument("--config", help="sweep specification (YAML)")
    sw.add_argument("--preset", help="a built-in sweep: lambda")
    sw.add_argument("--out", help="output folder (default runs/sweep-NAME)")
    sw.add_argument("--workers", type=int, default=2,
                    help="local worker processes, or threads with the compiled engine (default 2)")
    sw.add_argument("--engine", default="auto", help="batch engine: auto (compiled if numba is installed and "
                    "the sweep is large, else numpy), compiled, numpy (default auto)")
    sw.add_argument("--scheduler", help="address of a Dask distributed scheduler (instead of local workers)")
    sw.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    sw.add_argument("--chunk", type=int, default=None,
                    help="runs per lockstep batch / task (default 500; 2500 with the compiled engine)")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.set_defaults(func=_cmd_sweep)
    ex = sub.add_parser("experiment", help="experiments beyond the paper: disturbance")
    exs = ex.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    di = exs.add_parser(
        "disturbance", help="a wheel slips: poses from the camera vs from wheel odometry",
        description="Run the scenario twice with the same wheel-slip disturbance (default: follower 1's right "
        "wheel without grip from 20 s to 23 s), with poses from the overhead camera and from wheel odometry.",
    )
    di.add_argument("--config", help="YAML overriding any parameter; 'disturbances' sets the slip")
    di.add_argument("--out", default="runs/disturbance", help="output folder (default runs/disturbance)")
    di.add_argument("--duration", type=float, help="seconds (default 60)")
    di.add_argument("--seed", type=int)
    di.add_argument("--camera", choices=["model", "render"], help="the camera variant's camera (default model)")
    di.set_defaults(func=_cmd_disturbance)
    from snpd.cli import compare as cli_compare, ros as cli_ros, vision as cli_vision  # none imports rclpy or OpenCV until a command runs

    cli_compare.register(sub)
    cli_vision.register(sub)
    cli_ros.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # e.g. piped into `head`: not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except ParameterError as exc:
        print(f"snpd {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
