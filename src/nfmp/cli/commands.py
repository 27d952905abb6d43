"""The handlers of the ``nfmp`` commands: each reads its parsed arguments, calls the module that does the work
and prints what came of it; a handler returns the exit code."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from nfmp.assignments import number_assignments
from nfmp.errors import ConfigError, NfmpError, OutOfDistributionError, UnsafeOutputError

if TYPE_CHECKING:
    from nfmp.data import DemonstrationSet
    from nfmp.eval.backends import Backend
    from nfmp.methods import Method


def predicted_trajectories(run_dir: Path, dataset: DemonstrationSet) -> np.ndarray:
    """``nfmp execute --trajectories RUN_DIR``: the run's trajectories ``(S, T, n)`` for every scene of ``dataset``."""
    from nfmp.eval.evaluate import trajectories_of_run

    return trajectories_of_run(run_dir, dataset)


def validate(args: argparse.Namespace) -> int:
    from nfmp.data import load_dataset

    dataset = load_dataset(args.data)
    print(f"{args.data}: valid")
    print(dataset.summary())
    return 0


def train(args: argparse.Namespace) -> int:
    from nfmp.config import preset, read_config_file, with_overrides
    from nfmp.train import train as train_nfmp

    if args.method != "nfmp":
        return _train_baseline(args)
    if args.config is not None and args.preset is not None:
        raise ConfigError("--config holds a full config; give --preset or --config, not both")
    options = [f"train.{k}={v}" for k, v in (("steps", args.steps), ("seed", args.seed)) if v is not None]
    config = with_overrides(preset(args.preset or "demo") if args.config is None else read_config_file(args.config), options + args.set)
    result = train_nfmp(_training_dataset(args), config, args.out, device=args.device, resume=args.resume, show_progress=not args.quiet)
    losses = ", ".join(f"{k} {v:.4g}" for k, v in result.final_losses.items())
    print(f"trained {result.steps} steps in {result.seconds:.1f} s -> {args.out}  ({losses})")
    return 0


def _training_dataset(args: argparse.Namespace) -> DemonstrationSet:
    """``DATA_DIR``, with the robot description of ``--robot`` / ``--tool-frame`` where given (checked against its
    joints)."""
    from nfmp.data import load_dataset
    from nfmp.kinematics import read_robot_description

    if (args.robot is None) != (args.tool_frame is None):
        raise ConfigError("--robot and --tool-frame go together: the URDF and the frame the tool poses refer to")
    dataset = load_dataset(args.data)
    if args.robot is None:
        return dataset
    dataset = dataclasses.replace(dataset, robot=read_robot_description(args.robot, args.tool_frame))
    dataset.robot.check(dataset.joint_names)
    return dataset


def _train_baseline(args: argparse.Namespace) -> int:
    from nfmp.methods import METHODS

    for given, option in ((args.resume, "--resume"), (args.config, "--config")):
        if given:
            raise ConfigError(f"{option} is for nfmp only, not {args.method}")
    method = METHODS.lookup(args.method).from_preset(args.preset or "demo")
    if args.set:
        method = method.with_overrides(args.set)
    if args.steps is not None:
        method = method.with_steps(args.steps)
    info = method.fit(_training_dataset(args), args.out, seed=args.seed or 0, device=args.device, show_progress=not args.quiet)
    print(f"fitted {args.method} ({info['steps']} steps, kept step {info['best_step']}) in {info['seconds']:.1f} s -> {args.out}")
    return 0


def _load_for_inference(args: argparse.Namespace) -> Method:
    """The method of ``args.run`` on ``--device`` with the ``--set`` inference options applied."""
    from nfmp.methods import load_method

    method = load_method(args.run)
    method.to_device(args.device)
    method.configure_inference(args.set)
    return method


def predict(args: argparse.Namespace) -> int:
    from nfmp.codecs import scene_codec
    from nfmp.data import read_scene_file
    from nfmp.predictions import check_output_path, every_mode, write_predictions
    from nfmp.safety import MotionLimits

    check_output_path(args.out, args.modes == "all")
    method = _load_for_inference(args)
    info = method.dataset
    scenes = [read_scene_file(path, info.scene_modality) for path in args.scene]
    scene_codec(info.scene_modality).check_compatible(scenes, info.scene_signature, "scene", labels=[str(path) for path in args.scene])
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
            print(f"{name}: scene reconstruction MSE {error:.3e}" + ("" if verdict is None else verdict.describe(i, float(error))))
        if args.strict and not verdict.in_distribution.all():
            flagged = "; ".join(f"{name} ({verdict.reason(i)})" for i, name in enumerate(names) if verdict.reason(i))
            raise OutOfDistributionError(f"{args.out}: not written (--strict); out of distribution: {flagged}")
    modes = None if args.modes == "best" else prediction.solutions
    checked, labels = (trajectories, names) if modes is None else every_mode(modes, names)
    for warning in MotionLimits.of(info).enforce(checked, info.joint_names, labels, args.force):
        print(f"warning (--force): {warning}", file=sys.stderr)
    if prediction.tool_motion is not None:
        _report_inverse_kinematics(prediction.tool_motion if modes is None else prediction.tool_modes, labels, args.force, args.out)
    if args.duration is not None:
        times = times * args.duration
    time_unit = "normalised" if args.duration is None else "s"
    written = write_predictions(
        args.out, trajectories, times, names, info.joint_names, info.units, errors, weights, time_unit, verdict, modes, prediction.tool_motion
    )
    counts = "" if modes is None else " (" + ", ".join(f"{len(m.costs)} mode(s)" for m in modes) + ")"
    print(f"{method.name}: wrote " + ", ".join(str(p) for p in written) + counts)
    return 0


def _report_inverse_kinematics(motion, labels: list[str], force: bool, out: Path) -> None:
    """Print the inverse kinematics' largest residual of the ``motion`` (:class:`nfmp.kinematics.tool_space.JointMotion`)
    to be written; refuse (or with ``force`` warn of) every trajectory ``labels`` names with a row it could not
    reach within tolerance."""
    print(f"inverse kinematics: largest residual {1000 * motion.position_residuals.max():.3f} mm, {np.degrees(motion.rotation_residuals.max()):.3f} deg")
    missed = motion.unreachable(labels)
    if missed and not force:
        raise UnsafeOutputError(f"{out}: not written; the tool path cannot be followed (--force to write it anyway): " + "; ".join(missed))
    for warning in missed:
        print(f"warning (--force): {warning}", file=sys.stderr)


def _check_calibrated(method: Method, run_dir: Path) -> None:
    if not method.judges_scenes:
        raise NfmpError(f"--strict is for nfmp runs; {run_dir} holds a {method.name} model, which has no scene reconstruction to judge a scene by")
    if not method.is_calibrated:
        raise NfmpError(f"--strict needs an out-of-distribution calibration and {run_dir} has none; add it with: nfmp calibrate {run_dir} --data TRAIN_DIR")


def _task_parameters(given: list[str], names: list[str], count: int) -> np.ndarray | None:
    """``--task-parameters x=0.6,y=0.2`` (one per scene) as ``(count, m)`` in the training order, or ``None``."""
    if not given:
        return None
    if len(given) != count:
        raise NfmpError(f"got {len(given)} --task-parameters for {count} --scene; give one per scene, in the same order")
    rows = []
    for text in given:
        pairs = number_assignments(text, "--task-parameters")
        if sorted(pairs) != sorted(names):
            raise NfmpError(f"--task-parameters {text!r}: expected exactly {', '.join(names)} (as name=value,...)")
        rows.append([pairs[name] for name in names])
    return np.array(rows)


def calibrate(args: argparse.Namespace) -> int:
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


def evaluate(args: argparse.Namespace) -> int:
    from nfmp.data import load_dataset
    from nfmp.eval.evaluate import evaluate as evaluate_method

    if args.view:
        from nfmp.view import require_rerun
        from nfmp.view.recording import check_output

        check_output(args.view, args.overwrite)
        require_rerun()
    method = _load_for_inference(args)
    dataset = load_dataset(args.data)
    if dataset.task != method.dataset.task:
        print(f"warning: {args.run} was trained on task {method.dataset.task!r}, {args.data} is {dataset.task!r}", file=sys.stderr)
    evaluation = evaluate_method(method, dataset, show_progress=True)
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
    if args.view:
        from nfmp.view.content import run_content, with_depth
        from nfmp.view.recording import write_recording

        write_recording(with_depth(run_content(method, args.run, dataset, prediction=evaluation.prediction), dataset, args.data), args.view)
        print(f"wrote {args.view} ({args.view.stat().st_size / 1e6:.2f} MB)")
    return 0


def view(args: argparse.Namespace) -> int:
    import tempfile
    import time

    from nfmp.data import load_dataset
    from nfmp.kinematics import read_robot_description
    from nfmp.methods import load_method
    from nfmp.view import require_rerun
    from nfmp.view.content import dataset_content, is_dataset_folder, run_content, with_depth
    from nfmp.view.recording import check_display, check_output, check_port, serve_recording, spawn_viewer, write_recording

    if not (args.save or args.serve or args.spawn):
        raise ConfigError("say where the recording goes: --save FILE.rrd, --serve or --spawn")
    if args.save:
        check_output(args.save, args.overwrite)
    if args.serve:
        check_port(args.port)
    if args.spawn:
        check_display()
    if (args.robot is None) != (args.tool_frame is None):
        raise ConfigError("--robot and --tool-frame go together: the URDF to draw and the link its tool path follows")
    require_rerun()
    robot = read_robot_description(args.robot, args.tool_frame) if args.robot else None
    if not args.target.exists():
        raise ConfigError(f"{args.target}: does not exist; nfmp view shows a run folder or a dataset folder")
    started = time.perf_counter()
    if is_dataset_folder(args.target):
        if args.data or args.predictions:
            raise ConfigError(f"{args.target} is a dataset folder, shown alone; --data and --predictions go with a run folder")
        dataset = load_dataset(args.target)
        content = with_depth(dataset_content(dataset, str(args.target), robot), dataset, args.target, args.depth_views)
    else:
        if args.depth_views and not args.data:
            raise ConfigError("--depth-views goes with --data (or a dataset folder): the depth images are of its scenes")
        method = load_method(args.target)
        dataset = load_dataset(args.data) if args.data else None
        content = run_content(method, args.target, dataset, args.predictions, robot, show_progress=True)
        if dataset is not None:
            content = with_depth(content, dataset, args.data, args.depth_views)
    gathered = time.perf_counter()
    out = args.save or Path(tempfile.mkdtemp(prefix="nfmp-view-")) / "recording.rrd"
    write_recording(content, out)
    print(
        f"recorded {len(content.scenes)} scene(s) of {args.target} ({gathered - started:.1f} s to load and predict, "
        f"{time.perf_counter() - gathered:.1f} s to record): {out} ({out.stat().st_size / 1e6:.2f} MB)"
    )
    if args.spawn:
        spawn_viewer(out)
    if args.serve:
        serve_recording(out, args.port)
    return 0


def replan(args: argparse.Namespace) -> int:
    from nfmp.kinematics.tool_space import JointMotion
    from nfmp.metrics import joint_error
    from nfmp.ood import Verdict
    from nfmp.predict import load_run
    from nfmp.predictions import check_output_path, write_predictions
    from nfmp.replan import ReplanConfig, Replanner, read_frames
    from nfmp.safety import MotionLimits

    config = ReplanConfig(steps=args.steps, pixels_per_scene=args.pixels, lr=args.lr, recheck=args.recheck, error_pixels=args.error_pixels)
    if args.out is not None:
        check_output_path(args.out)
    run = load_run(args.run)
    info = run.dataset
    names, scenes, experts = read_frames(args.frames, info)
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
        tool_motion = None if frames[0].tool_motion is None else JointMotion.concatenate([f.tool_motion for f in frames])
        if tool_motion is not None:
            _report_inverse_kinematics(tool_motion, names, args.force, args.out)
        tto = [f.prediction.tto for f in frames]
        verdict = None if frames[0].prediction.verdict is None else Verdict.concatenate([f.prediction.verdict for f in frames])
        written = write_predictions(
            args.out, trajectories, frames[0].prediction.times, names, info.joint_names, info.units,
            np.concatenate([t.reconstruction_error for t in tto]), np.concatenate([t.weights for t in tto]), verdict=verdict,
            tool_motion=tool_motion,
        )
        print("wrote " + ", ".join(str(p) for p in written))
    return 0


def reconstruct(args: argparse.Namespace) -> int:
    from nfmp.data import load_dataset
    from nfmp.eval.reconstruct import reconstruct as reconstruct_run
    from nfmp.predict import load_run

    training_set = load_dataset(args.data) if args.data else None
    done = reconstruct_run(load_run(args.run), args.out, training_set, args.between, args.frames, progress=True)
    pictures = "" if not done.pictures else ", " + " and ".join(p.name for p in done.pictures)
    first, last = done.between
    print(f"wrote {len(done.scenes)} scenes and {len(done.interpolation)} interpolation_<k> scenes{pictures} ({first} -> {last}) to {args.out}")
    return 0


def fuse(args: argparse.Namespace) -> int:
    import time

    from nfmp.codecs import SurfaceCodec
    from nfmp.codecs.fusion import FusionConfig, fuse_folder
    from nfmp.codecs.surface import MESH_FILE

    started = time.perf_counter()
    config = FusionConfig(voxel=args.voxel, truncation=args.truncation, near_samples=args.samples[0], uniform_samples=args.samples[1], seed=args.seed)
    scene, views = fuse_folder(args.depth_dir, args.cameras, args.bounds, config)
    args.out.mkdir(parents=True, exist_ok=True)
    codec = SurfaceCodec()
    codec.write(scene, args.out / codec.file_name)  # and the mesh beside it
    print(
        f"fused {views} depth images: {len(scene.mesh.vertices)} vertices, {len(scene.points)} signed-distance samples "
        f"in {time.perf_counter() - started:.1f} s; wrote {args.out / MESH_FILE} and {args.out / codec.file_name}"
    )
    return 0


def benchmark(args: argparse.Namespace) -> int:
    from nfmp.eval.benchmark import BENCHMARK_PRESETS, run_benchmark

    given = {"tasks": args.tasks, "methods": args.methods, "seeds": args.seeds, "method_preset": args.preset}
    changes = {k: tuple(name.strip() for name in v.split(",")) if k in ("tasks", "methods") else v for k, v in given.items() if v is not None}
    if args.kind == "robustness":
        return _robustness(args, changes)
    robust_only = [option for option, value in (("--perturbations", args.perturbations), ("--factors", args.factors), ("--trainings", args.trainings), ("--test-scenes", args.test_scenes)) if value is not None]
    if robust_only:
        raise NfmpError(f"{', '.join(robust_only)}: options of the robustness benchmark, not of generalisation")
    if args.set:
        changes["nfmp_overrides"] = tuple(args.set)
    if args.cnmp_set:
        changes["cnmp_overrides"] = tuple(args.cnmp_set)
    if args.diffusion_set:
        changes["diffusion_overrides"] = tuple(args.diffusion_set)
    config = dataclasses.replace(BENCHMARK_PRESETS["quick" if args.quick else "default"], **changes)
    report = run_benchmark(args.out, config, device=args.device, progress=not args.quiet, backend=_backend(args))
    print((args.out / "table.md").read_text())
    print(f"{report['wall_seconds']:.0f} s; wrote {args.out / 'results.json'}, {args.out / 'table.md'} and {args.out / 'figures'}")
    return 0


def _robustness(args: argparse.Namespace, changes: dict) -> int:
    """``nfmp benchmark robustness``: :func:`nfmp.eval.robustness.run_robustness` in this process."""
    from nfmp.eval.robustness import ROBUSTNESS_PRESETS, run_robustness

    if args.cnmp_set or args.diffusion_set or args.backend != "local" or args.jobs not in (None, 1) or args.address:
        raise NfmpError("--cnmp-set, --diffusion-set, --backend, --jobs and --address are options of the generalisation benchmark; the robustness benchmark runs in this process")
    if args.set:
        changes["nfmp_overrides"] = tuple(args.set)
    if args.perturbations is not None:
        changes["perturbations"] = tuple(name.strip() for name in args.perturbations.split(","))
    if args.trainings is not None:
        changes["trainings"] = tuple(name.strip() for name in args.trainings.split(","))
    if args.factors is not None:
        try:
            changes["factors"] = tuple(float(text) for text in args.factors.split(","))
        except ValueError:
            raise NfmpError(f"--factors: expected comma-separated numbers, got {args.factors!r}") from None
    if args.test_scenes is not None:
        changes["test_scenes"] = args.test_scenes
    if args.threads is not None:
        import torch

        torch.set_num_threads(args.threads)
    config = dataclasses.replace(ROBUSTNESS_PRESETS["quick" if args.quick else "default"], **changes)
    report = run_robustness(args.out, config, device=args.device, progress=not args.quiet)
    print((args.out / "table.md").read_text())
    print(f"{report['wall_seconds']:.0f} s; wrote {args.out / 'results.json'}, {args.out / 'table.md'} and {args.out / 'robustness.png'}")
    return 0


def _backend(args: argparse.Namespace) -> Backend:
    from nfmp.eval.backends import Backend

    return Backend(args.backend, args.jobs, args.address, args.threads)


def sweep(args: argparse.Namespace) -> int:
    from nfmp.eval.sweep import SweepConfig, run_sweep

    config = SweepConfig(args.data, args.test, tuple(args.grid), args.seeds, args.preset, tuple(args.set), args.execute)
    report = run_sweep(args.out, config, device=args.device, progress=not args.quiet, backend=_backend(args))
    print((args.out / "table.md").read_text())
    print(f"{report['wall_seconds']:.0f} s; best {report['best']}; wrote {args.out / 'results.json'}, {args.out / 'table.md'}, {args.out / 'best_config.json'} and {args.out / 'sweep.png'}")
    return 0


def demo(args: argparse.Namespace) -> int:
    from nfmp.config import preset, with_overrides
    from nfmp.eval.demo import run_demo

    steps = [] if args.steps is None else [f"train.steps={args.steps}"]
    run_demo(args.out, with_overrides(preset("demo"), steps), execute=not args.no_execute)
    return 0
