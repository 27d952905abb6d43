"""nfmp export lerobot / nfmp import lerobot: the v3.0 layout LeRobot documents, the round trip, v2.1, the
options, bad input (each refused naming file and episode, nothing written), and import -> train -> predict.

LeRobot's own writer needs torch 2.10 and numpy 2.2 (pip would replace this project's torch 2.13), so the LeRobot
folders here are written by the export (checked against the documented layout) or, for v2.1 and for broken files,
assembled from pyarrow tables and PyAV videos in the test.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
av = pytest.importorskip("av")

from nfmp.cli import main  # noqa: E402
from nfmp.data import load_dataset, write_dataset  # noqa: E402
from nfmp.data.synthetic import grid_dataset  # noqa: E402
from nfmp.interop.common import MissingExtraError, require  # noqa: E402
from nfmp.interop.lerobot_import import LeRobotImportConfig, import_lerobot  # noqa: E402
from nfmp.interop.video import VideoWriter  # noqa: E402

CAMERA = "observation.images.scene"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A 2x2 synthetic dataset (robot, task parameters, two trajectories per scene) and its LeRobot export."""
    root = tmp_path_factory.mktemp("lerobot")
    dataset = grid_dataset(2, size=32, steps=20, sides=(-1, 1), robot=True)
    dataset = dataclasses.replace(dataset, metadata={"note": "kept"})
    write_dataset(dataset, root / "nfmp")
    assert main(["export", "lerobot", str(root / "nfmp"), "--out", str(root / "lerobot"), "--fps", "10", "--episodes-per-file", "3", "--quiet"]) == 0
    return root, load_dataset(root / "nfmp")


def test_export_has_the_documented_v3_layout(exported):
    root, dataset = exported
    lerobot = root / "lerobot"
    info = json.loads((lerobot / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["total_episodes"] == 8 and info["total_frames"] == 8 * 20 and info["fps"] == 10
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    assert info["features"][CAMERA]["dtype"] == "video" and info["features"][CAMERA]["shape"] == [32, 32, 3]
    assert info["features"]["observation.state"]["names"] == dataset.joint_names
    assert {"timestamp", "frame_index", "episode_index", "index", "task_index", "action"} <= set(info["features"])
    episodes = pq.read_table(lerobot / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    assert episodes["episode_index"] == list(range(8)) and episodes["length"] == [20] * 8
    assert episodes["data/file_index"] == [0, 0, 0, 1, 1, 1, 2, 2]  # three episodes per file
    assert episodes["dataset_from_index"] == list(range(0, 160, 20)) and episodes["dataset_to_index"] == list(range(20, 161, 20))
    assert episodes[f"videos/{CAMERA}/from_timestamp"] == [0.0, 2.0, 4.0, 0.0, 2.0, 4.0, 0.0, 2.0]
    assert pq.read_table(lerobot / "meta/tasks.parquet").to_pydict() == {"task_index": [0], "task": [dataset.task]}
    rows = pq.read_table(lerobot / "data/chunk-000/file-001.parquet").to_pydict()
    assert set(rows) == {"observation.state", "action", "observation.task_parameters", "timestamp", "frame_index", "episode_index", "index", "task_index"}
    np.testing.assert_allclose(rows["timestamp"][:20], np.arange(20) / 10, atol=1e-6)  # frame_index / fps
    assert rows["index"][0] == 60 and rows["episode_index"][0] == 3
    with av.open(str(lerobot / f"videos/{CAMERA}/chunk-000/file-002.mp4")) as video:
        assert sum(1 for _ in video.decode(video=0)) == 40  # one frame per row of its two episodes
    stats = json.loads((lerobot / "meta/stats.json").read_text())
    assert stats["observation.state"]["count"] == [160] and np.array(stats[CAMERA]["mean"]).shape == (3, 1, 1)


def test_round_trip_gives_the_dataset_back(exported, tmp_path):
    root, dataset = exported
    assert main(["import", "lerobot", str(root / "lerobot"), "--out", str(tmp_path / "back"), "--quiet"]) == 0
    back = load_dataset(tmp_path / "back")
    assert [d.name for d in back.demos] == [d.name for d in dataset.demos]
    assert back.joint_names == dataset.joint_names and back.units == dataset.units and back.task == dataset.task
    assert back.task_parameter_bounds == dataset.task_parameter_bounds and back.joint_limits == dataset.joint_limits
    assert back.max_joint_step == dataset.max_joint_step and back.robot.urdf == dataset.robot.urdf
    assert {k: v for k, v in back.metadata.items() if k != "imported"} == dataset.metadata
    for a, b in zip(dataset.demos, back.demos):
        assert a.task_parameters == b.task_parameters and len(b.trajectories) == 2
        for ta, tb in zip(a.trajectories, b.trajectories):
            assert np.array_equal(ta.values, tb.values)  # float64 in the parquet: exact
            assert np.array_equal(ta.times, tb.times)  # float32 timestamps on the fps grid: evenly spaced
        assert np.abs(a.scene.astype(float) - b.scene).mean() < 4.0  # H.264 at high quality, 4:2:0 chroma


def test_import_options_and_train_predict(exported, tmp_path):
    root, dataset = exported
    out = tmp_path / "deg"
    assert main([
        "import", "lerobot", str(root / "lerobot"), "--out", str(out), "--units", "deg", "--episodes", "0:4", "--scene-frame", "0.5s",
        "--joint-names", "a,b,c", "--state", "action", "--task-parameters", "observation.task_parameters", "--quiet",
    ]) == 0
    imported = load_dataset(out)
    assert len(imported) == 4 and imported.joint_names == ["a", "b", "c"] and imported.units == "rad"
    assert imported.demos[0].name == "episode_000000"
    source = dataset.demos[0].trajectories[0].values
    np.testing.assert_allclose(imported.demos[0].trajectories[0].values[:-1], np.radians(source[1:]))  # action: the next row
    first_two = [d.task_parameters for d in dataset.demos[:2]]  # episodes 0:4 are their two trajectories each
    assert imported.task_parameter_bounds == {k: (min(p[k] for p in first_two), max(p[k] for p in first_two)) for k in ("x", "y")}
    assert imported.metadata["imported"]["scene_frame"] == "0.5s"
    assert main(["train", str(out), "--out", str(tmp_path / "run"), "--steps", "2", "--quiet", "--set", "train.pixels_per_scene=64"]) == 0
    assert main(["predict", str(tmp_path / "run"), "--scene", str(out / "episode_000001/scene.png"), "--out", str(tmp_path / "p.csv"), "--set", "tto.steps=2", "--force"]) == 0
    assert (tmp_path / "p.csv").read_text().startswith("scene,")


def _v21(root: Path, episodes: list[tuple[np.ndarray, np.ndarray]], frames: list[int], names=None) -> Path:
    """A LeRobot v2.1 folder: one parquet and one video per episode; ``frames`` video frames each."""
    info = {
        "codebase_version": "v2.1", "fps": 10, "chunks_size": 1000,
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        "features": {
            "observation.images.front": {"dtype": "video", "shape": [16, 16, 3]},
            "observation.images.wrist": {"dtype": "video", "shape": [16, 16, 3]},
            "observation.state": {"dtype": "float32", "shape": [2], "names": names or {"motors": ["shoulder", "elbow"]}},
            "timestamp": {"dtype": "float32", "shape": [1]},
        },
    }
    (root / "meta").mkdir(parents=True)
    (root / "meta/info.json").write_text(json.dumps(info))
    lines = []
    for index, ((stamps, values), count) in enumerate(zip(episodes, frames)):
        path = root / f"data/chunk-000/episode_{index:06d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        table = {"observation.state": values.tolist(), "timestamp": stamps.astype(np.float32), "episode_index": [index] * len(stamps), "frame_index": list(range(len(stamps)))}
        pq.write_table(pa.table(table), path)
        for camera, shade in (("observation.images.front", 40), ("observation.images.wrist", 200)):
            writer = VideoWriter(root / f"videos/chunk-000/{camera}/episode_{index:06d}.mp4", 10, 16, 16)
            for k in range(count):
                writer.add(np.full((16, 16, 3), shade + 10 * index + k, np.uint8))
            writer.close()
        lines.append(json.dumps({"episode_index": index, "tasks": ["reach"], "length": len(stamps)}))
    (root / "meta/episodes.jsonl").write_text("\n".join(lines) + "\n")
    (root / "meta/tasks.jsonl").write_text(json.dumps({"task_index": 0, "task": "reach"}) + "\n")
    return root


def _episode(length: int = 6) -> tuple[np.ndarray, np.ndarray]:
    stamps = np.arange(length) / 10
    return stamps, np.stack([np.sin(stamps), np.cos(stamps)], axis=1)


def test_image_feature_stored_in_the_parquet(tmp_path):
    import io

    from PIL import Image

    source = _v21(tmp_path / "v21", [_episode(4)], [4])
    info = json.loads((source / "meta/info.json").read_text())
    info["features"]["observation.images.still"] = {"dtype": "image", "shape": [5, 7, 3]}
    (source / "meta/info.json").write_text(json.dumps(info))
    path = source / "data/chunk-000/episode_000000.parquet"
    table = pq.read_table(path)
    pictures = [np.full((5, 7, 3), 30 * k, np.uint8) for k in range(4)]
    encoded = []
    for picture in pictures:
        buffer = io.BytesIO()
        Image.fromarray(picture).save(buffer, format="PNG")
        encoded.append({"bytes": buffer.getvalue(), "path": None})
    pq.write_table(table.append_column("observation.images.still", pa.array(encoded)), path)
    import_lerobot(source, tmp_path / "out", LeRobotImportConfig(camera="observation.images.still", scene_frame="0.2s"), progress=False)
    np.testing.assert_array_equal(load_dataset(tmp_path / "out").demos[0].scene, pictures[2])


def test_uneven_timestamps_are_kept(tmp_path):
    stamps = np.array([0.0, 0.1, 0.25, 0.3])
    import_lerobot(_v21(tmp_path / "v21", [(stamps, np.zeros((4, 2)))], [4]), tmp_path / "out", LeRobotImportConfig(camera="observation.images.front"), progress=False)
    np.testing.assert_allclose(load_dataset(tmp_path / "out").demos[0].trajectories[0].times, stamps / 0.3, atol=1e-7)


def test_v21_folder_imports(tmp_path):
    source = _v21(tmp_path / "v21", [_episode(), _episode(8)], [6, 8])
    out = tmp_path / "out"
    import_lerobot(source, out, LeRobotImportConfig(camera="observation.images.wrist", scene_frame="2"), progress=False)
    dataset = load_dataset(out)
    assert dataset.task == "reach" and dataset.joint_names == ["shoulder", "elbow"] and len(dataset) == 2
    assert abs(int(dataset.demos[1].scene.mean()) - (200 + 10 + 2)) <= 2  # the wrist camera's frame 2 of episode 1
    np.testing.assert_allclose(dataset.demos[1].trajectories[0].values, _episode(8)[1].astype(np.float32))
    assert np.array_equal(dataset.demos[1].trajectories[0].times, np.linspace(0, 1, 8))


@pytest.mark.parametrize(
    ("episodes", "frames", "config", "message"),
    [
        ([_episode()], [6], LeRobotImportConfig(), "has 2 cameras (observation.images.front, observation.images.wrist); choose"),
        ([_episode()], [6], LeRobotImportConfig(camera="observation.images.top"), "no camera (image or video feature) 'observation.images.top'; available: observation.images.front, observation.images.wrist"),
        ([_episode()], [6], LeRobotImportConfig(camera="observation.images.front", state="observation.joints"), "no numeric feature 'observation.joints'; available: observation.state"),
        ([_episode(), (np.zeros(0), np.zeros((0, 2)))], [6, 0], LeRobotImportConfig(camera="observation.images.front"), "episode 1: has no frames"),
        ([(np.array([0, 0.1, 0.1, 0.3]), np.zeros((4, 2)))], [4], LeRobotImportConfig(camera="observation.images.front"), "episode 0: has a duplicated time stamp at row 2"),
        ([(np.array([0, 0.2, 0.1, 0.3]), np.zeros((4, 2)))], [4], LeRobotImportConfig(camera="observation.images.front"), "episode 0: has a decreasing (out of order) time stamp at row 2"),
        ([_episode()], [3], LeRobotImportConfig(camera="observation.images.front", scene_frame="5"), "the video is shorter than its frame index says"),
        ([_episode()], [6], LeRobotImportConfig(camera="observation.images.front", scene_frame="9"), "has 6 frames; --scene-frame 9 is not one of them"),
        ([_episode()], [6], LeRobotImportConfig(camera="observation.images.front", joint_names="a,b,c"), "has 2 joint values per row, but --joint-names gives 3 names"),
        ([_episode()], [6], LeRobotImportConfig(camera="observation.images.front", scene_frame="2s"), "episode 0: lasts 0.500 s; --scene-frame 2s is after its end"),
        ([_episode()], [6], LeRobotImportConfig(camera="observation.images.front", episodes="3"), "has 1 episodes; --episodes '3' is not one of them"),
        ([_episode()], [6], LeRobotImportConfig(camera="observation.images.front", episodes="2:5"), "--episodes '2:5' selects none of its 1 episodes"),
        ([_episode()], [6], LeRobotImportConfig(camera="observation.images.front", episodes="x"), "--episodes 'x': expected N, A:B"),
    ],
)
def test_bad_lerobot_input_is_refused_and_nothing_written(tmp_path, episodes, frames, config, message):
    source = _v21(tmp_path / "v21", episodes, frames)
    out = tmp_path / "out"
    with pytest.raises(Exception) as caught:
        import_lerobot(source, out, config, progress=False)
    assert message in str(caught.value)
    assert not out.exists() and not list(tmp_path.glob(".out*"))


def test_command_line_errors_name_the_problem(tmp_path, capsys):
    assert main(["import", "lerobot", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "not a LeRobot dataset folder: meta/info.json is missing" in capsys.readouterr().err
    write_dataset(grid_dataset(2, size=32, steps=20), tmp_path / "d")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy/file").write_text("x")
    assert main(["export", "lerobot", str(tmp_path / "d"), "--out", str(tmp_path / "busy"), "--quiet"]) == 2
    assert "already exists and is not an empty folder" in capsys.readouterr().err
    with pytest.raises(MissingExtraError, match=r"pip install 'nfmp\[lerobot\]'"):
        require("nfmp_no_such_module", "lerobot")


def test_lossless_export_gives_the_scenes_back_exactly(exported, tmp_path):
    root, dataset = exported
    assert main(["export", "lerobot", str(root / "nfmp"), "--out", str(tmp_path / "lossless"), "--lossless", "--quiet"]) == 0
    assert json.loads((tmp_path / "lossless/meta/info.json").read_text())["features"][CAMERA]["info"]["video.pix_fmt"] == "rgb24"
    import_lerobot(tmp_path / "lossless", tmp_path / "back", progress=False)
    for a, b in zip(dataset.demos, load_dataset(tmp_path / "back").demos):
        assert np.array_equal(a.scene, b.scene)
    assert main(["export", "lerobot", str(root / "nfmp"), "--out", str(tmp_path / "av1"), "--lossless", "--codec", "av1", "--quiet"]) == 2
