"""The ``nfmp`` command line's parser: every command with its arguments and help, each bound to its handler in
:mod:`nfmp.cli.commands`."""

from __future__ import annotations

import argparse
from pathlib import Path

from nfmp import __version__
from nfmp.cli import commands as handlers
from nfmp.codecs.fusion import FusionConfig
from nfmp.errors import OUT_OF_DISTRIBUTION_EXIT
from nfmp.replan import ReplanConfig
from nfmp.scenes.image_support import DEFAULT_NOVELTY_LIMIT, IMAGE_ERROR_MARGIN
from nfmp.scenes.sdf import SURFACE_ERROR_MARGIN
from nfmp.scenes.surface_support import DEFAULT_SURFACE_NOVELTY_LIMIT


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nfmp",
        description="Neural Field Movement Primitives: learn scenes and motions jointly from a few demonstrations.",
    )
    parser.add_argument("--version", action="version", version=f"nfmp {__version__}")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND")

    validate = commands.add_parser("validate", help="check a dataset folder and summarise it", description="Load and validate a dataset folder; print a summary or the problem.")
    validate.add_argument("data", type=Path, metavar="DATA_DIR", help="dataset folder with a manifest.json")
    validate.set_defaults(func=handlers.validate)

    train = commands.add_parser("train", help="train a model on a dataset", description="Train NFMP (or a baseline) on a dataset folder into a run folder.")
    train.add_argument("data", type=Path, metavar="DATA_DIR", help="training dataset folder")
    train.add_argument("--out", type=Path, required=True, metavar="RUN_DIR", help="run folder to write (weights, config, logs)")
    train.add_argument("--method", default="nfmp", help="nfmp (default) or a baseline: tp-cnmp, tp-cnmp-encoder, c-cnmp, c-cnmp-dcgan, nearest, tp-interp, diffusion-policy (images), diffusion-policy-3d (surface scenes; both: pip install 'nfmp[diffusion]') (see docs/baselines.md)")
    train.add_argument("--preset", help="demo (fast on a CPU), paper (the paper's sizes) or official (the authors' sizes, nfmp only); default demo")
    train.add_argument("--config", type=Path, metavar="FILE", help="a JSON file holding a full nfmp config (as run.json's config, or a sweep's best_config.json); instead of --preset, --set applies on top (nfmp only)")
    train.add_argument("--steps", type=int, help="nfmp: how often each demo is trained on (train.steps; more demos than train.demos_per_step take proportionally more optimiser steps; default: the preset's); tp-cnmp and c-cnmp: their step budget")
    train.add_argument("--seed", type=int, help="random seed (default: the preset's, 0)")
    train.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    train.add_argument("--resume", action="store_true", help="continue an interrupted run in RUN_DIR from its last checkpoint, or extend a run with a larger --steps (its coarse-to-fine schedule keeps its length; nfmp only)")
    train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config option, e.g. train.pixels_per_scene=2048 or model.motion_space=recorded for nfmp, motion_space=recorded for a CNMP baseline (repeatable)")
    train.add_argument("--robot", type=Path, metavar="URDF", help="the robot description whose joints DATA_DIR's columns are (instead of, or over, the manifest's \"robot\"); with it the motions are learned as tool poses (motion_space auto)")
    train.add_argument("--tool-frame", metavar="FRAME", help="the URDF link (or joint) the tool poses refer to, with --robot")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.set_defaults(func=handlers.train)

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
    predict.add_argument("--force", action="store_true", help="write trajectories that leave the training dataset's joint_limits / max_joint_step, or whose tool path inverse kinematics cannot reach within 1 mm and 0.5 deg (with a warning), instead of refusing")
    predict.add_argument("--strict", action="store_true", help=f"write nothing (exit {OUT_OF_DISTRIBUTION_EXIT}) if any scene is out of distribution: its reconstruction error above the run's calibrated bound, or its novelty above the limit: a patch showing what no demonstration showed there, less than any did or more of a demonstrated colour; for surfaces, a surface lying or turned past the training ones (nfmp only)")
    predict.set_defaults(func=handlers.predict)

    evaluate = commands.add_parser("evaluate", help="evaluate a run on a test dataset", description="Predict every test scene with the method of RUN_DIR; joint error (per-step L2 over joints, averaged; against the nearest demonstrated trajectory where a scene has several) and per-joint MAE.")
    evaluate.add_argument("run", type=Path, metavar="RUN_DIR", help="the run folder of any method")
    evaluate.add_argument("--data", type=Path, required=True, metavar="TEST_DIR", help="test dataset folder")
    evaluate.add_argument("--json", type=Path, metavar="FILE", help="write the metrics as JSON")
    evaluate.add_argument("--execute", action="store_true", help="also replay the predictions in simulation (needs the sim extra and a simulated dataset)")
    evaluate.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="change an inference option, e.g. tto.steps=150 (repeatable; nfmp: tto.*)")
    evaluate.add_argument("--device", default="cpu", help="cpu or cuda (default cpu; nfmp only)")
    evaluate.add_argument("--view", type=Path, metavar="FILE", help="also record every test scene for Rerun's viewer into FILE (.rrd, as nfmp view RUN --data TEST_DIR --save FILE; the view extra)")
    evaluate.add_argument("--overwrite", action="store_true", help="replace an existing --view file")
    evaluate.set_defaults(func=handlers.evaluate)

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
    replan.set_defaults(func=handlers.replan)

    calibrate = commands.add_parser(
        "calibrate",
        help="(re)compute an nfmp run's out-of-distribution calibration",
        description=(
            "Fit every training scene by test-time optimisation on the hull of the other training embeddings (leave one out) "
            "and store margin x the largest error in the run as the bound above which predict and evaluate flag a scene as "
            "out of distribution; store what the training scenes show where (for images: each pixel's colour range and how much "
            "of each colour they showed; for surfaces: the range of their shape moments), so that new content beyond the novelty "
            "limit (for images: a share of the image) flags a scene too. Training does this already; use it for "
            "runs from before, or to change the margin or the limit."
        ),
    )
    calibrate.add_argument("run", type=Path, metavar="RUN_DIR", help="an nfmp run folder")
    calibrate.add_argument("--data", type=Path, required=True, metavar="TRAIN_DIR", help="the dataset the run was trained on")
    calibrate.add_argument("--margin", type=float, help=f"bound = margin x the largest leave-one-out error (default: the scene modality's, {IMAGE_ERROR_MARGIN:g} for images, {SURFACE_ERROR_MARGIN:g} for surfaces)")
    calibrate.add_argument("--novelty-limit", type=float, help=f"the largest novelty in distribution (default: the scene modality's, {DEFAULT_NOVELTY_LIMIT:g} of the image for rgb, {DEFAULT_SURFACE_NOVELTY_LIMIT:g} for sdf)")
    calibrate.set_defaults(func=handlers.calibrate)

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
    reconstruct.set_defaults(func=handlers.reconstruct)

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
    fuse.set_defaults(func=handlers.fuse)

    demo = commands.add_parser("demo", help="run the end-to-end peg-in-hole demo", description="Generate peg-in-hole 3x3 (train) and 4x4 (unseen test) in simulation, train NFMP, predict, execute in simulation and print the table.")
    demo.add_argument("--out", type=Path, default=Path("demo_output"), metavar="DIR", help="output folder (default demo_output); reused when run again")
    demo.add_argument("--steps", type=int, help="training steps (default: the demo preset's)")
    demo.add_argument("--no-execute", action="store_true", help="skip replaying the predictions in simulation")
    demo.set_defaults(func=handlers.demo)

    benchmark = commands.add_parser(
        "benchmark",
        help="run the paper's generalisation benchmark (Table II) or the robustness benchmark on the simulated tasks",
        description=(
            "Generate (or reuse) each task's training grid 3, test grids 4 and 5 and 20 random scenes in DIR/data, fit "
            "every method with every seed in DIR/runs (finished runs are reused, so an interrupted benchmark continues), "
            "score joint error and MAE on every set, replay every prediction in simulation, and write DIR/results.json, "
            "DIR/table.md and DIR/figures. The robustness benchmark scores the same unseen scenes clean and as a real "
            "camera sees them (DIR/table.md, DIR/robustness.png). Needs the sim extra."
        ),
    )
    benchmark.add_argument("kind", choices=["generalisation", "robustness"], help="which benchmark (generalisation: Table II; robustness: success on unseen scenes under each camera perturbation of nfmp generate --perturb alone at three levels and all realistic ones together, trained on clean and on perturbed demos, NFMP and C-CNMP by default, in this process)")
    benchmark.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder; reused when run again")
    benchmark.add_argument("--tasks", metavar="LIST", help="comma-separated tasks (default peg-in-hole,wall-avoidance; --quick: peg-in-hole); pick-place-wall runs the multi-valued benchmark (its own table: NFMP, when in --methods, with the implicit and the explicit motion field, and diffusion-policy with 16 samples per scene grouped into modes); tilted-box the surface benchmark (depth cameras, its own table)")
    benchmark.add_argument("--methods", metavar="LIST", help="comma-separated methods (default nfmp,tp-cnmp,tp-cnmp-encoder,c-cnmp,nearest,tp-interp; add diffusion-policy for images and diffusion-policy-3d for tilted-box: the diffusion baselines, pip install 'nfmp[diffusion]'); each task runs those that read its scenes")
    benchmark.add_argument("--seeds", type=int, help="seeds per method (default 3; --quick: 1)")
    benchmark.add_argument("--preset", help="preset of every method: demo (default) or paper")
    benchmark.add_argument("--quick", action="store_true", help="small (peg-in-hole, 1 seed, NFMP demo budget, CNMP 1000 steps; generalisation: test grid 4 and 5 random scenes, about 5 minutes; robustness: 5 unseen scenes at the realistic levels, clean training)")
    benchmark.add_argument("--perturbations", metavar="LIST", help="robustness: the perturbations scored alone (default light,camera,noise,jpeg,clutter; tilted-box: depth-noise,depth-edge)")
    benchmark.add_argument("--factors", metavar="LIST", help="robustness: the levels of each, as multiples of its realistic level (default 0.5,1,2; --quick: 1)")
    benchmark.add_argument("--trainings", metavar="LIST", help="robustness: the training demos, clean and/or realistic (default clean,realistic; --quick: clean)")
    benchmark.add_argument("--test-scenes", type=int, metavar="N", help="robustness: unseen scenes per test set (default 20; --quick: 5)")
    benchmark.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    benchmark.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="an nfmp config option for every NFMP run, e.g. train.precision=bf16 (repeatable; a benchmark folder keeps the options it was made with)")
    benchmark.add_argument("--cnmp-set", action="append", default=[], metavar="KEY=VALUE", help="a config option for every CNMP baseline run, e.g. motion_space=recorded to learn joint angles instead of tool poses (repeatable)")
    benchmark.add_argument("--diffusion-set", action="append", default=[], metavar="KEY=VALUE", help="a config option for every diffusion baseline run (generalisation), e.g. steps=20000 (repeatable)")
    add_backend_options(benchmark)
    benchmark.add_argument("--quiet", action="store_true", help="no progress output")
    benchmark.set_defaults(func=handlers.benchmark)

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
    add_backend_options(sweep)
    sweep.add_argument("--quiet", action="store_true", help="no progress output")
    sweep.set_defaults(func=handlers.sweep)

    view = commands.add_parser(
        "view",
        help="record a run's or a dataset's scenes, reconstructions and motions on the animated robot for Rerun's viewer",
        description=(
            "Record into a Rerun recording (the view extra): per scene, on a timeline over the trajectory's steps, the scene, "
            "the run's reconstruction of it at the test-time embedding, the reconstruction error, novelty and out-of-distribution "
            "verdict, the convex weights over the training demos, the robot of the dataset's URDF animated along the predicted and "
            "the expert's trajectory, the tool-tip paths and every mode with its cost; and the run's loss curves and the "
            "interpolation between two training scenes. TARGET may be a dataset folder alone. --save writes an .rrd file, --serve "
            "serves the recording with Rerun's web viewer (shipped in the rerun-sdk package) and prints the address, --spawn opens "
            "the native viewer."
        ),
    )
    view.add_argument("target", type=Path, metavar="RUN_OR_DATASET", help="a run folder, or a dataset folder to show alone")
    view.add_argument("--data", type=Path, metavar="DATASET", help="the dataset whose scenes to predict and show with the run (e.g. its test set)")
    view.add_argument("--predictions", type=Path, metavar="FILE", help="the .json of nfmp predict (or --modes all) for the scenes of --data, instead of predicting them now")
    view.add_argument("--robot", type=Path, metavar="URDF", help="draw this robot instead of the dataset's or run's (with --tool-frame)")
    view.add_argument("--tool-frame", metavar="FRAME", help="the URDF link the tool path follows, with --robot")
    view.add_argument(
        "--depth-views", type=Path, metavar="DIR",
        help="the depth images and cameras.json of each surface scene in DIR/<demo> (nfmp generate --depth-views DIR), drawn in their camera frusta",
    )
    view.add_argument("--save", type=Path, metavar="FILE", help="write the recording to FILE (.rrd)")
    view.add_argument("--overwrite", action="store_true", help="replace an existing --save file")
    view.add_argument("--serve", action="store_true", help="serve the recording with the web viewer until Ctrl-C and print its address")
    view.add_argument("--port", type=int, default=9090, help="the web viewer's port with --serve (default 9090)")
    view.add_argument("--spawn", action="store_true", help="open the recording in Rerun's native viewer (needs a display)")
    view.set_defaults(func=handlers.view)

    from nfmp.interop import cli as interop_commands
    from nfmp.sim import commands as sim_commands

    sim_commands.register(commands, handlers.predicted_trajectories)
    interop_commands.register(commands)
    return parser


def add_backend_options(parser: argparse.ArgumentParser) -> None:
    """``--backend``, ``--jobs``, ``--address``, ``--threads`` (:class:`nfmp.eval.backends.Backend`)."""
    parser.add_argument("--backend", choices=("local", "ray"), default="local", help="local: worker processes on this machine (default); ray: Ray tasks (pip install 'nfmp[cluster]'), on a local Ray instance or the cluster --address names")
    parser.add_argument("--jobs", type=int, help="runs at once (default: 1 locally; every CPU for a local Ray instance; as many as a Ray cluster schedules); 2 on 2 cores: each gets one torch thread")
    parser.add_argument("--address", metavar="ADDR", help="an existing Ray cluster (ray://HEAD:10001, HEAD:6379 or auto); default: start a local Ray instance (--backend ray)")
    parser.add_argument("--threads", type=int, help="torch threads per run (default: cores / jobs locally, 1 on Ray); the same on both backends gives the same numbers")
