"""The ``sdf`` scene modality: its files and their validation, depth fusion against an exact signed distance, and a
field trained on spheres (volume of its meshes, test-time optimisation of a known mixture, export)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from nfmp.cli import main
from nfmp.config import preset, with_overrides
from nfmp.data import load_dataset, write_dataset
from nfmp.data.synthetic import SURFACE_BOUNDS, grid_points, sphere, surface_dataset, surface_scene
from nfmp.errors import ConfigError, DatasetError
from nfmp.metrics import joint_error
from nfmp.predict import decode_motion, load_run, render_scenes
from nfmp.tto import test_time_optimise as optimise_scenes
from nfmp.motions import best_trajectories
from nfmp.codecs import SurfaceSamples
from nfmp.scenes import scene_modality
from nfmp.codecs.depth import DepthView, PinholeCamera, read_cameras, read_depth, write_cameras, write_depth
from nfmp.codecs.fusion import FusionConfig, fuse_scene, signed_distance_samples
from nfmp.codecs.mesh import SurfaceMesh, chamfer_distance, read_mesh
from nfmp.scenes.sdf import BoxFrame
from nfmp.train import train

DEG = 180.0 / np.pi
SURFACE_CONFIG = with_overrides(preset("demo"), ["train.steps=600", "train.pixels_per_scene=1024", "model.scene.name=sdf"])
SPHERES = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
"""Three training spheres (task parameters x, y): a triangle, so that every mixture of them is a different sphere."""

# A box standing on a table, seen by the eight cameras of the tilted-box task's layout.
BOX_LOW, BOX_HIGH, TABLE_Z = np.array([0.70, -0.10, 0.75]), np.array([0.86, 0.10, 0.85]), 0.75
FUSION_BOUNDS = np.array([[0.64, -0.16, 0.72], [0.92, 0.16, 0.91]])


def _box_mesh(low, high) -> SurfaceMesh:
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])], dtype=np.float64)
    faces = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    return SurfaceMesh(corners, np.array(faces, dtype=np.int64))


def _exact_distance(points: np.ndarray) -> np.ndarray:
    """Signed distance to the union of the box and the table below ``TABLE_Z``."""
    centre, half = (BOX_LOW + BOX_HIGH) / 2, (BOX_HIGH - BOX_LOW) / 2
    q = np.abs(points - centre) - half
    box = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    return np.minimum(box, points[:, 2] - TABLE_Z)


def _rendered_views() -> list[DepthView]:
    """Depth images of the box and table by ray casting (point-cloud-utils), eight cameras around the far side."""
    import point_cloud_utils as pcu

    box, table = _box_mesh(BOX_LOW, BOX_HIGH), _box_mesh([0.3, -0.5, 0.6], [1.3, 0.5, TABLE_Z])
    vertices, faces = np.concatenate([box.vertices, table.vertices]), np.concatenate([box.faces, table.faces + 8]).astype(np.int32)
    caster = pcu.RayMeshIntersector(vertices, faces)
    target = (BOX_LOW + BOX_HIGH) / 2
    views = []
    for azimuth, elevation, distance in [(a, 35, 0.55) for a in (120, 160, 200, 240)] + [(a, 65, 0.5) for a in (90, 150, 210, 270)]:
        a, e = np.radians(azimuth), np.radians(elevation)
        camera = PinholeCamera.looking_at(target + distance * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)]), target, 320, 240, 58)
        directions = camera.rays().reshape(-1, 3) @ camera.camera_to_world[:3, :3].T
        length = np.linalg.norm(directions, axis=1)
        origins = np.repeat(camera.camera_to_world[None, :3, 3], len(directions), axis=0)
        face, _, ray_length = caster.intersect_rays(origins, directions / length[:, None])
        views.append(DepthView(np.where(face >= 0, ray_length / length, 0.0).reshape(240, 320).astype(np.float32), camera))
    return views


@pytest.fixture(scope="module")
def views():
    return _rendered_views()


def train_spheres(run_dir, seed: int = 0):
    """The surface field of these tests (three spheres, :data:`SURFACE_CONFIG`) trained with ``seed``, loaded."""
    config = SURFACE_CONFIG.replace(train=dataclasses.replace(SURFACE_CONFIG.train, seed=seed))
    train(surface_dataset(SPHERES), config, run_dir, show_progress=False)
    return load_run(run_dir)


def volume_errors(run) -> tuple[np.ndarray, float]:
    """Volume of each training sphere's decoded mesh over the true volume ``(3,)``, and the largest distance (m)
    between a mesh's vertex mean and the true centre."""
    meshes = render_scenes(run, run.model.embeddings.detach())
    exact = np.array([4 / 3 * np.pi * sphere(x, y)[1] ** 3 for x, y in SPHERES])
    centres = np.array([mesh.vertices.mean(axis=0) for mesh in meshes])
    return np.array([mesh.volume() for mesh in meshes]) / exact, float(np.abs(centres - np.array([sphere(x, y)[0] for x, y in SPHERES])).max())


MIXTURES = torch.tensor([[0.5, 0.5, 0.0], [0.5, 0.3, 0.2]])


def mixture_errors(run) -> tuple[np.ndarray, np.ndarray]:
    """TTO of scenes made from :data:`MIXTURES` of the training embeddings: the field itself at each mixture (as the
    RGB test renders its image), sampled near that mixture's mesh and uniformly in the box. Returns the weights TTO
    finds ``(2, 3)`` and the joint error (deg) of their motion to the mixture's ``(2,)``."""
    model, modality = run.model, run.modality
    targets = MIXTURES @ model.embeddings.detach()
    frame = BoxFrame.of(SURFACE_BOUNDS)
    scenes = []
    for index, mesh in enumerate(render_scenes(run, targets)):

        def field_distance(points, code=targets[index]):
            with torch.no_grad():
                values = model.scene(frame.to_field(points).unsqueeze(0), code.unsqueeze(0))[0]
            return values[0, :, 0].numpy() * modality.truncation

        config = FusionConfig(near_samples=6000, uniform_samples=2000, seed=100 + index)
        scenes.append(signed_distance_samples(field_distance, mesh, SURFACE_BOUNDS, config))
    result = optimise_scenes(model, scenes, dataclasses.replace(run.config.tto, steps=200))
    expected = best_trajectories(decode_motion(model, targets, 100)[0])
    found = best_trajectories(decode_motion(model, result.embeddings, 100)[0])
    return result.weights, joint_error(found, expected) * DEG


@pytest.fixture(scope="module")
def surface_run(tmp_path_factory):
    return train_spheres(tmp_path_factory.mktemp("runs") / "spheres")


def test_sdf_files_round_trip_exactly_with_their_mesh(tmp_path):
    modality = scene_modality("sdf")
    scene = surface_scene(0.3, 0.7, near=500, uniform=100)
    modality.write(scene, tmp_path / modality.file_name)
    again = modality.read(tmp_path / modality.file_name)
    for name in ("points", "distances", "bounds"):
        assert np.array_equal(getattr(again, name), getattr(scene, name)) and getattr(again, name).dtype == getattr(scene, name).dtype
    assert np.allclose(again.mesh.vertices, scene.mesh.vertices) and np.array_equal(again.mesh.faces, scene.mesh.faces)
    assert modality.content_digest(again) == modality.content_digest(scene)
    dataset = surface_dataset(grid_points(2), near=300, uniform=100)
    write_dataset(dataset, tmp_path / "data")
    loaded = load_dataset(tmp_path / "data")
    assert loaded.scene_modality == "sdf" and (tmp_path / "data" / "demo_000" / "mesh.ply").is_file()
    assert all(np.array_equal(a.scene.distances, b.scene.distances) for a, b in zip(loaded.demos, dataset.demos))


def test_sdf_validation_says_which_file_and_what_is_wrong(tmp_path):
    modality = scene_modality("sdf")
    scene = surface_scene(0.5, 0.5, near=200, uniform=50)
    path = tmp_path / "sdf.npz"
    np.savez(path, points=scene.points, bounds=scene.bounds)
    with pytest.raises(DatasetError, match=r"missing array\(s\) \['distances'\]") as info:
        modality.read(path)
    assert str(path) in str(info.value)
    distances = scene.distances.copy()
    distances[7] = np.nan
    np.savez(path, points=scene.points, distances=distances, bounds=scene.bounds)
    with pytest.raises(DatasetError, match=r"NaN or infinite distances at sample\(s\) \[7\]"):
        modality.read(path)
    np.savez(path, points=scene.points, distances=scene.distances[:-1], bounds=scene.bounds)
    with pytest.raises(DatasetError, match="one per point"):
        modality.read(path)
    outside = scene.points.copy()
    outside[3] = [0.0, 0.0, 0.5]
    np.savez(path, points=outside, distances=scene.distances, bounds=scene.bounds)
    with pytest.raises(DatasetError, match="1 point.s. lie outside the scene box"):
        modality.read(path)
    np.savez(path, points=np.array([object()] * 3), distances=scene.distances, bounds=scene.bounds)
    with pytest.raises(DatasetError, match="not a readable .npz"):  # object arrays need pickle, which is never used
        modality.read(path)
    path.write_bytes(b"not an archive")
    with pytest.raises(DatasetError, match="not a readable .npz"):
        modality.read(path)
    with pytest.raises(DatasetError, match="trained in"):
        modality.check_compatible([dataclasses.replace(scene, bounds=scene.bounds * 2)], scene.bounds.tolist(), "scenes")


def test_the_bank_normalises_the_box_and_truncates_distances():
    modality = scene_modality("sdf", with_overrides(SURFACE_CONFIG, ["model.scene.truncation=0.02"]).model.scene)
    scene = surface_scene(0.0, 0.0, near=400, uniform=400)
    coords, values = modality.bank([scene]).everything(0)
    assert coords.shape == (1, 800, 3) and values.shape == (1, 800, 1)
    np.testing.assert_allclose(coords[0].numpy(), scene.points / 0.3, atol=1e-6)  # the box is 0.3 m wide, centred at 0
    np.testing.assert_allclose(values[0, :, 0].numpy(), np.clip(scene.distances, -0.02, 0.02) / 0.02, atol=1e-6)
    clamped = scene_modality("sdf", with_overrides(SURFACE_CONFIG, ["model.scene.loss=clamped-l1"]).model.scene)
    predicted, target = torch.tensor([[[3.0], [-0.5]]]), torch.tensor([[[1.0], [0.0]]])
    assert float(clamped.loss(predicted, target)[0]) == pytest.approx(0.25)  # |1 - 1| and |-0.5 - 0|, averaged
    with pytest.raises(ConfigError, match="model.scene: loss must be one of"):
        with_overrides(SURFACE_CONFIG, ["model.scene.loss=huber"])


def test_fused_depth_of_a_known_box_gives_its_exact_signed_distance(views):
    scene = fuse_scene(views, FUSION_BOUNDS)
    exact = _exact_distance(scene.points.astype(np.float64))
    error = np.abs(scene.distances - exact)
    # measured: median 0.19 mm, 95th percentile 5.2 mm (the box face at +x, which no camera sees, sets the tail)
    assert np.median(error) < 0.001 and np.percentile(error, 95) < 0.008, (np.median(error), np.percentile(error, 95))
    away = np.abs(exact) > 0.01
    assert (np.sign(scene.distances[away]) == np.sign(exact[away])).mean() > 0.98
    # the fused mesh lies on the box's top face and on the table, not inside the box
    inside = _exact_distance(scene.mesh.vertices) < -0.004
    assert inside.mean() < 0.01


def test_depth_files_and_camera_files(views, tmp_path):
    depth = views[0].depth
    write_depth(depth, tmp_path / "d.png")
    assert np.abs(read_depth(tmp_path / "d.png") - depth).max() <= 0.0005 + 1e-6  # millimetres, rounded
    write_depth(depth, tmp_path / "d.npy")
    assert np.array_equal(read_depth(tmp_path / "d.npy"), depth)
    cameras = write_cameras(views[:2], FUSION_BOUNDS, tmp_path / "scan")
    again, bounds = read_cameras(cameras)
    assert np.array_equal(bounds, FUSION_BOUNDS) and np.allclose(again[1].camera.camera_to_world, views[1].camera.camera_to_world)
    spec = json.loads(cameras.read_text())
    spec["cameras"][1]["camera_to_world"][0][0] = 2.0
    cameras.write_text(json.dumps(spec))
    with pytest.raises(DatasetError, match=r"cameras\[1\].*rigid transform"):
        read_cameras(cameras)
    (tmp_path / "scan" / "view_0.png").unlink()
    with pytest.raises(DatasetError, match="view_0.png: depth image does not exist"):
        read_cameras(cameras)


def test_fuse_command_writes_a_scene_the_modality_reads(views, tmp_path, capsys):
    write_cameras(views, FUSION_BOUNDS, tmp_path / "scan")
    assert main(["fuse", str(tmp_path / "scan"), "--out", str(tmp_path / "scene"), "--samples", "3000", "1000"]) == 0
    assert "fused 8 depth images" in capsys.readouterr().out
    scene = scene_modality("sdf").read(tmp_path / "scene" / "sdf.npz")
    assert len(scene.points) == 4000 and np.array_equal(scene.bounds, FUSION_BOUNDS)
    written = read_mesh(tmp_path / "scene" / "mesh.ply")
    assert np.allclose(written.vertices, scene.mesh.vertices) and len(written.faces) > 10000
    assert main(["fuse", str(tmp_path / "scan"), "--out", str(tmp_path / "bad"), "--bounds", "0", "0", "0", "0", "1", "1"]) == 2
    assert "every low must be below its high" in capsys.readouterr().err
    spec = json.loads((tmp_path / "scan" / "cameras.json").read_text())
    del spec["bounds"]  # a camera file without the box: --bounds gives it (it was demanded from the file first)
    (tmp_path / "scan" / "cameras.json").write_text(json.dumps(spec))
    assert main(["fuse", str(tmp_path / "scan"), "--out", str(tmp_path / "none"), "--samples", "3000", "1000"]) == 2
    assert "gives no fusion bounds" in capsys.readouterr().err and not (tmp_path / "none").exists()
    box = [str(v) for v in np.asarray(FUSION_BOUNDS).ravel()]
    assert main(["fuse", str(tmp_path / "scan"), "--out", str(tmp_path / "boxed"), "--samples", "3000", "1000", "--bounds", *box]) == 0
    assert np.array_equal(scene_modality("sdf").read(tmp_path / "boxed" / "sdf.npz").bounds, FUSION_BOUNDS)


def test_meshes_of_a_trained_surface_field_have_the_right_volume(surface_run):
    ratio, centre_error = volume_errors(surface_run)
    assert np.all(np.abs(ratio - 1) < 0.15), ratio  # measured 0.94-1.10 (seeds 0-2, 1 and 2 threads)
    assert centre_error < 0.006  # m; measured 2.9-3.4 mm


def test_tto_recovers_a_surface_made_from_a_known_mixture(surface_run):
    weights, motion_error = mixture_errors(surface_run)
    assert np.abs(weights - MIXTURES.numpy()).max() < 0.03, weights  # measured <= 0.006 (seeds 0-2)
    assert (motion_error < 0.5).all(), motion_error  # degrees; measured 0.02-0.13
    assert np.allclose(weights.sum(axis=1), 1.0, atol=1e-5)


def test_reconstruct_exports_meshes_and_pictures(surface_run, tmp_path, capsys):
    out = tmp_path / "recon"
    assert main(["reconstruct", str(surface_run.path.parent), "--out", str(out), "--between", "0", "2", "--frames", "3"]) == 0
    assert "3 scenes and 3 interpolation_<k> scenes" in capsys.readouterr().out
    first, middle = read_mesh(out / "demo_000.ply"), read_mesh(out / "interpolation_1.ply")
    assert not first.empty and chamfer_distance(read_mesh(out / "interpolation_0.ply"), first) < 1e-3
    assert middle.volume() > 1.3 * first.volume()  # halfway to the larger sphere
    assert (out / "training.png").is_file() and (out / "interpolation.png").is_file()


def test_a_surface_scene_must_be_surface_samples():
    with pytest.raises(DatasetError, match="must be SurfaceSamples"):
        scene_modality("sdf").validate(np.zeros((4, 3)), "scene")
    scene = SurfaceSamples(np.zeros((2, 3), np.float32), np.zeros(2, np.float32), np.array([[0.0, 0, 0], [0, 1, 1]]))
    with pytest.raises(DatasetError, match="every low below its high"):
        scene_modality("sdf").validate(scene, "scene")


def test_predict_reads_surface_scene_files(surface_run, tmp_path, capsys):
    modality = scene_modality("sdf")
    (tmp_path / "scene").mkdir()
    modality.write(surface_scene(0.4, 0.3, near=3000, uniform=1000, seed=9), tmp_path / "scene" / modality.file_name)
    out = tmp_path / "motion.csv"
    assert main(["predict", str(surface_run.path.parent), "--scene", str(tmp_path / "scene" / "sdf.npz"), "--out", str(out)]) == 0
    assert "scene reconstruction MSE" in capsys.readouterr().out
    assert len(out.read_text().splitlines()) == 1 + 100
    moved = tmp_path / "moved.npz"
    scene = surface_scene(0.4, 0.3, near=300, uniform=100)
    np.savez(moved, points=scene.points, distances=scene.distances, bounds=scene.bounds * 1.1)
    assert main(["predict", str(surface_run.path.parent), "--scene", str(moved), "--out", str(tmp_path / "m2.csv")]) == 2
    assert "the model was trained in" in capsys.readouterr().err
