"""``nfmp generate --perturb``: the options are checked before any scene is built, the draws are reproducible and
do what their documented unit says, the physics stays that of the clean scene."""

import pytest

pybullet = pytest.importorskip("pybullet")

import numpy as np  # noqa: E402

from nfmp.cli import main  # noqa: E402
from nfmp.errors import ConfigError  # noqa: E402
from nfmp.sim.depth_render import depth_edges, render_depth  # noqa: E402
from nfmp.sim.execute import execute_trajectories  # noqa: E402
from nfmp.sim.generate import generate_dataset  # noqa: E402
from nfmp.sim.perturb import REALISTIC, Perturbations, light_colour, perturbed_pose, pose_jitter  # noqa: E402


def test_realistic_levels_and_their_doubling():
    realistic = Perturbations.parse("realistic", "rgb")
    assert realistic.levels() == {"light": 0.3, "camera": 5.0, "noise": 3.0, "jpeg": 85, "clutter": 2}
    assert Perturbations.parse("realistic", "sdf").levels() == REALISTIC["sdf"] == {"depth-noise": 3.0, "depth-edge": 0.05}
    assert Perturbations.parse("realistic,noise=6", "rgb").noise == 6.0
    twice = realistic.scaled(2.0)
    assert twice.levels() == {"light": 0.6, "camera": 10.0, "noise": 6.0, "jpeg": 70, "clutter": 4}
    assert realistic.scaled(0.5).levels() == {"light": 0.15, "camera": 2.5, "noise": 1.5, "jpeg": 92, "clutter": 1}
    assert realistic.to_dict()["camera"] == {"level": 5.0, "unit": "mm"}
    assert not Perturbations().active


@pytest.mark.parametrize(
    "text, message",
    [
        ("fog=1", "unknown perturbation 'fog'"),
        ("light=2", "light=2 is outside its range; give 0 to 0.9 relative"),
        ("jpeg=101", "jpeg=101 is outside its range"),
        ("clutter=1.5", "give a whole number 0 to 8 objects"),
        ("noise=abc", "noise='abc' is not a number"),
        ("noise", "expected NAME=LEVEL"),
        ("noise=1,noise=2", "noise is given twice"),
        ("noise=1,realistic", "'realistic' comes first"),
        ("camera=nan", "camera=nan is outside its range"),
    ],
)
def test_bad_levels_are_refused_naming_the_option(text, message):
    with pytest.raises(ConfigError, match="--perturb") as err:
        Perturbations.parse(text, "rgb")
    assert message in str(err.value)


@pytest.mark.parametrize(
    "task, text, refused",
    [("peg-in-hole", "depth-pose=3", "depth-pose"), ("tilted-box", "light=0.3,noise=2", "light, noise"), ("peg-in-hole", "fog=1", "fog")],
)
def test_generate_refuses_before_any_scene_is_built(tmp_path, capsys, task, text, refused):
    out = tmp_path / "d"
    assert main(["generate", task, "--grid", "2", "--out", str(out), "--perturb", text]) == 2
    error = capsys.readouterr().err
    assert error.startswith("error: --perturb") and refused in error and "Traceback" not in error
    assert not out.exists()


def test_depth_noise_is_given_once(tilted):
    with pytest.raises(ConfigError, match="--depth-noise both"):
        generate_dataset("tilted-box", grid=None, random=1, depth_noise_mm=1.0, perturbations=Perturbations.of({"depth-noise": 2.0}), world=tilted[1])


@pytest.fixture(scope="module")
def peg_sets(peg):
    """The same four random peg-in-hole scenes clean, realistic and realistic again (64-pixel images)."""
    world = peg[1]
    clean = generate_dataset("peg-in-hole", grid=None, random=4, seed=5, image_size=64, world=world)
    realistic = generate_dataset("peg-in-hole", grid=None, random=4, seed=5, image_size=64, world=world, perturbations=Perturbations.parse("realistic", "rgb"))
    again = generate_dataset("peg-in-hole", grid=None, random=4, seed=5, image_size=64, world=world, perturbations=Perturbations.parse("realistic", "rgb"))
    return clean, realistic, again


def test_perturbed_sets_are_the_clean_scenes_reproduced_and_recorded(peg_sets):
    clean, realistic, again = peg_sets
    assert [d.task_parameters for d in realistic.demos] == [d.task_parameters for d in clean.demos]
    for a, b in zip(realistic.demos, again.demos):
        assert np.array_equal(a.scene, b.scene)
    assert realistic.metadata["perturbed_scenes"] == again.metadata["perturbed_scenes"]
    assert realistic.metadata["perturbations"]["jpeg"] == {"level": 85, "unit": "quality"}
    assert "perturbations" not in clean.metadata and "distractor_objects" not in clean.metadata
    drawn = realistic.metadata["perturbed_scenes"]["demo_000"]
    assert 0.7 <= drawn["light_gain"] <= 1.3 and drawn["light_turn_deg"] <= 20 and 5000 <= drawn["temperature_k"] <= 8000
    assert np.linalg.norm(drawn["camera_shift_mm"]) <= 5 and drawn["camera_turn_deg"] <= 0.5
    # the expert motions are the clean scenes' (the physics is unchanged) and succeed among the clutter
    for a, b in zip(realistic.demos, clean.demos):
        assert np.allclose(a.trajectories[0].values, b.trajectories[0].values, atol=1e-6)
    clutter = realistic.metadata["distractor_objects"]
    assert all(len(objects) == 2 for objects in clutter.values())
    assert execute_trajectories("peg-in-hole", realistic).success_rate == 1.0
    differs = [np.abs(a.scene.astype(int) - b.scene.astype(int)).mean() for a, b in zip(realistic.demos, clean.demos)]
    assert min(differs) > 2, differs


def test_noise_and_light_do_what_their_units_say(peg):
    world = peg[1]
    clean = generate_dataset("peg-in-hole", grid=None, random=2, seed=1, image_size=64, world=world)
    noisy = generate_dataset("peg-in-hole", grid=None, random=2, seed=1, image_size=64, world=world, perturbations=Perturbations.of({"noise": 6}))
    difference = np.stack([n.scene.astype(float) - c.scene for n, c in zip(noisy.demos, clean.demos)])
    unclipped = (np.stack([c.scene for c in clean.demos]) > 20) & (np.stack([c.scene for c in clean.demos]) < 235)
    assert np.std(difference[unclipped]) == pytest.approx(6.0, rel=0.05)
    lit = generate_dataset("peg-in-hole", grid=None, random=8, seed=1, image_size=32, world=world, perturbations=Perturbations.of({"light": 0.3}))
    gains = [lit.metadata["perturbed_scenes"][d.name]["light_gain"] for d in lit.demos]
    brightness = [d.scene.mean() for d in lit.demos]
    assert np.corrcoef(gains, brightness)[0, 1] > 0.9  # a brighter light, a brighter image
    assert np.allclose(light_colour(6500.0), 1.0) and light_colour(3000.0)[2] < 0.5 < light_colour(3000.0)[0]


def test_clutter_stands_away_from_the_motion_on_the_wall_task(walls):
    world = walls[1]
    dataset = generate_dataset("wall-avoidance", grid=None, random=2, seed=2, image_size=32, world=world, perturbations=Perturbations.of({"clutter": 3, "colour": 0.2}))
    assert execute_trajectories("wall-avoidance", dataset, world=world).success_rate == 1.0
    for demo in dataset.demos:
        objects = dataset.metadata["distractor_objects"][demo.name]
        assert len(objects) == 3 and all(np.hypot(o["x"], o["y"]) > 0.35 for o in objects)


def test_depth_edges_and_pose_error(tilted):
    depth = np.full((6, 6), 1.0)
    depth[2:4, 2:4] = 0.9  # a 10 cm step: the square's rim and the pixels around it are edges
    depth[0, 0] = 0.0
    edges = depth_edges(depth)
    assert edges[2:4, 2:4].all() and edges[1, 2] and not edges[5, 5] and not edges[0, 0] and edges[0, 1]
    task, world = tilted
    task.build(world, {"yaw": 0.0, "gap": 2.0})
    camera = task.depth_cameras()[5]
    clean = render_depth(world.client, camera)
    dropped = render_depth(world.client, camera, rng=np.random.default_rng(0), edge_dropout=0.5)
    on_edge = depth_edges(clean)
    assert on_edge.sum() > 100 and (dropped[~on_edge] == clean[~on_edge]).all()
    assert (dropped[on_edge] == 0).mean() == pytest.approx(0.5, abs=0.08)
    shift, turn = pose_jitter(np.random.default_rng(0), 5.0)
    pose = perturbed_pose(camera.camera_to_world, shift, turn)
    assert 0 < 1000 * np.linalg.norm(pose[:3, 3] - camera.camera_to_world[:3, 3]) <= 5
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3)) and 0 < np.degrees(np.linalg.norm(turn)) <= 0.5
