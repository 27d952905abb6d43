"""Watching a trajectory in the PyBullet GUI, in the same world the benchmark uses headless.

``python -m nfmp.sim.viewer TASK --data DIR [--demo NAME] [--trajectories FILE] [--speed S]`` rebuilds a demo's
scene from its task parameters and plays its expert trajectory (or row ``i`` of FILE, in demo order) in real
time, then keeps the window open until it is closed. Needs a display.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nfmp.sim.execute import EXECUTION_TIME, load_trajectories
from nfmp.sim.experts import follow_path, home_joints
from nfmp.sim.tasks import TASKS, get_task
from nfmp.sim.world import TIME_STEP, World


def view_trajectory(task_name: str, parameters: dict[str, float], trajectory: np.ndarray, speed: float = 1.0) -> None:
    """Open the GUI, build the scene for ``parameters`` and play ``trajectory`` ``(T, 6)`` rad kinematically
    (``(T, 3)`` tool positions in m for a position task, turned into joints by IK as a replay does).

    ``speed`` scales playback relative to :data:`~nfmp.sim.execute.EXECUTION_TIME`. Returns when the window closes.
    """
    task = get_task(task_name)
    world = World(task.robot_config(), gui=True)
    client = world.client
    client.configureDebugVisualizer(client.COV_ENABLE_GUI, 0)
    client.resetDebugVisualizerCamera(1.8, 90.0, -30.0, world.camera.target)
    task.build(world, task.validate(parameters))
    home = home_joints(task, world.robot)
    if task.motion_space == "position":
        trajectory = follow_path(world.robot, trajectory, home)[0]
    world.robot.reset(home)
    frames = int(EXECUTION_TIME / TIME_STEP)
    times = np.linspace(0.0, 1.0, len(trajectory))
    for t in np.linspace(0.0, 1.0, frames):
        world.robot.reset([np.interp(t, times, column) for column in np.asarray(trajectory).T])
        time.sleep(TIME_STEP / speed)
    while client.isConnected():
        time.sleep(0.1)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry: see the module docstring."""
    from nfmp.data import load_dataset

    parser = argparse.ArgumentParser(prog="python -m nfmp.sim.viewer", description=__doc__.split("\n\n")[0])
    parser.add_argument("task", choices=tuple(TASKS))
    parser.add_argument("--data", required=True, help="dataset folder")
    parser.add_argument("--demo", help="demo name (default: the first)")
    parser.add_argument("--trajectories", help="(S, T, 6) .npy/.json file ((S, T, 3) positions for pick-place-wall) to show instead of the expert")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed factor")
    args = parser.parse_args(argv)
    dataset = load_dataset(args.data)
    names = [d.name for d in dataset.demos]
    index = names.index(args.demo) if args.demo else 0
    demo = dataset.demos[index]
    trajectory = load_trajectories(args.trajectories)[index] if args.trajectories else demo.trajectories[0].values
    view_trajectory(args.task, demo.task_parameters, trajectory, args.speed)


if __name__ == "__main__":
    main()
