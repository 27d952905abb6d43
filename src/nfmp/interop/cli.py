"""The ``nfmp import`` and ``nfmp export`` commands; :func:`register` adds them to the ``nfmp`` parser.

A format's module (and its library) is imported only when its command runs; a missing library is an
:class:`nfmp.interop.common.MissingExtraError` naming the extra to install.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nfmp.errors import NfmpError
from nfmp.interop.common import UNITS


def register(subparsers) -> None:
    """Add ``import`` (``lerobot``, ``robomimic``, ``rosbag``) and ``export`` (``lerobot``) to an ``argparse``
    subparsers object; each parser's ``func`` takes the parsed arguments and returns an exit code."""
    importing = subparsers.add_parser(
        "import",
        help="make an nfmp dataset from LeRobot, robomimic or ROS bag recordings",
        description="Read demonstrations where robot teams keep them and write an nfmp dataset folder (whole or not at all).",
    )
    formats = importing.add_subparsers(title="formats", metavar="FORMAT")
    importing.set_defaults(func=lambda args: _help(importing))

    lerobot = formats.add_parser(
        "lerobot",
        help="a local LeRobot dataset folder (v3.0 or v2.1)",
        description=(
            "One demo per episode: its trajectory the --state feature over the timestamp column, its scene one frame of "
            "--camera (the first by default, before the robot moves). Needs the lerobot extra (pyarrow, PyAV)."
        ),
    )
    lerobot.add_argument("source", type=Path, metavar="SOURCE", help="the LeRobot dataset folder (with meta/info.json)")
    lerobot.add_argument("--camera", help="the image or video feature of the scene, e.g. observation.images.front (default: the only one)")
    lerobot.add_argument("--state", default="observation.state", help="the feature whose rows are the joint values (default observation.state)")
    lerobot.add_argument("--scene-frame", default="0", metavar="N|SECONDSs", help="the scene's frame in each episode: a frame number, or a time from the episode's start such as 1.5s (default 0)")
    lerobot.add_argument("--task-parameters", action="append", default=[], metavar="FEATURE", help="a numeric feature whose first frame gives each demo's task parameters, named by the feature's names (repeatable; for the baselines)")
    lerobot.add_argument("--task", help="the dataset's task name (default: the first task description, else the folder name)")
    _common_options(lerobot)
    lerobot.set_defaults(func=_import_lerobot)

    robomimic = formats.add_parser(
        "robomimic",
        help="a robomimic HDF5 file",
        description=(
            "One demo per data/demo_<k>: its trajectory obs/<state key> (evenly spaced in time: robomimic keeps no time "
            "stamps), its scene obs/<image key> at --scene-frame. Needs the robomimic extra (h5py)."
        ),
    )
    robomimic.add_argument("source", type=Path, metavar="FILE.hdf5", help="the robomimic file")
    robomimic.add_argument("--image-key", required=True, help="the obs key of the scene camera, e.g. agentview_image")
    robomimic.add_argument("--state-key", required=True, help="the obs key of the joint values, e.g. robot0_joint_pos")
    robomimic.add_argument("--filter", metavar="MASK", help="only the demos mask/MASK lists, e.g. train")
    robomimic.add_argument("--scene-frame", type=int, default=0, metavar="N", help="the step of each demo that is its scene (default 0)")
    robomimic.add_argument("--task", help="the dataset's task name (default: env_args' env_name, else the file name)")
    _common_options(robomimic)
    robomimic.set_defaults(func=_import_robomimic)

    rosbag = formats.add_parser(
        "rosbag",
        help="ROS 1 bags, ROS 2 bags and MCAP files",
        description=(
            "One demo per bag, or per segment with --split-on: the joint states (sensor_msgs/JointState) ordered by their "
            "header stamps, matched by joint name; the scene the camera image received nearest the segment's first "
            "joint state, or with --depth and --camera-info a surface fused from depth images posed by /tf (or "
            "--camera-pose). Needs the rosbag extra (rosbags), and the surface extra for depth."
        ),
    )
    rosbag.add_argument("bags", type=Path, nargs="+", metavar="BAG", help="a .bag file, a ROS 2 bag folder, or an .mcap / .db3 file (several: their segments in order)")
    rosbag.add_argument("--joints", default="/joint_states", metavar="TOPIC", help="the sensor_msgs/JointState topic (default /joint_states)")
    rosbag.add_argument("--image", metavar="TOPIC", help="the scene camera's sensor_msgs/Image or CompressedImage topic")
    rosbag.add_argument("--split-on", metavar="TOPIC|SECONDSs", help="a topic whose every message starts a demo, or a gap in the joint states such as 2.5s (default: one demo per bag)")
    rosbag.add_argument("--rate", type=float, metavar="HZ", help="resample each trajectory onto an even grid at HZ (default: the joint states as recorded)")
    rosbag.add_argument("--depth", action="append", default=[], metavar="TOPIC", help="a depth image topic (16UC1 mm or 32FC1 m; repeatable, one per camera): the scene becomes a fused surface")
    rosbag.add_argument("--camera-info", action="append", default=[], metavar="TOPIC", help="the sensor_msgs/CameraInfo topic of each --depth, in the same order")
    rosbag.add_argument("--camera-pose", type=Path, action="append", default=[], metavar="FILE", help="a JSON 4x4 camera_to_world of each --depth (the optical frame), instead of /tf")
    rosbag.add_argument("--world-frame", metavar="FRAME", help="the /tf frame the camera poses are in (default: the root of the tf tree)")
    rosbag.add_argument("--bounds", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"), help="the box the depth images are fused in (m, world frame), the same for every demo; needed with --depth")
    rosbag.add_argument("--task", help="the dataset's task name (default: the first bag's name)")
    _common_options(rosbag)
    rosbag.set_defaults(func=_import_rosbag)

    exporting = subparsers.add_parser("export", help="write an nfmp dataset in another format", description="Write an nfmp dataset folder in a format other tools read.")
    targets = exporting.add_subparsers(title="formats", metavar="FORMAT")
    exporting.set_defaults(func=lambda args: _help(exporting))
    to_lerobot = targets.add_parser(
        "lerobot",
        help="as a LeRobot v3.0 dataset",
        description=(
            "Every (scene, trajectory) is an episode: observation.state the joints (float64), action the next row, "
            "observation.task_parameters, timestamp at --fps, and the camera observation.images.scene showing the scene "
            "for every frame; meta/nfmp.json keeps what LeRobot has no place for, so nfmp import lerobot gives the "
            "dataset back. rgb datasets only. Needs the lerobot extra."
        ),
    )
    to_lerobot.add_argument("data", type=Path, metavar="DATASET", help="the nfmp dataset folder")
    to_lerobot.add_argument("--out", type=Path, required=True, metavar="DIR", help="the LeRobot dataset folder to write")
    to_lerobot.add_argument("--fps", type=int, default=10, help="frames per second: one trajectory row per frame (default 10)")
    to_lerobot.add_argument("--codec", choices=("h264", "av1"), default="h264", help="the camera's video codec (default h264)")
    to_lerobot.add_argument("--episodes-per-file", type=int, default=500, help="episodes in one data and one video file (default 500)")
    to_lerobot.add_argument("--robot-type", help="LeRobot's robot_type (default none)")
    to_lerobot.add_argument("--lossless", action="store_true", help="H.264 on RGB at quantiser 0: scenes come back exactly (FFmpeg-based decoders such as LeRobot's play it, most browsers do not); default 4:2:0 at high quality")
    to_lerobot.add_argument("--overwrite", action="store_true", help="replace DIR if it holds something (whole, once the export is complete)")
    to_lerobot.add_argument("--quiet", action="store_true", help="no progress bar")
    to_lerobot.set_defaults(func=_export_lerobot)


def _help(parser: argparse.ArgumentParser) -> int:
    """``nfmp import`` or ``nfmp export`` without a format: its help, exit status 2."""
    parser.print_help()
    return 2


def _common_options(parser: argparse.ArgumentParser) -> None:
    """The options every importer has."""
    parser.add_argument("--out", type=Path, required=True, metavar="DATASET", help="the nfmp dataset folder to write")
    parser.add_argument("--joint-names", metavar="A,B,...", help="names of the joint columns, over the source's (which may be generic)")
    parser.add_argument("--units", choices=UNITS, default="rad", help="what the joint values are in: rad (default), deg (stored as radians) or m")
    parser.add_argument("--episodes", metavar="A:B", help="which episodes to take, by position: 0:20, 5 or 0,3,7 (default all)")
    parser.add_argument("--overwrite", action="store_true", help="replace DATASET if it holds something (whole, once the import is complete)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _import_lerobot(args: argparse.Namespace) -> int:
    from nfmp.interop.lerobot_import import LeRobotImportConfig, import_lerobot

    config = LeRobotImportConfig(
        camera=args.camera, state=args.state, joint_names=args.joint_names, units=args.units, scene_frame=args.scene_frame,
        episodes=args.episodes, task_parameters=tuple(args.task_parameters), task=args.task,
    )
    return _report(import_lerobot(args.source, args.out, config, args.overwrite, not args.quiet))


def _import_robomimic(args: argparse.Namespace) -> int:
    from nfmp.interop.robomimic import RobomimicImportConfig, import_robomimic

    config = RobomimicImportConfig(
        image_key=args.image_key, state_key=args.state_key, filter=args.filter, joint_names=args.joint_names, units=args.units,
        scene_frame=args.scene_frame, episodes=args.episodes, task=args.task,
    )
    return _report(import_robomimic(args.source, args.out, config, args.overwrite, not args.quiet))


def _import_rosbag(args: argparse.Namespace) -> int:
    from nfmp.interop.rosbag import RosbagImportConfig, import_rosbag

    config = RosbagImportConfig(
        joints=args.joints, image=args.image, joint_names=args.joint_names, units=args.units, split_on=args.split_on,
        rate=args.rate, episodes=args.episodes, task=args.task,
    )
    if args.depth or args.camera_info or args.camera_pose:
        from nfmp.interop.rosbag_depth import DepthTopics, import_rosbag_depth

        if args.image is not None:
            raise NfmpError("--image or --depth: a scene is a camera image or a fused surface, not both")
        topics = DepthTopics(tuple(args.depth), tuple(args.camera_info), tuple(args.camera_pose), args.world_frame, None if args.bounds is None else tuple(args.bounds))
        return _report(import_rosbag_depth(args.bags, args.out, config, topics, args.overwrite, not args.quiet))
    return _report(import_rosbag(args.bags, args.out, config, args.overwrite, not args.quiet))


def _export_lerobot(args: argparse.Namespace) -> int:
    from nfmp.interop.lerobot_export import LeRobotExportConfig, export_lerobot

    config = LeRobotExportConfig(fps=args.fps, codec=args.codec, episodes_per_file=args.episodes_per_file, robot_type=args.robot_type, lossless=args.lossless)
    episodes = export_lerobot(args.data, args.out, config, args.overwrite, not args.quiet)
    print(f"wrote {episodes} episodes as a LeRobot v3.0 dataset to {args.out}")
    return 0


def _report(manifest: Path) -> int:
    """Print what an import wrote."""
    import json

    demos = json.loads(manifest.read_text())["demos"]
    print(f"wrote {len(demos)} demonstrations to {manifest.parent} (check it with: nfmp validate {manifest.parent})")
    return 0
