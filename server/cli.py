"""The ``uvms`` command: ``serve``, ``bench``, ``run``, ``sweep``, ``results``, ``workspace``, ``model``.

An application of the library, like the web server, so it lives outside ``uvms/``: ``import uvms``
never pulls the web stack, and only ``serve`` and ``bench server`` import it (lazily, so the
headless commands start fast).
"""

from __future__ import annotations

import argparse
import sys

from server.workspace_cli import add_workspace_parser
from uvms.errors import UVMSError


def _serve(args: argparse.Namespace) -> int:
    from server.main import serve

    return int(serve(args))


def _bench(args: argparse.Namespace) -> int:
    from uvms.bench import main

    sections = list(args.section or [])
    if args.server:
        sections.append("server")

    def server() -> list[str]:
        # the load test drives a real server: an application-side section the library cannot own
        from server.bench import bench_lines

        return bench_lines()

    return main(sections or None, extra={"server": server})


def _run(args: argparse.Namespace) -> int:
    from uvms.scenario.batch import run_command

    return run_command(args.scenarios, args.out, args.jobs, not args.no_plots)


def _sweep(args: argparse.Namespace) -> int:
    from uvms.scenario.sweep import sweep_command

    return sweep_command(args.sweep, args.out, args.backend, args.address, args.jobs, args.report)


def _results(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvms.scenario.results import build

    path = build(Path(args.out), Path(args.runs_dir), args.jobs)
    print(f"wrote {path}")
    return 0


def _model_export(args: argparse.Namespace) -> int:
    from uvms.model import load_model

    model = load_model(None if args.model == "reference" else args.model)
    toml = model.export(args.out)
    print(f"wrote {toml.with_suffix('.urdf')} and {toml}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``uvms`` command."""
    parser = argparse.ArgumentParser(prog="uvms", description="Underwater vehicle-manipulator simulator")
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="start the simulator and open it in a browser")
    # the flags, their help and defaults are the server's settings (``server.settings``)
    from server.settings import add_arguments

    add_arguments(serve)
    serve.add_argument(
        "--foxglove",
        dest="foxglove_port",
        type=int,
        nargs="?",
        const=8765,
        default=None,
        metavar="PORT",
        help="also serve the live state to Foxglove (ws://HOST:PORT, default 8765, env UVMS_FOXGLOVE_PORT)",
    )
    serve.set_defaults(func=_serve)
    bench = sub.add_parser("bench", help="print speed figures and ratios against baselines")
    bench.add_argument(
        "section",
        nargs="*",
        help="sections: dynamics, workspace, closed_loop, batch, gym, actuation, scenario, mujoco, server (default: "
        "all but server)",
    )
    bench.add_argument(
        "--server", action="store_true", help="also run the server benchmark (minutes: four load cases, two starts)"
    )
    bench.set_defaults(func=_bench)
    run = sub.add_parser("run", help="run scenario files headless (several files or globs run in parallel)")
    run.add_argument("scenarios", nargs="+", help="scenario TOML files, globs, or shipped scenario names")
    run.add_argument("--out", default=None, help="output folder (one sub-folder per scenario when several)")
    run.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    run.set_defaults(func=_run)
    sweep = sub.add_parser("sweep", help="run a scenario over a grid and/or a seeded Monte Carlo of its fields")
    sweep.add_argument("sweep", help="sweep TOML file (see sweeps/)")
    sweep.add_argument("--out", required=True, help="output folder: results.csv, summary.png; resumed if it exists")
    sweep.add_argument("--backend", choices=("pool", "ray"), default="pool", help="local process pool, or Ray")
    sweep.add_argument("--address", default=None, help="Ray cluster address (default: a local Ray instance)")
    sweep.add_argument("--jobs", type=int, default=None, help="worker processes or local Ray CPUs (default: cores)")
    sweep.add_argument("--report", default=None, help="also put the result table into this Markdown file")
    sweep.set_defaults(func=_sweep)
    results = sub.add_parser("results", help="run every shipped scenario and write the results table")
    results.add_argument("--out", default="docs/results.md")
    results.add_argument("--runs-dir", default="runs/results")
    results.add_argument("--jobs", type=int, default=None)
    results.set_defaults(func=_results)
    add_workspace_parser(sub)
    model = sub.add_parser("model", help="model files").add_subparsers(dest="model_command", required=True)
    export = model.add_parser("export", help="write a model as DIR/<name>.urdf plus DIR/<name>.toml (hydrodynamics)")
    export.add_argument("model", nargs="?", default="reference", help="model TOML, or 'reference' (default)")
    export.add_argument("--out", required=True, help="output folder")
    export.set_defaults(func=_model_export)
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
