"""``nfmp view`` (:mod:`nfmp.view`): the recording is read back with Rerun's own reader (``rerun.chunk.RrdReader``)
and its content compared with what it shows: the prediction's rows, the scene files, the weights, every mode with
its cost; bad input is refused with a message and exit status 2."""

from __future__ import annotations

import dataclasses
import io
import json
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from nfmp.cli import main
from nfmp.config import with_overrides
from nfmp.data import load_dataset, read_scene_file, write_dataset
from nfmp.data.synthetic import JOINT_NAMES, grid_dataset, make_dataset, planar_arm
from nfmp.train import train

rr = pytest.importorskip("rerun")
pytest.importorskip("pinocchio")

from nfmp.kinematics.chain import Kinematics  # noqa: E402
from nfmp.view.content import INTERPOLATION_FRAMES, SceneRecord, ViewContent  # noqa: E402
from nfmp.view.layout import MAX_TABS  # noqa: E402
from nfmp.view.recording import write_recording  # noqa: E402

IMPLICIT_TINY = [
    "model.motion.name=implicit", "model.motion.samples_per_scene=400", "model.motion.points_per_trajectory=100", "model.motion.points_per_step=128",
    "model.motion.extract_steps=10",
]


def read_entities(path: Path) -> dict[tuple[str, bool], dict[str, list]]:
    """Every entity of the recording ``path``, static and temporal apart: ``{(entity, static): {column: values}}``,
    temporal rows in the order of their ``step`` (or other) index."""
    from rerun.chunk import RrdReader

    found: dict[tuple[str, bool], dict[str, list]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        columns = {name: batch.column(name).to_pylist() for name in batch.schema.names if name not in ("log_time", "rerun.controls.RowId")}
        entry = found.setdefault((chunk.entity_path, chunk.is_static), {})
        for name, values in columns.items():
            entry.setdefault(name, []).extend(values)
    for entry in found.values():
        index = next((name for name in ("step", "train_step", "interpolation") if name in entry), None)
        if index is not None:
            order = np.argsort(entry[index], kind="stable")
            for name in entry:
                entry[name] = [entry[name][k] for k in order]
    return found


@pytest.fixture(scope="module")
def view_task(tmp_path_factory, tiny_config):
    """A tiny run on the 2x2 planar-arm grid (tool space), a 3x3 test set and the predictions file of it."""
    root = tmp_path_factory.mktemp("view")
    train(grid_dataset(2, robot=True), tiny_config(steps=6), root / "run", show_progress=False)
    test = root / "test"
    write_dataset(make_dataset([(0.3, 0.4), (0.6, 0.5), (0.5, 0.7)], robot=True), test)
    scenes = [str(test / d.name / "scene.png") for d in load_dataset(test).demos]
    argv = ["predict", str(root / "run"), *(a for s in scenes for a in ("--scene", s)), "--out", str(root / "predictions.json"), "--force"]
    assert main(argv) == 0
    return root / "run", test, root / "predictions.json"


def test_the_recording_shows_the_predictions_rows_the_scene_files_weights_and_verdict(view_task, tmp_path):
    run, test, predictions = view_task
    out = tmp_path / "view.rrd"
    assert main(["view", str(run), "--data", str(test), "--predictions", str(predictions), "--save", str(out)]) == 0
    entities = read_entities(out)
    written = json.loads(predictions.read_text())
    trajectories = np.array(written["trajectories"])
    kinematics = Kinematics(planar_arm(), JOINT_NAMES)
    for demo, trajectory, entry in zip(load_dataset(test).demos, trajectories, written["scenes"]):
        base = f"/scenes/{demo.name}"
        joints = np.array(entities[(f"{base}/joints/predicted", False)]["Scalars:scalars"])
        assert entities[(f"{base}/joints/predicted", False)]["step"] == list(range(len(trajectory)))
        np.testing.assert_allclose(joints, trajectory, rtol=0, atol=1e-12)
        tool = np.array(entities[(f"{base}/world/robot/predicted/tool", False)]["Points3D:positions"])[:, 0]
        np.testing.assert_allclose(tool, kinematics.forward(trajectory)[1], atol=1e-6)  # float32 in the recording
        blob = bytes(entities[(f"{base}/scene", True)]["EncodedImage:blob"][0][0])
        np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(blob))), read_scene_file(test / demo.name / "scene.png"))
        assert (f"{base}/reconstruction", True) in entities
        weights = entities[(f"{base}/weights", True)]["BarChart:values"][0][0]["buffer"]
        np.testing.assert_allclose(weights, entry["weights"])
        summary = entities[(f"{base}/summary", True)]
        assert summary["reconstruction_error"][0][0] == pytest.approx(entry["reconstruction_mse"])
        assert summary["in_distribution"][0][0] == entry["in_distribution"]
        assert ("in distribution" if entry["in_distribution"] else "OUT OF DISTRIBUTION") in summary["TextDocument:text"][0][0]
        expert = np.array(entities[(f"{base}/joints/expert", False)]["Scalars:scalars"])
        np.testing.assert_allclose(expert, demo.trajectories[0].resampled(len(trajectory)), atol=1e-12)
    log = [line for line in (run / "log.jsonl").read_text().splitlines() if line.strip()]
    assert len(entities[("/training/loss/loss", False)]["train_step"]) == len(log)
    assert entities[("/training/interpolation", False)]["interpolation"] == list(range(INTERPOLATION_FRAMES))


def test_predicting_in_the_viewer_gives_the_rows_predict_writes(view_task, tmp_path):
    run, test, predictions = view_task
    out = tmp_path / "view.rrd"
    assert main(["view", str(run), "--data", str(test), "--save", str(out)]) == 0
    entities = read_entities(out)
    written = json.loads(predictions.read_text())
    for demo, trajectory in zip(load_dataset(test).demos, written["trajectories"]):
        joints = np.array(entities[(f"/scenes/{demo.name}/joints/predicted", False)]["Scalars:scalars"])
        np.testing.assert_allclose(joints, trajectory, atol=1e-9)


def test_every_mode_of_an_implicit_run_is_recorded_with_its_cost(tiny_config, tmp_path):
    run, test = tmp_path / "implicit", tmp_path / "test"
    train(grid_dataset(2, sides=(-1, 1)), with_overrides(tiny_config(steps=6), IMPLICIT_TINY), run, show_progress=False)
    write_dataset(make_dataset([(0.4, 0.5), (0.6, 0.3)], sides=(-1, 1)), test)
    scenes = [a for d in load_dataset(test).demos for a in ("--scene", str(test / d.name / "scene.png"))]
    assert main(["predict", str(run), *scenes, "--modes", "all", "--out", str(tmp_path / "all.json")]) == 0
    assert main(["view", str(run), "--data", str(test), "--save", str(tmp_path / "view.rrd")]) == 0
    entities = read_entities(tmp_path / "view.rrd")
    for demo, entry in zip(load_dataset(test).demos, json.loads((tmp_path / "all.json").read_text())["scenes"]):
        costs = [m["cost"] for m in entry["modes"]]
        recorded = entities[(f"/scenes/{demo.name}/summary", True)]["mode_costs"][0]
        np.testing.assert_allclose(recorded, costs, rtol=1e-9)
        curves = sorted(path for path, static in entities if path.startswith(f"/scenes/{demo.name}/joints/mode_") and not static)
        assert len(curves) == (len(costs) if len(costs) > 1 else 0)
        for k, (path, mode) in enumerate(zip(curves, entry["modes"])):
            assert path.endswith(f"mode_{k}")
            np.testing.assert_allclose(entities[(path, False)]["Scalars:scalars"], mode["trajectory"], atol=1e-9)


def test_a_dataset_alone_shows_each_expert_motion_on_its_robot(tmp_path):
    data = tmp_path / "data"
    write_dataset(grid_dataset(2, robot=True), data)
    assert main(["view", str(data), "--save", str(tmp_path / "data.rrd")]) == 0
    entities = read_entities(tmp_path / "data.rrd")
    kinematics = Kinematics(planar_arm(), JOINT_NAMES)
    for demo in load_dataset(data).demos:
        expert = demo.trajectories[0].resampled(100)
        np.testing.assert_allclose(entities[(f"/scenes/{demo.name}/joints/expert", False)]["Scalars:scalars"], expert, atol=1e-12)
        links = np.array(entities[(f"/scenes/{demo.name}/world/robot/expert/joints", False)]["Points3D:positions"])
        assert links.shape == (100, 4, 3)  # the base (where link_1 is too), link_2, link_3, the tool
        np.testing.assert_allclose(links[:, -1], kinematics.forward(expert)[1], atol=1e-6)
        assert (f"/scenes/{demo.name}/world/tool_path/expert_0", True) in entities
        assert not any(path.startswith(f"/scenes/{demo.name}/world/robot/predicted") for path, _ in entities)
        assert not any("/meshes/" in path for path, _ in entities)  # a URDF without meshes: the stick figure


def test_sixteen_scenes_with_images_are_recorded_in_under_five_seconds(tmp_path):
    """BENCHMARKS.md "nfmp view" has the sizes and times of the real tasks' recordings."""
    rng = np.random.default_rng(0)
    dataset = grid_dataset(4, robot=True)
    records = [
        SceneRecord(
            d.name, rng.integers(0, 255, (128, 128, 3), dtype=np.uint8), d.trajectories[0].resampled(100)[None], d.trajectories[0].resampled(100)[None] + 0.01,
            np.zeros(1), rng.integers(0, 255, (128, 128, 3), dtype=np.uint8), 1e-3, np.full(9, 1 / 9), {"in_distribution": True},
        )
        for d in dataset.demos
    ]
    content = ViewContent("timing", "rgb", JOINT_NAMES, "rad", 100, records, planar_arm(), [f"demo_{k}" for k in range(9)])
    started = time.perf_counter()
    write_recording(content, tmp_path / "sixteen.rrd")
    assert time.perf_counter() - started < 5.0
    entities = read_entities(tmp_path / "sixteen.rrd")
    assert len([key for key in entities if key[0].endswith("/scene")]) == 16 and ("/scenes_without_a_tab", True) not in entities
    many = dataclasses.replace(content, scenes=[dataclasses.replace(r, name=f"{r.name}_{k}") for k in range(3) for r in records])
    write_recording(many, tmp_path / "many.rrd")
    listed = read_entities(tmp_path / "many.rrd")[("/scenes_without_a_tab", True)]["TextDocument:text"][0][0]
    assert listed.startswith(f"{48 - MAX_TABS} more scenes") and listed.endswith(", ".join(r.name for r in many.scenes[MAX_TABS:]))


def test_bad_input_is_refused_with_a_message(view_task, tmp_path, capsys, monkeypatch):
    run, test, predictions = view_task
    out = str(tmp_path / "view.rrd")

    def refused(argv: list[str], *words: str) -> None:
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and all(w in err for w in words), err

    refused(["view", str(tmp_path), "--save", out], str(tmp_path))
    other = tmp_path / "other"
    write_dataset(dataclasses.replace(load_dataset(test), task="elsewhere"), other)
    refused(["view", str(run), "--data", str(other), "--save", out], "--data", "task 'elsewhere'")
    foreign = json.loads(predictions.read_text())
    for entry in foreign["scenes"]:
        entry["weights"] = entry["weights"] + [0.0]
    (tmp_path / "foreign.json").write_text(json.dumps(foreign))
    refused(["view", str(run), "--data", str(test), "--predictions", str(tmp_path / "foreign.json"), "--save", out], "foreign.json", "another run")
    foreign["joint_names"] = ["a", "b", "c"]
    (tmp_path / "foreign.json").write_text(json.dumps(foreign))
    refused(["view", str(run), "--data", str(test), "--predictions", str(tmp_path / "foreign.json"), "--save", out], "another run")
    refused(["view", str(run)], "--save")
    with socket.socket() as busy:
        busy.bind(("0.0.0.0", 0))
        busy.listen()
        port = busy.getsockname()[1]
        refused(["view", str(run), "--serve", "--port", str(port)], f"port {port} is in use")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    refused(["view", str(run), "--spawn"], "no display")
    Path(out).write_bytes(b"")
    refused(["view", str(run), "--save", out], "--overwrite")
    assert main(["view", str(run), "--save", out, "--overwrite"]) == 0 and Path(out).stat().st_size > 0
    monkeypatch.setitem(__import__("sys").modules, "rerun", None)
    refused(["view", str(run), "--save", str(tmp_path / "again.rrd")], "nfmp[view]")


def test_evaluate_records_the_test_set_it_scores(view_task, tmp_path, capsys):
    run, test, predictions = view_task
    out = tmp_path / "evaluated.rrd"
    assert main(["evaluate", str(run), "--data", str(test), "--view", str(out)]) == 0
    entities = read_entities(out)
    for demo, trajectory in zip(load_dataset(test).demos, json.loads(predictions.read_text())["trajectories"]):
        np.testing.assert_allclose(entities[(f"/scenes/{demo.name}/joints/predicted", False)]["Scalars:scalars"], trajectory, atol=1e-9)
    capsys.readouterr()
    assert main(["evaluate", str(run), "--data", str(test), "--view", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err


def test_a_surface_scene_shows_its_mesh_and_its_samples_coloured_by_distance(tmp_path):
    pytest.importorskip("skimage")
    from nfmp.data.synthetic import grid_points, surface_dataset

    data = tmp_path / "surfaces"
    write_dataset(surface_dataset(grid_points(2)[:1], near=300, uniform=100), data)
    assert main(["view", str(data), "--save", str(tmp_path / "surfaces.rrd")]) == 0
    entities = read_entities(tmp_path / "surfaces.rrd")
    scene = load_dataset(data).demos[0].scene
    mesh = entities[("/scenes/demo_000/world/scene/mesh", True)]
    assert len(mesh["Mesh3D:vertex_positions"][0]) == len(scene.mesh.vertices) and len(mesh["Mesh3D:triangle_indices"][0]) == len(scene.mesh.faces)
    samples = entities[("/scenes/demo_000/world/scene/samples", True)]
    np.testing.assert_allclose(samples["Points3D:positions"][0], scene.points, atol=1e-7)
    colours = np.array(samples["Points3D:colors"][0], dtype=np.uint32)
    red, blue = colours >> 24, (colours >> 8) & 255
    assert (red[scene.distances > 0.01] > blue[scene.distances > 0.01]).all() and (blue[scene.distances < -0.01] > red[scene.distances < -0.01]).all()


def test_the_simulated_robot_is_drawn_with_its_meshes_at_pinocchios_link_poses(tmp_path):
    pytest.importorskip("airo_models")
    from nfmp.kinematics import RobotDescription
    from nfmp.sim.robot import ARM_JOINT_NAMES, TCP_LINK, RobotConfig, kinematic_urdf, link_meshes

    robot = RobotDescription(kinematic_urdf(RobotConfig((0.1, -0.2, 0.3))), TCP_LINK)
    rng = np.random.default_rng(0)
    predicted = np.linspace(0.0, 1.0, 20)[:, None] * rng.uniform(-1.5, 1.5, 6)
    record = SceneRecord("ur10", rng.integers(0, 255, (16, 16, 3), dtype=np.uint8), (predicted + 0.1)[None], predicted[None], np.zeros(1))
    started = time.perf_counter()
    write_recording(ViewContent("ur10", "rgb", list(ARM_JOINT_NAMES), "rad", 20, [record], robot), tmp_path / "ur10.rrd")
    assert time.perf_counter() - started < 5.0
    entities = read_entities(tmp_path / "ur10.rrd")
    names, rotations, positions = Kinematics(robot, list(ARM_JOINT_NAMES)).link_poses(predicted)
    meshes = link_meshes(RobotConfig((0.0, 0.0, 0.0)))
    assert {"base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link"} <= {m.link for m in meshes}
    for mesh in meshes:
        base = f"/scenes/ur10/world/robot/predicted/meshes/{mesh.link}"
        asset = entities[(f"{base}/mesh", True)]
        assert bytes(asset["Asset3D:blob"][0][0]) == mesh.path.read_bytes()
        np.testing.assert_allclose(asset["Transform3D:scale"][0][0], mesh.scale)
        pose = entities[(base, False)]
        assert pose["step"] == list(range(20))
        link = names.index(mesh.link)
        for k in (0, 7, 19):
            np.testing.assert_allclose(pose["Transform3D:translation"][k][0], positions[k, link], atol=1e-6)  # float32 in the recording
            np.testing.assert_allclose(np.reshape(pose["Transform3D:mat3x3"][k][0], (3, 3)).T, rotations[k, link], atol=1e-6)  # stored column-major
    # The expert's robot, drawn inside the predicted one, is a stick figure.
    assert not any(path.startswith("/scenes/ur10/world/robot/expert/meshes") for path, _ in entities)
    assert ("/scenes/ur10/world/robot/expert/links", False) in entities and not any(path.endswith("predicted/links") for path, _ in entities)


def test_a_surface_scene_shows_its_depth_cameras_frusta_and_depth_images(tmp_path):
    pytest.importorskip("skimage")
    from nfmp.codecs.depth import DepthView, PinholeCamera, write_cameras
    from nfmp.data.synthetic import grid_points, surface_dataset

    cameras = [PinholeCamera.looking_at((1.0, 0.2 * k, 0.8), (0.0, 0.0, 0.0), 8 + 2 * k, 6, 50.0) for k in range(2)]
    dataset = surface_dataset(grid_points(2)[:1], near=300, uniform=100)
    data, depth_dir = tmp_path / "surfaces", tmp_path / "depth"
    write_dataset(dataclasses.replace(dataset, metadata={**dataset.metadata, "depth_cameras": [c.to_dict(f"view_{k}") for k, c in enumerate(cameras)]}), data)
    depths = [np.full((c.height, c.width), 0.5 + k, dtype=np.float32) for k, c in enumerate(cameras)]
    write_cameras([DepthView(d, c) for d, c in zip(depths, cameras)], np.array([[-1.0] * 3, [1.0] * 3]), depth_dir / "demo_000")
    imported = tmp_path / "imported"  # as nfmp import rosbag --depth keeps them: <demo>/views
    shutil.copytree(data, imported)
    shutil.copytree(depth_dir / "demo_000", imported / "demo_000" / "views")
    for k, (argv, with_images) in enumerate(((["view", str(data)], False), (["view", str(data), "--depth-views", str(depth_dir)], True), (["view", str(imported)], True))):
        out = tmp_path / f"depth_{k}.rrd"
        assert main([*argv, "--save", str(out)]) == 0
        entities = read_entities(out)
        for k, camera in enumerate(cameras):
            frustum = entities[(f"/scenes/demo_000/world/cameras/view_{k}", True)]
            intrinsics = np.reshape(frustum["Pinhole:image_from_camera"][0][0], (3, 3)).T  # stored column-major
            np.testing.assert_allclose(intrinsics, [[camera.fx, 0, camera.cx], [0, camera.fy, camera.cy], [0, 0, 1]], rtol=1e-6)
            assert frustum["Pinhole:resolution"][0][0] == [camera.width, camera.height]
            np.testing.assert_allclose(frustum["Transform3D:translation"][0][0], camera.camera_to_world[:3, 3], atol=1e-6)
            np.testing.assert_allclose(np.reshape(frustum["Transform3D:mat3x3"][0][0], (3, 3)).T, camera.camera_to_world[:3, :3], atol=1e-6)
            image = entities.get((f"/scenes/demo_000/world/cameras/view_{k}/depth", True))
            assert (image is not None) == with_images
            if with_images:
                assert image["DepthImage:meter"][0][0] == 1.0
                np.testing.assert_allclose(np.frombuffer(bytes(image["DepthImage:buffer"][0][0]), dtype=np.float32), depths[k].ravel(), atol=1e-3)
    assert main(["view", str(data), "--depth-views", str(tmp_path / "nothing"), "--save", str(tmp_path / "none.rrd")]) == 2  # no scene's views there
