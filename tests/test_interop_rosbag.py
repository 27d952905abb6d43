"""nfmp import rosbag on ROS 1 bags, ROS 2 bags and MCAP files written by rosbags' writers: joint states at one
rate and images at another, header stamps out of order, joint order changing by message, segments split on a gap
or a topic, resampling, bad input (naming bag and topic; nothing written) and import -> train -> predict."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag1 import Writer as Ros1Writer  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Ros2Writer  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from nfmp.cli import main  # noqa: E402
from nfmp.data import load_dataset  # noqa: E402
from nfmp.interop.rosbag import RosbagImportConfig, import_rosbag  # noqa: E402

JOINTS = ["shoulder", "elbow"]
IMAGE = "/camera/color/image_raw"


class Bag:
    """Writes a bag of ``kind`` ``ros1`` (a .bag file), ``ros2`` (a folder, sqlite3) or ``mcap`` (a folder; its
    .mcap file is read on its own) with rosbags' writers and its standard message types."""

    def __init__(self, path, kind: str) -> None:
        self.ros1 = kind == "ros1"
        self.store = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_HUMBLE)
        if "tf2_msgs/msg/TFMessage" not in self.store.types:  # rosbags' Noetic store lacks it; a ROS 1 bag carries its definition
            self.store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
        self.writer = Ros1Writer(path) if self.ros1 else Ros2Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3)
        self.read_path = path / f"{path.name}.mcap" if kind == "mcap" else path
        self.connections = {}
        self.writer.open()

    def header(self, seconds: float):
        types = self.store.types
        stamp = types["builtin_interfaces/msg/Time"](sec=int(seconds), nanosec=int(round((seconds % 1) * 1e9)))
        return types["std_msgs/msg/Header"](**({"seq": 0} if self.ros1 else {}), stamp=stamp, frame_id="camera")

    def write(self, topic: str, msgtype: str, received: float, message) -> None:
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        serialize = self.store.serialize_ros1 if self.ros1 else self.store.serialize_cdr
        self.writer.write(self.connections[topic], int(round(received * 1e9)), serialize(message, msgtype))

    def joints(self, received: float, stamp: float, names: list[str], positions) -> None:
        message = self.store.types["sensor_msgs/msg/JointState"](
            header=self.header(stamp), name=names, position=np.ascontiguousarray(positions, dtype=np.float64), velocity=np.zeros(0), effort=np.zeros(0)
        )
        self.write("/joint_states", "sensor_msgs/msg/JointState", received, message)

    def image(self, received: float, image: np.ndarray, encoding: str = "rgb8", topic: str = IMAGE) -> None:
        height, width = image.shape[:2]
        data = np.ascontiguousarray(image).view(np.uint8).reshape(-1)
        message = self.store.types["sensor_msgs/msg/Image"](
            header=self.header(received), height=height, width=width, encoding=encoding, is_bigendian=0, step=data.size // height, data=data
        )
        self.write(topic, "sensor_msgs/msg/Image", received, message)

    def marker(self, received: float) -> None:
        self.write("/episode_start", "std_msgs/msg/String", received, self.store.types["std_msgs/msg/String"](data="start"))

    def close(self):
        self.writer.close()
        return self.read_path


def motion(t):
    return np.stack([np.sin(t), 0.5 * t], axis=-1)


def recording(bag: Bag, starts=(100.0, 110.0), duration: float = 1.0, markers: bool = False):
    """Segments at ``starts`` (s): joint states at 50 Hz, each pair of header stamps swapped (out of order), the
    names reversed in every third message; images at 4 Hz whose shade is the second since 100 s times 20."""
    for start in starts:
        if markers:
            bag.marker(start - 0.05)
        stamps = start + np.arange(int(duration * 50) + 1) / 50
        order = np.arange(len(stamps))
        pairs = len(stamps) // 2 * 2
        order[:pairs] = order[:pairs].reshape(-1, 2)[:, ::-1].reshape(-1)
        for k, index in enumerate(order):
            values = motion(stamps[index])
            names, positions = (JOINTS[::-1], values[::-1]) if k % 3 == 2 else (JOINTS, values)
            bag.joints(stamps[k], stamps[index], names, positions)
        for t in start - 0.1 + np.arange(int(duration * 4) + 1) / 4:
            bag.image(t, np.full((8, 6, 3), int(20 * (t - 100)) % 256, np.uint8))
    return bag.close()


@pytest.mark.parametrize("kind", ["ros1", "ros2", "mcap"])
def test_bags_import_split_on_a_gap(tmp_path, kind):
    source = recording(Bag(tmp_path / ("rec.bag" if kind == "ros1" else "rec"), kind))
    import_rosbag([source], tmp_path / "out", RosbagImportConfig(image=IMAGE, split_on="2.5s"), progress=False)
    dataset = load_dataset(tmp_path / "out")
    assert len(dataset) == 2 and dataset.joint_names == JOINTS
    for demo, start in zip(dataset.demos, (100.0, 110.0)):
        stamps = start + np.arange(51) / 50
        np.testing.assert_allclose(demo.trajectories[0].values, motion(stamps), atol=1e-9)  # sorted by header stamp, matched by name
        np.testing.assert_allclose(demo.trajectories[0].times, np.linspace(0, 1, 51), atol=1e-6)
        assert demo.scene[0, 0, 0] == int(20 * (start - 0.1 - 100)) % 256  # the image received nearest the first joint state


def test_split_on_a_topic_and_resampling(tmp_path):
    source = recording(Bag(tmp_path / "rec", "ros2"), starts=(100.0, 102.0, 104.0), markers=True)
    import_rosbag([source], tmp_path / "out", RosbagImportConfig(image=IMAGE, split_on="/episode_start", rate=10.0, episodes="1:"), progress=False)
    dataset = load_dataset(tmp_path / "out")
    assert [d.name for d in dataset.demos] == ["rec_001", "rec_002"]
    trajectory = dataset.demos[0].trajectories[0]
    assert trajectory.values.shape == (11, 2)
    np.testing.assert_allclose(trajectory.values, motion(102.0 + np.arange(11) / 10), atol=2e-4)  # linear between 50 Hz samples


def test_imported_bag_trains_and_predicts(tmp_path):
    source = recording(Bag(tmp_path / "rec.bag", "ros1"), starts=(100.0, 110.0, 120.0))
    out = tmp_path / "out"
    assert main(["import", "rosbag", str(source), "--image", IMAGE, "--split-on", "3s", "--out", str(out), "--quiet"]) == 0
    assert main(["train", str(out), "--out", str(tmp_path / "run"), "--steps", "2", "--quiet", "--set", "train.pixels_per_scene=32"]) == 0
    assert main(["predict", str(tmp_path / "run"), "--scene", str(out / "rec_001/scene.png"), "--out", str(tmp_path / "p.csv"), "--set", "tto.steps=2", "--force"]) == 0
    assert (tmp_path / "p.csv").read_text().splitlines()[0].endswith("t,shoulder,elbow")


def _bad(path, case: str):
    bag = Bag(path, "ros2")
    for k in range(5):
        names = ["shoulder", "wrist"] if case == "joint set" and k == 3 else JOINTS
        stamp = 100 + (0 if case == "duplicate" and k == 2 else k) * 0.1 + (0.1 if case == "duplicate" and k == 2 else 0)
        bag.joints(100 + k * 0.1, stamp, names, [k, k])
    if case == "encoding":
        bag.image(100.0, np.zeros((4, 4), np.uint16), encoding="16UC1")
    elif case != "no image":
        bag.image(100.0, np.zeros((4, 4, 3), np.uint8))
    return bag.close()


@pytest.mark.parametrize(
    ("case", "config", "message"),
    [
        ("joint set", RosbagImportConfig(image=IMAGE), "/joint_states: the joint set changes at 100.300 s: ['shoulder', 'wrist']"),
        ("duplicate", RosbagImportConfig(image=IMAGE), "/joint_states: has a duplicated time stamp at row 2"),
        ("encoding", RosbagImportConfig(image=IMAGE), "image encoding '16UC1' is not supported for a scene"),
        ("no image", RosbagImportConfig(image=IMAGE), f"has no topic '{IMAGE}'; available: /joint_states (sensor_msgs/msg/JointState)"),
        ("fine", RosbagImportConfig(image=IMAGE, joints="/robot/joints"), "has no topic '/robot/joints'; available: /camera/color/image_raw (sensor_msgs/msg/Image), /joint_states"),
        ("fine", RosbagImportConfig(image="/joint_states"), "topic /joint_states carries sensor_msgs/msg/JointState, expected sensor_msgs/msg/Image or"),
        ("fine", RosbagImportConfig(image=IMAGE, joint_names="shoulder,hip"), "has no joint(s) ['hip']; its messages name ['shoulder', 'elbow']"),
    ],
)
def test_bad_bags_are_refused_naming_bag_and_topic(tmp_path, case, config, message):
    source = _bad(tmp_path / "rec", case)
    with pytest.raises(Exception) as caught:
        import_rosbag([source], tmp_path / "out", config, progress=False)
    assert message in str(caught.value) and str(source) in str(caught.value)
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".out*"))


def test_not_a_bag(tmp_path, capsys):
    (tmp_path / "x.bag").write_text("nothing")
    assert main(["import", "rosbag", str(tmp_path / "x.bag"), "--image", IMAGE, "--out", str(tmp_path / "o")]) == 2
    assert "not a readable ROS bag" in capsys.readouterr().err


def _depth_bag(path, with_info: bool = True, kind: str = "ros2"):
    """A bag of ``kind``: joint states; a camera 0.5 m above a table (z = 0) with a 10 cm box on it, its optical frame
    posed by /tf_static (world -> camera_link) and /tf (camera_link -> camera_optical, 180 degrees about x);
    32FC1 depth images and camera info."""
    bag = Bag(path, kind)
    types = bag.store.types
    width, height, f, cx, cy = 40, 30, 30.0, 19.5, 14.5
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    depth = np.full((height, width), 0.5, np.float32)
    on_box = (np.abs(0.4 * (u - cx) / f) < 0.05) & (np.abs(0.4 * (v - cy) / f) < 0.05)
    depth[on_box] = 0.4

    def transform(parent, child, stamp, translation, rotation):
        return types["geometry_msgs/msg/TransformStamped"](
            header=bag.header(stamp),
            child_frame_id=child,
            transform=types["geometry_msgs/msg/Transform"](translation=types["geometry_msgs/msg/Vector3"](x=translation[0], y=translation[1], z=translation[2]), rotation=types["geometry_msgs/msg/Quaternion"](x=rotation[0], y=rotation[1], z=rotation[2], w=rotation[3])),
        )

    static = transform("world", "camera_link", 0.0, (0.0, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0))
    static.header.frame_id = "world"
    bag.write("/tf_static", "tf2_msgs/msg/TFMessage", 99.0, types["tf2_msgs/msg/TFMessage"](transforms=[static]))
    for k in range(11):
        t = 100 + k * 0.1
        bag.joints(t, t, JOINTS, motion(t))
        optical = transform("camera_link", "camera_optical", t, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
        optical.header.frame_id = "camera_link"
        bag.write("/tf", "tf2_msgs/msg/TFMessage", t, types["tf2_msgs/msg/TFMessage"](transforms=[optical]))
    data = depth.view(np.uint8).reshape(-1)
    header = bag.header(100.0)
    header.frame_id = "camera_optical"
    image = types["sensor_msgs/msg/Image"](header=header, height=height, width=width, encoding="32FC1", is_bigendian=0, step=width * 4, data=data)
    bag.write("/camera/depth", "sensor_msgs/msg/Image", 100.0, image)
    if with_info:
        matrices = {"d": np.zeros(5), "k": np.array([f, 0, cx, 0, f, cy, 0, 0, 1.0]), "r": np.eye(3).reshape(-1), "p": np.zeros(12)}
        info = types["sensor_msgs/msg/CameraInfo"](
            header=header, height=height, width=width, distortion_model="plumb_bob", binning_x=0, binning_y=0,
            roi=types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
            **{(k.upper() if kind == "ros1" else k): v for k, v in matrices.items()},  # ROS 1 spells them D, K, R, P
        )
        bag.write("/camera/camera_info", "sensor_msgs/msg/CameraInfo", 100.0, info)
    return bag.close()


@pytest.mark.parametrize("kind", ["ros2", "ros1"])
def test_depth_topics_become_a_fused_surface_like_nfmp_fuse(tmp_path, kind):
    pytest.importorskip("skimage")
    pytest.importorskip("point_cloud_utils")
    source = _depth_bag(tmp_path / ("scan.bag" if kind == "ros1" else "scan"), kind=kind)
    out = tmp_path / "out"
    bounds = ["-0.2", "-0.15", "-0.03", "0.2", "0.15", "0.15"]
    assert main(["import", "rosbag", str(source), "--depth", "/camera/depth", "--camera-info", "/camera/camera_info", "--bounds", *bounds, "--out", str(out), "--quiet"]) == 0
    dataset = load_dataset(out)
    assert dataset.scene_modality == "sdf" and len(dataset) == 1
    vertices = dataset.demos[0].scene.mesh.vertices
    assert abs(vertices[:, 2].min()) < 0.006 and abs(vertices[:, 2].max() - 0.1) < 0.006  # the table and the box top
    assert main(["fuse", str(out / "scan/views"), "--out", str(tmp_path / "again")]) == 0
    again = np.load(tmp_path / "again/sdf.npz")
    np.testing.assert_array_equal(again["points"], dataset.demos[0].scene.points)


def test_depth_without_camera_info_is_refused(tmp_path, capsys):
    source = _depth_bag(tmp_path / "scan", with_info=False)
    assert main(["import", "rosbag", str(source), "--depth", "/camera/depth", "--bounds", "0", "0", "0", "1", "1", "1", "--out", str(tmp_path / "o")]) == 2
    assert "depth without camera info: every --depth needs a --camera-info topic" in capsys.readouterr().err
    assert main(["import", "rosbag", str(source), "--depth", "/camera/depth", "--camera-info", "/camera/camera_info", "--bounds", "0", "0", "0", "1", "1", "1", "--out", str(tmp_path / "o")]) == 2
    assert "has no topic '/camera/camera_info'; available:" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_compressed_image_scene(tmp_path):
    import io

    from PIL import Image

    bag = Bag(tmp_path / "rec.bag", "ros1")
    for k in range(5):
        bag.joints(100 + k * 0.1, 100 + k * 0.1, JOINTS, [k, -k])
    picture = np.arange(8 * 6 * 3, dtype=np.uint8).reshape(8, 6, 3)
    encoded = io.BytesIO()
    Image.fromarray(picture).save(encoded, format="PNG")
    message = bag.store.types["sensor_msgs/msg/CompressedImage"](header=bag.header(100.0), format="png", data=np.frombuffer(encoded.getvalue(), np.uint8))
    bag.write("/camera/compressed", "sensor_msgs/msg/CompressedImage", 100.0, message)
    import_rosbag([bag.close()], tmp_path / "out", RosbagImportConfig(image="/camera/compressed", units="deg"), progress=False)
    dataset = load_dataset(tmp_path / "out")
    np.testing.assert_array_equal(dataset.demos[0].scene, picture)
    np.testing.assert_allclose(dataset.demos[0].trajectories[0].values[:, 0], np.radians(np.arange(5)))
