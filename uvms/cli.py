"""The ``uvms`` command: ``serve``, ``bench``, ``workspace`` (and more as features land)."""

from __future__ import annotations

import argparse
import sys

from uvms.errors import UVMSError
from uvms.workspace_cli import add_workspace_parser


def _serve(args: argparse.Namespace) -> int:
    try:
        from server.main import serve
    except ImportError:
        return _headless_demo(args)
    return int(serve(args))


def _headless_demo(args: argparse.Namespace) -> int:
    """Until the web server lands: run the reference UVMS headless for a few seconds and report."""
    import time

    import numpy as np

    from uvms import integrate, load_model

    print("uvms serve: the web server is not built yet; running a headless demo of the plant instead.")
    model = load_model(args.model)
    xi, zeta = model.xi0.copy(), np.zeros(12)
    t0 = time.perf_counter()
    steps = round(args.duration / model.dt)
    for _ in range(steps):
        xi, zeta = integrate(model, xi, zeta, np.zeros(12), model.current0, model.dt)
    wall = time.perf_counter() - t0
    print(
        f"released at rest in current {model.current0.tolist()} m/s for {args.duration:.1f} s: "
        f"vehicle at {np.round(xi[:3], 3).tolist()} m; {args.duration / wall:.0f}x real time"
    )
    return 0


def _bench(args: argparse.Namespace) -> int:
    from uvms.bench import main

    return main(args.section or None)


def _run(args: argparse.Namespace) -> int:
    from uvms.scenario.batch import run_command

    return run_command(args.scenarios, args.out, args.jobs, not args.no_plots)


def _results(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvms.scenario.results import build

    path = build(Path(args.out), Path(args.runs_dir), args.jobs)
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``uvms`` command."""
    parser = argparse.ArgumentParser(prog="uvms", description="Underwater vehicle-manipulator simulator")
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="start the simulator and open it in a browser")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--viser-port", type=int, default=8080)
    serve.add_argument("--model", default=None, help="parameter TOML (default: the reference UVMS)")
    serve.add_argument("--duration", type=float, default=5.0, help="headless demo length [s]")
    serve.set_defaults(func=_serve)
    bench = sub.add_parser("bench", help="print speed figures and ratios against baselines")
    bench.add_argument("section", nargs="*", help="sections to run (default: all)")
    bench.set_defaults(func=_bench)
    run = sub.add_parser("run", help="run scenario files headless (several files or globs run in parallel)")
    run.add_argument("scenarios", nargs="+", help="scenario TOML files, globs, or shipped scenario names")
    run.add_argument("--out", default=None, help="output folder (one sub-folder per scenario when several)")
    run.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    run.set_defaults(func=_run)
    results = sub.add_parser("results", help="run every shipped scenario and write the results table")
    results.add_argument("--out", default="docs/results.md")
    results.add_argument("--runs-dir", default="runs/results")
    results.add_argument("--jobs", type=int, default=None)
    results.set_defaults(func=_results)
    add_workspace_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, dispatch, and turn library errors into a one-line message and exit 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except UVMSError as exc:
        print(f"uvms {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
