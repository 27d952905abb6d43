"""The ``nfmp`` command line: validate, train, predict, evaluate, replan, calibrate, reconstruct, fuse, demo, benchmark, sweep (+ generate,
execute, view with ``sim``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from nfmp import __version__
from nfmp.codecs.fusion import FusionConfig
from nfmp.errors import OUT_OF_DISTRIBUTION_EXIT, NfmpError, OutOfDistributionError
from nfmp.ood import DEFAULT_MARGIN
from nfmp.replan import ReplanConfig

if TYPE_CHECKING:
    from nfmp.data import DatasetSummary


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except OutOfDistributionError as err:
        print(f"error: {err}", file=sys.stderr)
        return OUT_OF_DISTRIBUTION_EXIT
    except NfmpError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # unwritable or vanished paths: say which, without a traceback
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{err.strerror or err}", file=sys.stderr)
        return 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nfmp",
        description="Neural Field Movement Primitives: learn scenes and motions jointly from a few demonstrations.",
    )
    parser.add_argument("--version", action="version", version=f"nfmp {__version__}")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND")

    validate = commands.add_parser("validate", help="check a dataset folder and summarise it", description="Load and validate a dataset folder; print a summary or the problem.")
    validate.add_argument("data", type=Path, metavar="DATA_DIR", help="dataset folder with a manifest.json")
    validate.set_defaults(func=_validate)

    train = commands.add_parser("train", help="train a model on a dataset", description="Train NFMP (or a baseline) on a dataset folder into a run folder.")
    train.add_argument("data", type=Path, metavar="DATA_DIR", help="training dataset folder")
    train.add_argument("--out", type=Path, required=True, metavar="RUN_DIR", help="run folder to write (weights, config, logs)")
    train.add_argument("--method", default="nfmp", help="nfmp (default) or a baseline: tp-cnmp, tp-cnmp-encoder, c-cnmp, c-cnmp-dcgan, nearest, tp-interp (see docs/baselines.md)")
    train.add_argument("--preset", help="demo (fast on a CPU), paper (the paper's sizes) or official (the authors' sizes, nfmp only); default demo")
    train.add_argument("--config", type=Path, metavar="FILE", help="a JSON file holding a full nfmp config (as run.json's config, or a sweep's best_config.json); instead of --preset, --set applies on top (nfmp only)")
    train.add_argument("--steps", type=int, help="nfmp: how often each demo is trained on (train.steps; more demos than train.demos_per_step take proportionally more optimiser steps; default: the preset's); tp-cnmp and c-cnmp: their step budget")
    train.add_argument("--seed", type=int, help="random seed (default: the preset's, 0)")
    train.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    train.add_argument("--resume", action="store_true", help="continue an interrupted run in RUN_DIR from its last checkpoint, or extend a run with a larger --steps (its coarse-to-fine schedule keeps its length; nfmp only)")
    train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override an nfmp config option, e.g. train.pixels_per_scene=2048 (repeatable; nfmp only)")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.set_defaults(func=_train)

    predict = commands.add_parser(
        "predict",
        help="predict trajectories for new scenes",
        description="Predict a trajectory for each scene with the method of RUN_DIR (NFMP: test-time optimisation, then the decoded motion); CSV, JSON or NPY by the extension of --out.",
    )
    predict.add_argument("run", type=Path, metavar="RUN_DIR", help="the run folder of any method")
    predict.add_argument("--scene", type=Path, action="append", required=True, metavar="FILE", help="a scene file (PNG for RGB); repeat for several")
    predict.add_argument("--task-parameters", action="append", default=[], metavar="NAME=V,...", help="the task parameters of each --scene, in the same order (methods conditioned on them: tp-cnmp, tp-interp)")
    predict.add_argument("--out", type=Path, required=True, metavar="FILE", help="output .csv, .json or .npy")
    predict.add_argument("--steps", type=int, help="time steps of the output trajectory (default: the training resolution)")
    predict.add_argument("--modes", choices=("best", "all"), default="best", help="best: one trajectory per scene (default); all: every distinct motion a multi-valued (implicit) field gives, best first, with its cost (.csv or .json)")
    predict.add_argument("--duration", type=float, metavar="SECONDS", help="write times in seconds over a motion of this length (default: normalised time in [0, 1])")
    predict.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="change an inference option, e.g. tto.steps=150 (repeatable; nfmp: tto.*)")
    predict.add_argument("--device", default="cpu", help="cpu or cuda (default cpu; nfmp only)")
    predict.add_argument("--force", action="store_true", help="write trajectories that leave the training dataset's joint_limits / max_joint_step (with a warning) instead of refusing")
    predict.add_argument("--strict", action="store_true", help=f"write nothing (exit {OUT_OF_DISTRIBUTION_EXIT}) if any scene is out of distribution: its reconstruction error above the run's calibrated bound, or its novelty above the limit: a patch showing what no demonstration showed there, or less than any did (nfmp only)")
    predict.set_defaults(func=_predict)

    evaluate = commands.add_parser("evaluate", help="evaluate a run on a test dataset", description="Predict every test scene with the method of RUN_DIR; joint error (per-step L2 over joints, averaged; against the nearest demonstrated trajectory where a scene has several) and per-joint MAE.")
    evaluate.add_argument("run", type=Path, metavar="RUN_DIR", help="the run folder of any method")
    evaluate.add_argument("--data", type=Path, required=True, metavar="TEST_DIR", help="test dataset folder")
    evaluate.add_argument("--json", type=Path, metavar="FILE", help="write the metrics as JSON")
    evaluate.add_argument("--execute", action="store_true", help="also replay the predictions in simulation (needs the sim extra and a simulated dataset)")
    evaluate.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="change an inference option, e.g. tto.steps=150 (repeatable; nfmp: tto.*)")
    evaluate.add_argument("--device", default="cpu", help="cpu or cuda (default cpu; nfmp only)")
    evaluate.set_defaults(func=_evaluate)

    replan = commands.add_parser(
        "replan",
        help="re-plan an nfmp run's motion frame by frame along a moving scene",
        description=(
            "Replay the frames of a moving scene through nfmp.replan.Replanner: the first frame gets the run's test-time "
            "optimisation, every later one starts from the previous frame's hull weights (--recheck: or from a training "
            "demo that explains it better) and takes a few steps. Prints each "
            "frame's latency (and median, p95) and, when the frames are a dataset folder with trajectories (nfmp generate "
            "--sequence), the joint error to them."
        ),
    )
    replan.add_argument("run", type=Path, metavar="RUN_DIR", help="an nfmp run folder")
    replan.add_argument("--frames", type=Path, required=True, metavar="DIR", help="a dataset folder (its demos in order) or a folder of PNG images (in name order)")
    replan.add_argument("--out", type=Path, metavar="FILE", help="write every frame's trajectory: .csv, .json or .npy")
    replan.add_argument("--steps", type=int, default=ReplanConfig.steps, help=f"TTO steps of a warm-started frame (default {ReplanConfig.steps})")
    replan.add_argument("--pixels", type=int, default=ReplanConfig.pixels_per_scene, help=f"pixels sampled per warm step (default {ReplanConfig.pixels_per_scene})")
    replan.add_argument("--lr", type=float, default=ReplanConfig.lr, help=f"Adam's learning rate on a warm-started frame (default {ReplanConfig.lr:g})")
    replan.add_argument("--error-pixels", type=int, default=ReplanConfig.error_pixels, help=f"pixels a warm frame's reconstruction error (the out-of-distribution check) is estimated on; 0: every pixel (default {ReplanConfig.error_pixels})")
    replan.add_argument("--recheck", action="store_true", help="restart a frame from the training demo that explains it best where that demo explains it better than the previous frame's weights (for scenes that jump)")
    replan.add_argument("--force", action="store_true", help="write trajectories that leave the training dataset's joint_limits / max_joint_step (with a warning) instead of refusing")
    replan.set_defaults(func=_replan)

    calibrate = commands.add_parser(
        "calibrate",
        help="(re)compute an nfmp run's out-of-distribution calibration",
        description=(
            "Fit every training scene by test-time optimisation on the hull of the other training embeddings (leave one out) "
            "and store margin x the largest error in the run as the bound above which predict and evaluate flag a scene as "
            "out of distribution; store what the training scenes show where (for images: each pixel's colour range), so that a "
            "patch of new content larger than the novelty limit (for images: a share of the image) flags a scene too. Training does this already; use it for "
            "runs from before, or to change the margin or the limit."
        ),
    )
    calibrate.add_argument("run", type=Path, metavar="RUN_DIR", help="an nfmp run folder")
    calibrate.add_argument("--data", type=Path, required=True, metavar="TRAIN_DIR", help="the dataset the run was trained on")
    calibrate.add_argument("--margin", type=float, default=DEFAULT_MARGIN, help=f"bound = margin x the largest leave-one-out error (default {DEFAULT_MARGIN})")
    calibrate.add_argument("--novelty-limit", type=float, help="the largest novelty in distribution (default: the scene modality's, 0.01 of the image for rgb)")
    calibrate.set_defaults(func=_calibrate)

    reconstruct = commands.add_parser(
        "reconstruct",
        help="export the learned scenes and an interpolation between two of them",
        description=(
            "Export the scene field for every training demo and for embeddings interpolated between two demos, in the "
            "scene modality's format (rgb: PNG images; sdf: PLY meshes by marching cubes), with PNG pictures of both."
        ),
    )
    reconstruct.add_argument("run", type=Path, metavar="RUN_DIR", help="a trained run folder")
    reconstruct.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the exported scenes and pictures")
    reconstruct.add_argument("--data", type=Path, metavar="DATA_DIR", help="the training dataset, to show ground truth beside the renders")
    reconstruct.add_argument("--between", type=int, nargs=2, metavar=("I", "J"), help="demo indices to interpolate between (default: first and last)")
    reconstruct.add_argument("--frames", type=int, default=7, help="images in the interpolation strip (default 7)")
    reconstruct.set_defaults(func=_reconstruct)

    fuse = commands.add_parser(
        "fuse",
        help="fuse depth images into a surface scene (mesh.ply + sdf.npz)",
        description=(
            "Fuse depth images (16-bit PNG in mm or float .npy in m) taken by pinhole cameras with known poses, as listed "
            "in a cameras.json (see nfmp.codecs.depth), into a TSDF, extract its mesh and sample signed distances: writes "
            "SCENE_DIR/mesh.ply and SCENE_DIR/sdf.npz, the scene files of the sdf modality. Needs the surface extra."
        ),
    )
    fuse.add_argument("depth_dir", type=Path, metavar="DEPTH_DIR", help="folder with the depth images")
    fuse.add_argument("--cameras", type=Path, metavar="FILE", help="the cameras.json (default DEPTH_DIR/cameras.json)")
    fuse.add_argument("--out", type=Path, required=True, metavar="SCENE_DIR", help="folder for mesh.ply and sdf.npz")
    fuse.add_argument("--bounds", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"), help="fusion box (m; default: the bounds of cameras.json); a dataset's scenes share one box")
    fuse.add_argument("--voxel", type=float, default=FusionConfig.voxel, help=f"voxel side in m (default {FusionConfig.voxel})")
    fuse.add_argument("--truncation", type=float, default=FusionConfig.truncation, help=f"TSDF truncation in m (default {FusionConfig.truncation})")
    fuse.add_argument("--samples", type=int, nargs=2, default=(FusionConfig.near_samples, FusionConfig.uniform_samples), metavar=("NEAR", "UNIFORM"), help=f"signed-distance samples near the surface and uniform in the box (default {FusionConfig.near_samples} {FusionConfig.uniform_samples})")
    fuse.add_argument("--seed", type=int, default=0, help="seed of the sampling (default 0)")
    fuse.set_defaults(func=_fuse)

    demo = commands.add_parser("demo", help="run the end-to-end peg-in-hole demo", description="Generate peg-in-hole 3x3 (train) and 4x4 (unseen test) in simulation, train NFMP, predict, execute in simulation and print the table.")
    demo.add_argument("--out", type=Path, default=Path("demo_output"), metavar="DIR", help="output folder (default demo_output); reused when run again")
    demo.add_argument("--steps", type=int, help="training steps (default: the demo preset's)")
    demo.add_argument("--no-execute", action="store_true", help="skip replaying the predictions in simulation")
    demo.set_defaults(func=_demo)

    benchmark = commands.add_parser(
        "benchmark",
        help="run the paper's generalisation benchmark (Table II) on the simulated tasks",
        description=(
            "Generate (or reuse) each task's training grid 3, test grids 4 and 5 and 20 random scenes in DIR/data, fit "
            "every method with every seed in DIR/runs (finished runs are reused, so an interrupted benchmark continues), "
            "score joint error and MAE on every set, replay every prediction in simulation, and write DIR/results.json, "
            "DIR/table.md and DIR/figures. Needs the sim extra."
        ),
    )
    benchmark.add_argument("kind", choices=["generalisation"], help="which benchmark (generalisation: Table II)")
    benchmark.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder; reused when run again")
    benchmark.add_argument("--tasks", metavar="LIST", help="comma-separated tasks (default peg-in-hole,wall-avoidance; --quick: peg-in-hole); pick-place-wall runs the multi-valued benchmark (its own table: NFMP with the implicit and the explicit motion field); tilted-box the surface benchmark (depth cameras, its own table)")
    benchmark.add_argument("--methods", metavar="LIST", help="comma-separated methods (default nfmp,tp-cnmp,tp-cnmp-encoder,c-cnmp,nearest,tp-interp)")
    benchmark.add_argument("--seeds", type=int, help="seeds per method (default 3; --quick: 1)")
    benchmark.add_argument("--preset", help="preset of every method: demo (default) or paper")
    benchmark.add_argument("--quick", action="store_true", help="small (peg-in-hole, 1 seed, NFMP demo budget, CNMP 1000 steps, test grid 4 and 5 random scenes): about 5 minutes")
    benchmark.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    benchmark.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an nfmp config option for every NFMP run, e.g. train.precision=bf16 (repeatable; a benchmark folder keeps the options it was made with)")
    _add_backend_options(benchmark)
    benchmark.add_argument("--quiet", action="store_true", help="no progress output")
    benchmark.set_defaults(func=_benchmark)

    sweep = commands.add_parser(
        "sweep",
        help="train and score nfmp with every combination of option values",
        description=(
            "Train nfmp on DATA with every combination of the --grid values (any --set option) and every seed, score each run "
            "on TEST (joint error and MAE, as nfmp evaluate; with --execute the simulated success too), and write "
            "DIR/results.json, DIR/table.md (sorted by mean test joint error, mean ± std over seeds), DIR/best_config.json "
            "(for nfmp train --config) and DIR/sweep.png (error against each swept option). Finished runs in DIR are reused, "
            "so an interrupted sweep continues; more seeds or values can be added to a finished one."
        ),
    )
    sweep.add_argument("data", type=Path, metavar="DATA", help="training dataset folder")
    sweep.add_argument("--test", type=Path, required=True, metavar="TEST", help="test dataset folder (unseen scenes of the same task)")
    sweep.add_argument("--grid", action="append", required=True, metavar="KEY=V1,V2", help="an option and its values, e.g. model.embedding_dim=16,32 (repeatable: every combination is trained; a tuple option's values separated by /)")
    sweep.add_argument("--seeds", type=int, default=3, help="seeds per combination (default 3)")
    sweep.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder; reused when run again")
    sweep.add_argument("--preset", default="demo", help="nfmp preset: demo (default), paper or official")
    sweep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a fixed option of every run, e.g. train.steps=500 (repeatable)")
    sweep.add_argument("--execute", action="store_true", help="also replay every test prediction in simulation (a simulated task's data and the sim extra)")
    sweep.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    _add_backend_options(sweep)
    sweep.add_argument("--quiet", action="store_true", help="no progress output")
    sweep.set_defaults(func=_sweep)

    from nfmp.sim import commands as sim_commands

    sim_commands.register(commands, _predict_run)
    return parser


def _predict_run(run_dir: Path, dataset) -> np.ndarray:
    """``(S, T, n)``: what the method trained in ``run_dir`` predicts for every scene of ``dataset``, for
    ``nfmp execute --trajectories RUN_DIR``."""
    from nfmp.methods import load_method

    method = load_method(run_dir)
    parameters = dataset.task_parameter_matrix() if dataset.task_parameter_bounds else None
    return method.predict(dataset.scene_list(), parameters, dataset.metadata.get("trajectory_steps", 100))


def _validate(args: argparse.Namespace) -> int:
    from nfmp.data import load_dataset

    dataset = load_dataset(args.data)
    print(f"{args.data}: valid")
    print(dataset.summary())
    return 0


def _train(args: argparse.Namespace) -> int:
    from nfmp.config import preset, with_overrides
    from nfmp.data import load_dataset
    from nfmp.train import train

    if args.method != "nfmp":
        return _train_baseline(args)
    options = [f"train.{k}={v}" for k, v in (("steps", args.steps), ("seed", args.seed)) if v is not None]
    config = with_overrides(preset(args.preset or "demo") if args.config is None else _config_file(args.config, args.preset), options + args.set)
    dataset = load_dataset(args.data)
    result = train(dataset, config, args.out, device=args.device, resume=args.resume, show_progress=not args.quiet)
    losses = ", ".join(f"{k} {v:.4g}" for k, v in result.final_losses.items())
    print(f"trained {result.steps} steps in {result.seconds:.1f} s -> {args.out}  ({losses})")
    return 0


def _config_file(path: Path, given_preset: str | None):
    """The full config in the JSON file ``path`` (:meth:`nfmp.config.Config.to_dict` output), strictly checked."""
    from nfmp.config import Config
    from nfmp.errors import ConfigError

    if given_preset is not None:
        raise ConfigError("--config holds a full config; give --preset or --config, not both")
    try:
        return Config.from_dict(json.loads(path.read_text()))
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path}: not valid JSON ({err})") from None
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


def _train_baseline(args: argparse.Namespace) -> int:
    import dataclasses

    from nfmp.data import load_dataset
    from nfmp.errors import ConfigError
    from nfmp.methods import METHODS

    if args.method not in METHODS:
        raise ConfigError(f"unknown method {args.method!r}; choose one of {', '.join(METHODS)}")
    for given, option in ((args.set, "--set"), (args.resume, "--resume"), (args.config, "--config")):
        if given:
            raise ConfigError(f"{option} is for nfmp only, not {args.method}")
    method = METHODS[args.method].from_preset(args.preset or "demo")
    if args.steps is not None:
        if "steps" not in {f.name for f in dataclasses.fields(method.config)}:
            raise ConfigError(f"{args.method} trains nothing, so it takes no --steps")
        method = type(method)(dataclasses.replace(method.config, steps=args.steps))
    info = method.fit(load_dataset(args.data), args.out, seed=args.seed or 0, device=args.device, show_progress=not args.quiet)
    print(f"fitted {args.method} ({info['steps']} steps, kept step {info['best_step']}) in {info['seconds']:.1f} s -> {args.out}")
    return 0


def _load_for_inference(args: argparse.Namespace):
    """The method of ``args.run`` on ``--device`` with the ``--set`` inference options applied."""
    from nfmp.methods import load_method

    method = load_method(args.run)
    method.to_device(args.device)
    method.configure_inference(args.set)
    return method


def _predict(args: argparse.Namespace) -> int:
    from nfmp.data import read_scene_file
    from nfmp.predictions import check_output_path, write_predictions
    from nfmp.safety import MotionLimits

    check_output_path(args.out, args.modes == "all")
    method = _load_for_inference(args)
    info = method.dataset
    scenes = [read_scene_file(path, info.scene_modality) for path in args.scene]
    parameters = _task_parameters(args.task_parameters, info.task_parameter_names, len(scenes))
    steps = info.trajectory_steps if args.steps is None else args.steps
    if steps < 2:
        raise NfmpError(f"--steps must be at least 2, got {steps}")
    if args.duration is not None and not (np.isfinite(args.duration) and args.duration > 0):
        raise NfmpError(f"--duration must be a positive number of seconds, got {args.duration}")
    names = [str(p) for p in args.scene]
    if args.strict:
        _check_calibrated(method, args.run)
    prediction = method.predict(scenes, parameters, steps, show_progress=True)
    trajectories, times, verdict = prediction.trajectories, prediction.times, prediction.verdict
    errors = weights = None
    if prediction.tto is not None:
        errors, weights = prediction.tto.reconstruction_error, prediction.tto.weights
        for i, (name, error) in enumerate(zip(names, errors)):
            print(f"{name}: scene reconstruction MSE {error:.3e}" + ("" if verdict is None else _verdict_line(verdict, i)))
        if args.strict and not verdict.in_distribution.all():
            flagged = "; ".join(f"{name} ({verdict.reason(i)})" for i, name in enumerate(names) if verdict.reason(i))
            raise OutOfDistributionError(f"{args.out}: not written (--strict); out of distribution: {flagged}")
    modes = None if args.modes == "best" else prediction.solutions
    checked, labels = (trajectories, names) if modes is None else _flat_modes(modes, names)
    for warning in MotionLimits.of(info).enforce(checked, info.joint_names, labels, args.force):
        print(f"warning (--force): {warning}", file=sys.stderr)
    if args.duration is not None:
        times = times * args.duration
    time_unit = "normalised" if args.duration is None else "s"
    written = write_predictions(args.out, trajectories, times, names, info.joint_names, info.units, errors, weights, time_unit, verdict, modes)
    counts = "" if modes is None else " (" + ", ".join(f"{len(m.costs)} mode(s)" for m in modes) + ")"
    print(f"{method.name}: wrote " + ", ".join(str(p) for p in written) + counts)
    return 0


def _flat_modes(modes: list, names: list[str]) -> tuple[np.ndarray, list[str]]:
    """Every mode's trajectory ``(sum K_i, T, n)`` and a label for each (``scene (mode k)``)."""
    trajectories = np.concatenate([m.trajectories for m in modes])
    labels = [f"{name} (mode {k})" for name, m in zip(names, modes) for k in range(len(m.costs))]
    return trajectories, labels


def _verdict_line(verdict, index: int) -> str:
    """``, novelty 0.002 (bound ..., novelty limit ...): in distribution`` or ``...: OUT OF DISTRIBUTION, <why>``."""
    novelty = "" if verdict.novelty is None else f", novelty {verdict.novelty[index]:.3g}"
    reason = verdict.reason(index)
    return f"{novelty} ({verdict.limits()}): " + (f"OUT OF DISTRIBUTION, {reason}" if reason else "in distribution")


def _check_calibrated(method, run_dir: Path) -> None:
    if not method.judges_scenes:
        raise NfmpError(f"--strict is for nfmp runs; {run_dir} holds a {method.name} model, which has no scene reconstruction to judge a scene by")
    if not method.is_calibrated:
        raise NfmpError(f"--strict needs an out-of-distribution calibration and {run_dir} has none; add it with: nfmp calibrate {run_dir} --data TRAIN_DIR")


def _calibrate(args: argparse.Namespace) -> int:
    from nfmp.calibration import calibrate_run
    from nfmp.data import load_dataset

    calibration = calibrate_run(args.run, load_dataset(args.data), args.margin, args.novelty_limit)
    bound, support = calibration.error, calibration.support
    errors = np.array(bound.leave_one_out)
    print(
        f"{args.run}: leave-one-out scene reconstruction error median {np.median(errors):.3e}, max {errors.max():.3e}; "
        f"out-of-distribution bound {bound.bound:.3e} (margin {bound.margin:g})"
        + ("" if support is None else f"; novelty limit {support.limit:.3g}")
    )
    return 0


def _task_parameters(given: list[str], names: list[str], count: int) -> np.ndarray | None:
    """``--task-parameters x=0.6,y=0.2`` (one per scene) as ``(count, m)`` in the training order, or ``None``."""
    if not given:
        return None
    if len(given) != count:
        raise NfmpError(f"got {len(given)} --task-parameters for {count} --scene; give one per scene, in the same order")
    rows = []
    for text in given:
        pairs = dict(item.split("=", 1) for item in text.split(",") if "=" in item)
        if sorted(pairs) != sorted(names):
            raise NfmpError(f"--task-parameters {text!r}: expected exactly {', '.join(names)} (as name=value,...)")
        try:
            rows.append([float(pairs[name]) for name in names])
        except ValueError:
            raise NfmpError(f"--task-parameters {text!r}: the values must be numbers") from None
    return np.array(rows)


def _evaluate(args: argparse.Namespace) -> int:
    from nfmp.data import load_dataset
    from nfmp.eval.evaluate import evaluate

    method = _load_for_inference(args)
    dataset = load_dataset(args.data)
    if dataset.task != method.dataset.task:
        print(f"warning: {args.run} was trained on task {method.dataset.task!r}, {args.data} is {dataset.task!r}", file=sys.stderr)
    evaluation = evaluate(method, dataset, show_progress=True)
    print(evaluation.table())
    report = evaluation.to_dict()
    if args.execute:
        from nfmp.sim.execute import execute_trajectories

        execution = execute_trajectories(dataset.task, dataset, evaluation.trajectories, progress=True)
        print(execution.format_table())
        report["execution"] = execution.to_dict()
        report["success_rate"] = execution.success_rate
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _replan(args: argparse.Namespace) -> int:
    from nfmp.eval.metrics import joint_error
    from nfmp.ood import Verdict
    from nfmp.predict import load_run
    from nfmp.predictions import check_output_path, write_predictions
    from nfmp.replan import Replanner
    from nfmp.safety import MotionLimits

    config = ReplanConfig(steps=args.steps, pixels_per_scene=args.pixels, lr=args.lr, recheck=args.recheck, error_pixels=args.error_pixels)
    if args.out is not None:
        check_output_path(args.out)
    run = load_run(args.run)
    info = run.dataset
    names, scenes, experts = _frames(args.frames, info)
    planner = Replanner(run, config)
    frames = [planner.plan(scene) for scene in scenes]
    trajectories = np.stack([f.trajectory for f in frames])
    errors = None if experts is None else np.degrees(joint_error(trajectories, experts))
    for i, (name, frame) in enumerate(zip(names, frames)):
        error = "" if errors is None else f", joint error {errors[i]:.2f} deg"
        print(f"{name}: {frame.start} {1000 * frame.seconds:.1f} ms{error}")
    warm = [1000 * f.seconds for f in frames if f.start != "cold"]
    restarts = sum(f.start == "demo" for f in frames)
    summary = f"{len(frames)} frames, {len(frames) - len(warm)} cold, {restarts} restarted from a training demo"
    if warm:
        summary += f"; after the first: latency median {np.median(warm):.1f} ms, p95 {np.percentile(warm, 95):.1f} ms"
    print(summary + ("" if errors is None else f"; joint error mean {errors.mean():.2f} deg"))
    if args.out is not None:
        for warning in MotionLimits.of(info).enforce(trajectories, info.joint_names, names, args.force):
            print(f"warning (--force): {warning}", file=sys.stderr)
        tto = [f.prediction.tto for f in frames]
        verdicts = [f.prediction.verdict for f in frames]
        verdict = None
        if verdicts[0] is not None:
            novelty = None if verdicts[0].novelty is None else np.concatenate([v.novelty for v in verdicts])
            verdict = Verdict(np.concatenate([v.error for v in verdicts]), verdicts[0].error_bound, novelty, verdicts[0].novelty_limit)
        written = write_predictions(
            args.out, trajectories, frames[0].prediction.times, names, info.joint_names, info.units,
            np.concatenate([t.reconstruction_error for t in tto]), np.concatenate([t.weights for t in tto]), verdict=verdict,
        )
        print("wrote " + ", ".join(str(p) for p in written))
    return 0


def _frames(folder: Path, info: DatasetSummary) -> tuple[list[str], list, np.ndarray | None]:
    """The frames of ``folder`` for a run trained on ``info``: names, scenes and the expert trajectories ``(F, T, n)``
    at the run's time steps (``None`` for a folder of images)."""
    from nfmp.data import load_dataset, read_scene_file

    if not folder.is_dir():
        raise NfmpError(f"{folder}: no such folder of frames")
    if (folder / "manifest.json").exists():
        dataset = load_dataset(folder)
        if dataset.joint_names != list(info.joint_names):
            raise NfmpError(f"{folder}: its joints {dataset.joint_names} are not the run's {info.joint_names}")
        return [d.name for d in dataset.demos], dataset.scene_list(), dataset.trajectories(info.trajectory_steps)
    if info.scene_modality != "rgb":
        raise NfmpError(f"{folder}: a run on {info.scene_modality} scenes replays a dataset folder, not images")
    images = sorted(folder.glob("*.png"))
    if not images:
        raise NfmpError(f"{folder}: neither a dataset folder (manifest.json) nor a folder of .png frames")
    return [p.name for p in images], [read_scene_file(p, "rgb") for p in images], None


def _reconstruct(args: argparse.Namespace) -> int:
    from nfmp.data import load_dataset
    from nfmp.eval.figures import image_grid, save_png
    from nfmp.predict import load_run, render_scenes

    run = load_run(args.run)
    modality = run.modality
    codes = run.model.embeddings.detach()
    names = run.dataset.demo_names
    first, last = args.between or (0, len(names) - 1)
    for index in (first, last):
        if not 0 <= index < len(names):
            raise NfmpError(f"--between index {index} is outside 0..{len(names) - 1}")
    if args.frames < 2:
        raise NfmpError("--frames must be at least 2")
    truth = None
    if args.data:
        dataset = load_dataset(args.data)
        if [d.name for d in dataset.demos] != names:
            raise NfmpError(f"{args.data}: its demos are not the ones this run was trained on")
        truth = dataset.scene_list()
    renders = render_scenes(run, codes)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, render in zip(names, renders):
        modality.save_export(render, args.out / name)
    mix = torch.linspace(0.0, 1.0, args.frames).unsqueeze(1)
    strip = render_scenes(run, (1 - mix) * codes[first] + mix * codes[last])
    for k, render in enumerate(strip):
        modality.save_export(render, args.out / f"interpolation_{k}")
    written = f"{len(names)} scenes and {len(strip)} interpolation_<k> scenes"
    rows = [renders] if truth is None else [truth, renders]
    previews = [[modality.preview(o) for o in row] for row in [*rows, strip]]
    if all(p is not None for row in previews for p in row):
        save_png(image_grid(previews[:-1]), args.out / "training.png", scale=2)
        save_png(image_grid(previews[-1:]), args.out / "interpolation.png", scale=2)
        written += ", training.png and interpolation.png"
    print(f"wrote {written} ({names[first]} -> {names[last]}) to {args.out}")
    return 0


def _fuse(args: argparse.Namespace) -> int:
    import time

    from nfmp.codecs import SurfaceCodec
    from nfmp.codecs.depth import read_cameras
    from nfmp.codecs.fusion import fuse_scene
    from nfmp.codecs.surface import MESH_FILE

    started = time.perf_counter()
    views, bounds = read_cameras(args.cameras or args.depth_dir / "cameras.json", args.depth_dir)
    if args.bounds is not None:
        bounds = np.array(args.bounds, dtype=np.float64).reshape(2, 3)
        if not (bounds[1] > bounds[0]).all():
            raise NfmpError(f"--bounds: every low must be below its high, got {bounds.tolist()}")
    config = FusionConfig(voxel=args.voxel, truncation=args.truncation, near_samples=args.samples[0], uniform_samples=args.samples[1], seed=args.seed)
    scene = fuse_scene(views, bounds, config)
    args.out.mkdir(parents=True, exist_ok=True)
    codec = SurfaceCodec()
    codec.write(scene, args.out / codec.file_name)  # and the mesh beside it
    print(
        f"fused {len(views)} depth images: {len(scene.mesh.vertices)} vertices, {len(scene.points)} signed-distance samples "
        f"in {time.perf_counter() - started:.1f} s; wrote {args.out / MESH_FILE} and {args.out / codec.file_name}"
    )
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    import dataclasses

    from nfmp.eval.benchmark import BENCHMARK_PRESETS, run_benchmark

    given = {"tasks": args.tasks, "methods": args.methods, "seeds": args.seeds, "method_preset": args.preset}
    changes = {k: tuple(name.strip() for name in v.split(",")) if k in ("tasks", "methods") else v for k, v in given.items() if v is not None}
    if args.set:
        changes["nfmp_overrides"] = tuple(args.set)
    config = dataclasses.replace(BENCHMARK_PRESETS["quick" if args.quick else "default"], **changes)
    report = run_benchmark(args.out, config, device=args.device, progress=not args.quiet, backend=_backend(args))
    print((args.out / "table.md").read_text())
    print(f"{report['wall_seconds']:.0f} s; wrote {args.out / 'results.json'}, {args.out / 'table.md'} and {args.out / 'figures'}")
    return 0


def _add_backend_options(parser: argparse.ArgumentParser) -> None:
    """``--backend``, ``--jobs``, ``--address``, ``--threads`` (:class:`nfmp.eval.backends.Backend`)."""
    parser.add_argument("--backend", choices=("local", "ray"), default="local", help="local: worker processes on this machine (default); ray: Ray tasks (pip install 'nfmp[cluster]'), on a local Ray instance or the cluster --address names")
    parser.add_argument("--jobs", type=int, help="runs at once (default: 1 locally; every CPU for a local Ray instance; as many as a Ray cluster schedules); 2 on 2 cores: each gets one torch thread")
    parser.add_argument("--address", metavar="ADDR", help="an existing Ray cluster (ray://HEAD:10001, HEAD:6379 or auto); default: start a local Ray instance (--backend ray)")
    parser.add_argument("--threads", type=int, help="torch threads per run (default: cores / jobs locally, 1 on Ray); the same on both backends gives the same numbers")


def _backend(args: argparse.Namespace):
    from nfmp.eval.backends import Backend

    return Backend(args.backend, args.jobs, args.address, args.threads)


def _sweep(args: argparse.Namespace) -> int:
    from nfmp.eval.sweep import SweepConfig, run_sweep

    sweep = SweepConfig(args.data, args.test, tuple(args.grid), args.seeds, args.preset, tuple(args.set), args.execute)
    report = run_sweep(args.out, sweep, device=args.device, progress=not args.quiet, backend=_backend(args))
    print((args.out / "table.md").read_text())
    print(f"{report['wall_seconds']:.0f} s; best {report['best']}; wrote {args.out / 'results.json'}, {args.out / 'table.md'}, {args.out / 'best_config.json'} and {args.out / 'sweep.png'}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from nfmp.config import preset, with_overrides
    from nfmp.eval.demo import run_demo

    steps = [] if args.steps is None else [f"train.steps={args.steps}"]
    run_demo(args.out, with_overrides(preset("demo"), steps), execute=not args.no_execute)
    return 0


if __name__ == "__main__":
    sys.exit(main())
