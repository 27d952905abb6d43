"""The ``nfmp generate`` and ``nfmp execute`` subcommands; :func:`register` adds them to an argparse CLI.

Nothing here imports PyBullet until a command runs, so ``import nfmp.sim.commands`` works without the ``sim``
extra; running a command without it prints the install hint and returns exit code 2. The simulator knows nothing
of the networks: ``execute --trajectories RUN_DIR`` asks the caller's ``predict_run`` for a run's trajectories.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from nfmp.assignments import number_assignments
from nfmp.errors import NfmpError

if TYPE_CHECKING:
    from nfmp.data import DemonstrationSet

TASK_NAMES = ("peg-in-hole", "wall-avoidance", "pick-place-wall", "tilted-box")


PredictRun = Callable[[Path, "DemonstrationSet"], np.ndarray]
"""``(run_dir, dataset) -> (S, T, n)``: the trajectories the method trained in ``run_dir`` predicts for every scene
of ``dataset`` (its best mode where it has several)."""


def register(subparsers, predict_run: PredictRun | None = None) -> None:
    """Add the ``generate`` and ``execute`` parsers to an ``argparse`` subparsers object; ``execute`` replays
    ``predict_run``'s trajectories when ``--trajectories`` is a run folder (without one, it refuses a folder).

    Each parser's ``func`` default takes the parsed arguments and returns an exit code.
    """
    from nfmp.sim.camera import DEFAULT_SUPERSAMPLING
    from nfmp.sim.perturb import PERTURBATIONS

    generate = subparsers.add_parser(
        "generate",
        help="generate a simulated dataset of expert demonstrations",
        description=(
            "Build scenes of a simulated task on a grid (each task parameter at G evenly spaced values between its "
            "bounds; G=3 is the training grid, 4 and 5 test grids), at random, from a set the task names or as the "
            "consecutive frames of a moving scene (--sequence, for nfmp replan), observe "
            "them (the scene camera's image; tilted-box: eight depth images fused into a mesh and signed-distance "
            "samples), plan the scripted expert (every mode of a task with several right motions) and check "
            "it succeeds, and write an nfmp dataset folder."
        ),
    )
    generate.add_argument("task", choices=TASK_NAMES, help="the task")
    generate.add_argument("--grid", type=int, default=3, help="values per task parameter (default 3)")
    generate.add_argument("--random", type=int, metavar="N", help="instead of a grid, N scenes drawn uniformly in the bounds")
    generate.add_argument("--set", dest="named", metavar="NAME", help="instead of a grid, a scene set the task names (pick-place-wall: test, the 12 unseen scenes; tilted-box: train, the 9 training poses, and test, the 12 unseen ones)")
    generate.add_argument("--sequence", type=int, metavar="N", help="instead of a grid, N consecutive frames (demos in frame order) of a scene whose task parameters walk --step-mm per frame inside the bounds (peg-in-hole: the box moves; wall-avoidance: the walls), seeded by --seed")
    generate.add_argument("--scene", dest="scenes", action="append", metavar="K=V,...", help="instead of a grid, this scene, its task parameters as name=value pairs (e.g. x=0.7,y=0.1); repeat for more scenes")
    generate.add_argument("--outside-range", action="store_true", help="accept --scene parameters past the task's bounds (probe scenes for the out-of-distribution flag, up to what the simulator can build); the expert's motion is kept where it fails there and its failures are recorded in the manifest's metadata (expert_failures)")
    generate.add_argument("--step-mm", type=float, metavar="S", help="the step of a --sequence, mm per frame (default 2)")
    generate.add_argument("--distractors", type=int, default=0, metavar="N", help="add N objects the task does not involve to every scene, where no expert path touches them (pick-place-wall)")
    generate.add_argument("--out", required=True, type=Path, help="dataset folder to write")
    generate.add_argument("--depth-views", type=Path, metavar="DIR", help="also write each scene's depth images and their cameras.json into DIR/<demo> (tilted-box), the folders nfmp fuse reads")
    generate.add_argument("--seed", type=int, default=0, help="seed of the random scenes (default 0)")
    generate.add_argument("--overwrite", action="store_true", help="replace --out if it already holds something (it is replaced whole, once the new dataset is complete)")
    generate.add_argument("--image-size", type=int, default=128, help="scene image side in pixels (default 128)")
    generate.add_argument(
        "--supersampling",
        type=int,
        default=DEFAULT_SUPERSAMPLING,
        metavar="N",
        help=f"rays per pixel side of the scene camera, averaged into the pixel as a real camera integrates light (default {DEFAULT_SUPERSAMPLING}; 1: one ray per pixel, aliased edges, as datasets generated before 2026-12-24)",
    )
    generate.add_argument("--depth-noise", type=float, default=0.0, metavar="MM", help="Gaussian noise (standard deviation, mm) on every depth pixel (tilted-box; default 0)")
    generate.add_argument("--depth-dropout", type=float, default=0.0, metavar="SHARE", help="share of depth pixels left without a measurement (tilted-box; default 0)")
    generate.add_argument(
        "--perturb",
        metavar="NAME=LEVEL,...",
        help=(
            "what a real camera adds, drawn per scene from --seed (default: none): "
            + "; ".join(f"{p.name}= {p.description} ({p.unit}, {p.low:g}-{p.high:g})" for p in PERTURBATIONS.values())
            + ". 'realistic' is light=0.3,camera=5,noise=3,jpeg=85,clutter=2 (tilted-box: depth-noise=3,depth-edge=0.05); "
            "levels after it replace its own, e.g. realistic,noise=6"
        ),
    )
    generate.set_defaults(func=_run_generate)

    execute = subparsers.add_parser(
        "execute",
        help="replay joint trajectories in simulation and report task success",
        description=(
            "Rebuild each scene of a simulated dataset from its task parameters, replay one joint trajectory per "
            "scene with position control and report per-scene success and the overall rate. Without "
            "--trajectories the dataset's own expert trajectories are replayed."
        ),
    )
    execute.add_argument("task", choices=TASK_NAMES, help="the task")
    execute.add_argument("--data", required=True, type=Path, help="dataset folder (made by nfmp generate)")
    execute.add_argument(
        "--trajectories",
        type=Path,
        help='.npy (S, T, 6) or .json {"trajectories": [[[...]]]} joint angles in rad (pick-place-wall: (S, T, 3) tool '
        "positions in m), in the dataset's demo order; or a trained run folder (any method of nfmp train), which then "
        "predicts every scene of the dataset (its best mode for an implicit motion field)",
    )
    execute.add_argument("--modes", choices=("best", "all"), default="best", help="all: replay every mode of each scene of a --trajectories .json written by nfmp predict --modes all, reported as <scene>#k (default best: one trajectory per scene)")
    execute.add_argument("--json", type=Path, metavar="OUT", help="also write the report as JSON")
    execute.add_argument("--force", action="store_true", help="replay trajectories that leave the dataset's joint_limits / max_joint_step (with a warning) instead of refusing")
    execute.set_defaults(func=lambda args: _run_execute(args, predict_run))


def _run_generate(args: argparse.Namespace) -> int:
    def run() -> int:
        from nfmp.sim.generate import generate

        if args.step_mm is not None and args.sequence is None:
            raise NfmpError("--step-mm is the step of a --sequence; give --sequence N too")
        if args.outside_range and not args.scenes:
            raise NfmpError("--outside-range accepts the parameters of --scene past the task's bounds; give --scene K=V,... too")
        from nfmp.sim.perturb import Perturbations
        from nfmp.sim.tasks import get_task

        scenes = None if args.scenes is None else [number_assignments(text, "--scene") for text in args.scenes]
        perturbations = None
        if args.perturb is not None:
            task = get_task(args.task)
            perturbations = Perturbations.parse(args.perturb, task.scene_modality)
            perturbations.check_task(task)
        grid = None if any(option is not None for option in (args.random, args.named, args.sequence, scenes)) else args.grid
        dataset = generate(
            args.task,
            args.out,
            overwrite=args.overwrite,
            depth_views_dir=args.depth_views,
            grid=grid,
            random=args.random,
            named=args.named,
            sequence=args.sequence,
            step_mm=None if args.sequence is None else (2.0 if args.step_mm is None else args.step_mm),
            scenes=scenes,
            outside_range=args.outside_range,
            distractors=args.distractors,
            seed=args.seed,
            image_size=args.image_size,
            supersampling=args.supersampling,
            depth_noise_mm=args.depth_noise,
            depth_dropout=args.depth_dropout,
            perturbations=perturbations,
            progress=True,
        )
        print(f"wrote {len(dataset)} {args.task} demonstrations to {args.out}")
        return 0

    return _guarded(run)


def _run_execute(args: argparse.Namespace, predict_run: PredictRun | None) -> int:
    def run() -> int:
        from nfmp.data import load_dataset
        from nfmp.sim.execute import check_trajectories, execute_trajectories, load_mode_trajectories, load_trajectories

        dataset = load_dataset(args.data)
        if args.modes == "all":
            return _execute_every_mode(args, dataset, load_mode_trajectories, execute_trajectories)
        if args.trajectories is not None and args.trajectories.is_dir():
            if predict_run is None:
                raise NfmpError(f"{args.trajectories}: a run folder; this command line replays trajectory files only (nfmp execute predicts with runs)")
            trajectories = predict_run(args.trajectories, dataset)
        else:
            trajectories = load_trajectories(args.trajectories) if args.trajectories else None
        if trajectories is not None:
            from nfmp.safety import MotionLimits

            limits = MotionLimits.of(dataset)
            trajectories = check_trajectories(trajectories, len(dataset), dataset.num_joints)
            for warning in limits.enforce(trajectories, dataset.joint_names, [d.name for d in dataset.demos], args.force):
                print(f"warning (--force): {warning}", file=sys.stderr)
        return _report(args, execute_trajectories(args.task, dataset, trajectories, progress=True))

    return _guarded(run)


def _execute_every_mode(args: argparse.Namespace, dataset: DemonstrationSet, load_modes, execute) -> int:
    """``execute --modes all``: every mode of each scene of a ``predict --modes all`` JSON, checked against the
    dataset's motion limits like one trajectory per scene."""
    from nfmp.safety import MotionLimits

    if args.trajectories is None or args.trajectories.is_dir() or args.trajectories.suffix.lower() != ".json":
        raise NfmpError("--modes all replays the .json of nfmp predict --modes all; give it as --trajectories FILE.json")
    modes = load_modes(args.trajectories)
    if len(modes) != len(dataset):
        raise NfmpError(f"{args.trajectories}: has the modes of {len(modes)} scenes, {args.data} has {len(dataset)}")
    labels = [f"{demo.name}#{k}" for demo, every in zip(dataset.demos, modes) for k in range(len(every))]
    for warning in MotionLimits.of(dataset).enforce(np.concatenate(modes), dataset.joint_names, labels, args.force):
        print(f"warning (--force): {warning}", file=sys.stderr)
    return _report(args, execute(args.task, dataset, modes=modes, progress=True))


def _report(args: argparse.Namespace, report) -> int:
    """Print an execution report and write it as JSON where ``--json`` asks."""
    print(report.format_table())
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report.to_dict(), indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _guarded(run) -> int:
    """Run a command; print nfmp errors (including the missing-``sim``-extra hint) as one line, exit code 2."""
    try:
        return run()
    except ImportError as err:
        print(f"error: the simulator is not installed ({err.name or err}); run: pip install 'nfmp[sim]'", file=sys.stderr)
        return 2
    except NfmpError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
