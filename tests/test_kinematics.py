"""Motions in tool space: the pose representation, Pinocchio's forward and inverse kinematics of a known arm, the
robot description in datasets and runs, methods fitted in tool space, and ``nfmp predict``'s refusal of a tool
path IK cannot follow."""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nfmp.cli import main
from nfmp.data import load_dataset, write_dataset
from nfmp.data.synthetic import JOINT_NAMES, LINK_LENGTHS, grid_dataset, planar_arm, render_scene
from nfmp.errors import CheckpointError, DatasetError
from nfmp.kinematics import TOOL_POSE_NAMES, RobotDescription, feature_poses, pose_features
from nfmp.kinematics.chain import Kinematics
from nfmp.kinematics.tool_space import POSITION_TOLERANCE, ToolSpace
from nfmp.methods import load_method
from nfmp.methods.cnmp import TPCNMP
from nfmp.runs import read_run
from nfmp.train import train

pytest.importorskip("pinocchio")


def planar_forward(q: np.ndarray) -> tuple[np.ndarray, float]:
    """The planar arm's tool position ``(2,)`` and heading (rad) for joints ``q (3,)``, by hand (joint 2 is
    mounted a quarter turn round)."""
    heading, position = 0.0, np.zeros(2)
    for index, (angle, length) in enumerate(zip(q, LINK_LENGTHS)):
        heading += angle + (np.pi / 2 if index == 1 else 0.0)
        position = position + length * np.array([np.cos(heading), np.sin(heading)])
    return position, heading


def test_pose_features_round_trip_and_orthonormalise():
    rotations = Rotation.random(50, random_state=0).as_matrix()
    positions = np.random.default_rng(0).normal(size=(50, 3))
    features = pose_features(rotations, positions)
    assert features.shape == (50, len(TOOL_POSE_NAMES))
    back_rotations, back_positions = feature_poses(features)
    np.testing.assert_allclose(back_rotations, rotations, atol=1e-12)
    np.testing.assert_array_equal(back_positions, positions)
    # a blend of two poses' features maps to a proper rotation between them
    blended, _ = feature_poses(0.5 * features[0] + 0.5 * features[1])
    np.testing.assert_allclose(blended @ blended.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(blended), 1.0)
    with pytest.raises(ValueError, match="degenerate"):
        feature_poses(np.zeros(9))


def test_forward_kinematics_matches_the_planar_arm_by_hand():
    kinematics = Kinematics(planar_arm(), JOINT_NAMES)
    joints = np.random.default_rng(1).uniform(-2, 2, size=(20, 3))
    rotations, positions = kinematics.forward(joints)
    for q, rotation, position in zip(joints, rotations, positions):
        expected, heading = planar_forward(q)
        np.testing.assert_allclose(position, [*expected, 0.0], atol=1e-12)
        np.testing.assert_allclose(rotation[:2, 0], [np.cos(heading), np.sin(heading)], atol=1e-12)


def test_column_order_of_the_dataset_need_not_be_the_urdf_order():
    forward = Kinematics(planar_arm(), JOINT_NAMES)
    shuffled = Kinematics(planar_arm(), ["joint_3", "joint_1", "joint_2"])
    q = np.array([[0.3, -0.4, 0.9]])
    np.testing.assert_allclose(shuffled.forward(q[:, [2, 0, 1]])[1], forward.forward(q)[1], atol=1e-15)


def test_inverse_kinematics_follows_demonstrated_paths_to_the_micrometre():
    dataset = grid_dataset(4, robot=True)
    space = ToolSpace.of_dataset(dataset)
    paths = space.learned_dataset(dataset).trajectories(100)
    started = time.perf_counter()
    motion = space.joint_motion(paths)
    per_path = (time.perf_counter() - started) / len(paths)
    assert motion.position_residuals.max() < 1e-6 and motion.rotation_residuals.max() < 1e-6
    np.testing.assert_allclose(motion.joints, dataset.trajectories(100), atol=1e-5)
    assert per_path < 0.5  # BENCHMARKS.md "Tool space" measures it: milliseconds per 100-row path
    assert motion.unreachable([d.name for d in dataset.demos]) == []


def test_inverse_kinematics_keeps_joint_limits_and_names_the_unreachable_row():
    dataset = dataclasses.replace(
        grid_dataset(3, robot=True), joint_limits={"joint_1": (-0.5, 0.8), "joint_2": (-1.5, 1.5), "joint_3": (-1.5, 1.5)}
    )
    space = ToolSpace.of_dataset(dataset)
    path = space.learned_dataset(dataset).trajectories(50)[:1].copy()
    path[0, 30:, :2] = [0.0, 0.95]  # beyond the arm's reach (0.9 m) from row 30 on
    motion = space.joint_motion(path)
    assert (motion.joints[..., 0] >= -0.5).all() and (motion.joints[..., 0] <= 0.8).all()
    assert motion.position_residuals[0, :30].max() < 1e-6
    assert motion.position_residuals[0, 30:].min() > POSITION_TOLERANCE
    (line,) = motion.unreachable(["far"])
    assert line.startswith("far: inverse kinematics misses 20 of 50 rows, worst row")


def test_max_joint_step_bounds_every_row():
    dataset = dataclasses.replace(grid_dataset(3, robot=True), max_joint_step=0.02)
    space = ToolSpace.of_dataset(dataset)
    path = space.learned_dataset(dataset).trajectories(100)[:1].copy()
    path[0, 50:] = path[0, -1]  # a jump half way: the joints may not follow it in one row
    motion = space.joint_motion(path)
    assert np.abs(np.diff(motion.joints[0], axis=0)).max() <= 0.02 + 1e-12
    assert motion.position_residuals[0, 50] > POSITION_TOLERANCE


@pytest.mark.parametrize(
    ("urdf", "frame", "message"),
    [
        ("<robot name='x'><link name='a'>", "a", "not valid XML"),
        ("<model/>", "a", "root element is <model>"),
        (planar_arm().urdf, "gripper", "has no frame 'gripper'"),
        (planar_arm().urdf.replace('name="joint_2"', 'name="elbow"'), "tool", r"has no joint\(s\) \['joint_2'\]"),
    ],
)
def test_bad_robot_descriptions_are_refused_naming_the_file(tmp_path, urdf, frame, message):
    dataset = grid_dataset(3)
    folder = tmp_path / "data"
    write_dataset(dataset, folder)
    (folder / "arm.urdf").write_text(urdf)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["robot"] = {"urdf": "arm.urdf", "tool_frame": frame}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=message) as caught:
        load_dataset(folder)
    assert "arm.urdf" in str(caught.value)


def test_a_missing_urdf_and_a_missing_frame_option_are_named(tmp_path, capsys):
    folder = tmp_path / "data"
    write_dataset(grid_dataset(3), folder)
    assert main(["train", str(folder), "--out", str(tmp_path / "run"), "--robot", str(tmp_path / "none.urdf"), "--tool-frame", "tool"]) == 2
    assert "none.urdf: robot description (URDF) does not exist" in capsys.readouterr().err
    assert main(["train", str(folder), "--out", str(tmp_path / "run"), "--robot", str(tmp_path / "none.urdf")]) == 2
    assert "--robot and --tool-frame go together" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_dataset_round_trips_its_robot_description(tmp_path):
    dataset = grid_dataset(3, robot=True)
    write_dataset(dataset, tmp_path / "data")
    assert (tmp_path / "data" / "robot.urdf").read_text() == dataset.robot.urdf
    loaded = load_dataset(tmp_path / "data")
    assert loaded.robot.urdf == dataset.robot.urdf and loaded.robot.tool_frame == "tool"
    assert "robot:" in loaded.summary()


def test_tool_space_state_round_trips_and_refuses_foreign_entries():
    space = ToolSpace.of_dataset(grid_dataset(3, robot=True))
    state = json.loads(json.dumps(space.state()))
    again = ToolSpace.from_state(state, "run.json")
    np.testing.assert_array_equal(again.start_joints, space.start_joints)
    assert again.robot.urdf == space.robot.urdf and again.joint_names == space.joint_names
    with pytest.raises(CheckpointError, match="run.json: its tool-space entry is incomplete"):
        ToolSpace.from_state({"robot": state["robot"]}, "run.json")
    with pytest.raises(CheckpointError, match="robot description must be"):
        ToolSpace.from_state({**state, "robot": {"urdf": 3}}, "run.json")


def test_motion_space_tool_needs_a_robot_description(tmp_path, tiny_config):
    config = tiny_config().replace(model=dataclasses.replace(tiny_config().model, motion_space="tool"))
    with pytest.raises(DatasetError, match="motion_space 'tool' needs a robot description"):
        train(grid_dataset(3), config, tmp_path / "run", show_progress=False)


@pytest.fixture(scope="module")
def tool_runs(tmp_path_factory):
    """NFMP and TP-CNMP fitted on the synthetic reach with the planar arm (``motion_space`` auto: tool), briefly."""
    folder = tmp_path_factory.mktemp("tool")
    write_dataset(grid_dataset(3, robot=True), folder / "data")
    assert main(["train", str(folder / "data"), "--out", str(folder / "nfmp"), "--steps", "200", "--quiet"]) == 0
    assert main(["train", str(folder / "data"), "--out", str(folder / "cnmp"), "--method", "tp-cnmp", "--steps", "300", "--quiet"]) == 0
    return folder


def test_runs_in_tool_space_predict_joints_through_inverse_kinematics(tool_runs):
    test = grid_dataset(4)
    for name, inputs in (("nfmp", (test.scene_list(), None)), ("cnmp", (None, test.task_parameter_matrix()))):
        method = load_method(tool_runs / name)
        assert method.tool_space is not None
        _, _, meta = read_run(tool_runs / name)
        assert meta["tool_space"]["robot"]["tool_frame"] == "tool" and meta["dataset"]["joint_names"] == JOINT_NAMES
        learned = method.predict_motion(*inputs, 100)
        answered = method.predict(*inputs, 100)
        assert learned.trajectories.shape == (16, 100, 9) and answered.trajectories.shape == (16, 100, 3)
        np.testing.assert_array_equal(answered.tool_motion.tool_paths, learned.trajectories)
        rotations, positions = method.tool_space.kinematics.forward(answered.trajectories[3])
        reached = pose_features(rotations, positions)
        ok = answered.tool_motion.position_residuals[3] < 1e-6
        np.testing.assert_allclose(reached[ok, :3], learned.trajectories[3, ok, :3], atol=1e-6)


def test_recorded_motion_space_keeps_joints(tmp_path):
    dataset = grid_dataset(3, robot=True)
    method = TPCNMP(dataclasses.replace(TPCNMP.presets["demo"], steps=50, motion_space="recorded"))
    method.fit(dataset, tmp_path / "run", show_progress=False)
    assert method.tool_space is None
    assert load_method(tmp_path / "run").predict(None, dataset.task_parameter_matrix(), 20).tool_motion is None


def test_predict_refuses_a_tool_path_out_of_reach_and_writes_nothing(tool_runs, tmp_path, capsys, monkeypatch):
    scene = tmp_path / "scene.png"
    from PIL import Image

    Image.fromarray(render_scene(0.3, 0.6)).save(scene)
    out = tmp_path / "pred.json"
    assert main(["predict", str(tool_runs / "nfmp"), "--scene", str(scene), "--out", str(out)]) == 0
    written = json.loads(out.read_text())
    assert written["tool_pose_names"] == list(TOOL_POSE_NAMES) and len(written["scenes"][0]["tool_path"]) == 100
    assert max(written["scenes"][0]["ik_position_residual_m"]) <= POSITION_TOLERANCE
    out.unlink()

    original = ToolSpace.joint_motion

    def far(self, tool_paths):
        tool_paths = np.array(tool_paths)
        tool_paths[:, 60:, :2] = [0.0, 2.0]
        return original(self, tool_paths)

    monkeypatch.setattr(ToolSpace, "joint_motion", far)
    capsys.readouterr()
    assert main(["predict", str(tool_runs / "nfmp"), "--scene", str(scene), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{scene}: inverse kinematics misses 40 of 100 rows, worst row" in err and "not written" in err
    assert not out.exists()
    assert main(["predict", str(tool_runs / "nfmp"), "--scene", str(scene), "--out", str(tmp_path / "pred.csv"), "--force"]) == 0
    assert "warning (--force)" in capsys.readouterr().err
    header = (tmp_path / "pred.csv").read_text().splitlines()[0].split(",")
    assert header[-11:] == [*TOOL_POSE_NAMES, "ik_position_residual_m", "ik_rotation_residual_rad"]


def test_a_description_without_moving_joints_for_the_columns_is_refused():
    fixed = RobotDescription(planar_arm().urdf.replace('type="revolute"', 'type="fixed"', 1), "tool", "arm.urdf")
    with pytest.raises(DatasetError, match=r"arm.urdf: joint\(s\) \['joint_1 \(fixed\)'\] are not revolute or prismatic"):
        fixed.check(JOINT_NAMES)
