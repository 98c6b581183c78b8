"""``uvms workspace build``: generate W_s for the arm of a model TOML and save it (thesis 3.2.2.2).

Wire it into the main parser with :func:`add_workspace_parser`; the handler returns the exit
status (0 on success, 1 when the model or the workspace is rejected, with the reason on stderr).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from uvms.errors import UVMSError

if TYPE_CHECKING:
    from uvms.workspace import Workspace


def add_workspace_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``workspace build`` to an argparse sub-parser set; returns the ``workspace`` parser."""
    ws = subparsers.add_parser("workspace", help="build and inspect the dexterous workspace W_s")
    sub = ws.add_subparsers(dest="workspace_command", required=True)
    build = sub.add_parser("build", help="generate W_s for the model's arm and save it (mesh + JSON sidecar)")
    # the options' defaults are DexterityOptions' (None here: the generation module, with trimesh and
    # scipy, is imported by this command only, not by every `uvms` command such as `serve`)
    build.add_argument(
        "--model", default=None, help="a shipped model's name or a model TOML (default: the reference model)"
    )
    build.add_argument("--out", type=Path, default=Path("workspace.ply"), help="output mesh (default: %(default)s)")
    build.add_argument("--recipe", choices=("dexterous", "thesis"), default="dexterous")
    build.add_argument("--samples", type=int, default=None, help="joint samples (dexterous)")
    build.add_argument("--voxel", type=float, default=None, help="voxel side [m] (dexterous)")
    build.add_argument("--min-coverage", type=float, default=None)
    build.add_argument("--min-conditioning", type=float, default=None)
    build.add_argument("--joint-margin", type=float, default=None, help="[rad]")
    build.add_argument("--body-clearance", type=float, default=None, help="distance from the vehicle box [m]")
    build.add_argument("--base-clearance", type=float, default=None, help="distance from the arm base [m]")
    build.add_argument("--seed", type=int, default=None)
    build.add_argument(
        "--compare-reference",
        action="store_true",
        help="print volume and Hausdorff distance against the shipped thesis mesh",
    )
    build.set_defaults(func=run_build)
    structures = sub.add_parser(
        "structures",
        help="check the shipped W_s meshes of the models and rewrite their structures files (<mesh>.npz), which "
        "spare a start checking the mesh and compiling the kernels that build its grid and BVH",
    )
    structures.set_defaults(func=run_structures)
    return ws


#: The shipped meshes a model uses as W_s: their structures files ship beside them (the benchmark's
#: Poisson mesh builds its own into the user's cache on first use).
MODEL_MESHES = ("thesis", "reference_arm", "bluerov2_alpha5")


def run_structures(args: argparse.Namespace) -> int:
    """Handler of ``uvms workspace structures``."""
    # imported by the handlers: every ``uvms`` command (``serve`` too) builds this parser
    from uvms.workspace import Workspace, shipped_mesh_path

    for name in MODEL_MESHES:
        try:
            path = Workspace.write_structures(shipped_mesh_path(name))
        except UVMSError as exc:
            print(f"uvms workspace structures: {name}: {exc}", file=sys.stderr)
            return 1
        print(f"wrote {path}")
    return 0


def run_build(args: argparse.Namespace) -> int:
    """Handler of ``uvms workspace build``."""
    from uvms.control.config import ControlConfig
    from uvms.model import load_model
    from uvms.workspace import shipped_workspace
    from uvms.workspace.generation import (
        DexterityOptions,
        DHArm,
        VehicleBox,
        compare_workspaces,
        generate_dexterous_workspace,
        thesis_workspace,
    )

    try:
        model = load_model(args.model)
        arm = DHArm.from_model(model)
        events = ControlConfig.of_model(model).vehicle
        t0 = time.perf_counter()
        ws: Workspace
        if args.recipe == "thesis":
            ws = thesis_workspace(arm, events.ws_center, events.wi_radius)
        else:
            given = {
                "n_samples": args.samples, "seed": args.seed, "voxel": args.voxel, "joint_margin": args.joint_margin,
                "min_conditioning": args.min_conditioning, "min_coverage": args.min_coverage,
                "body_clearance": args.body_clearance, "base_clearance": args.base_clearance,
            }  # fmt: skip
            options = DexterityOptions(
                **{k: v for k, v in given.items() if v is not None}, vehicle=VehicleBox.from_model(model)
            )
            ws = generate_dexterous_workspace(arm, options).workspace
        elapsed = time.perf_counter() - t0
        path = ws.save(args.out)
        print(f"{args.recipe} W_s for {model.name}: {ws} built in {elapsed:.1f} s")
        print(f"saved {path}, {path.name}.json and {path.name}.npz")
        if args.compare_reference:
            for line in compare_workspaces(ws, shipped_workspace("thesis")).lines("built", "thesis"):
                print(line)
    except UVMSError as exc:
        print(f"uvms workspace build: {exc}", file=sys.stderr)
        return 1
    return 0
