import pytest

pybullet = pytest.importorskip("pybullet")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402

from nfmp.data import load_dataset  # noqa: E402
from nfmp.errors import ConfigError, NfmpError  # noqa: E402
from nfmp.sim.commands import register  # noqa: E402
from nfmp.sim.execute import execute_trajectories  # noqa: E402
from nfmp.sim.generate import generate_dataset  # noqa: E402
from nfmp.sim.tasks import get_task  # noqa: E402


def _cli(*argv):
    parser = argparse.ArgumentParser(prog="nfmp")
    register(parser.add_subparsers(required=True))
    args = parser.parse_args([str(a) for a in argv])
    return args.func(args)


@pytest.fixture(scope="module")
def peg_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("peg2")
    assert _cli("generate", "peg-in-hole", "--grid", 2, "--out", out, "--image-size", 32) == 0
    return out


def test_generated_dataset_round_trips(peg_dir):
    dataset = load_dataset(peg_dir)
    assert dataset.metadata["camera"]["supersampling"] == 4
    assert dataset.task == "peg-in-hole" and len(dataset) == 4
    assert dataset.scenes().shape == (4, 32, 32, 3)
    assert dataset.trajectories(100).shape == (4, 100, 6)
    assert dataset.units == "rad" and dataset.joint_names[0] == "shoulder_pan_joint"
    assert dataset.task_parameter_bounds == {"x": (0.55, 0.85), "y": (-0.2, 0.2)}
    assert dataset.task_parameter_matrix().tolist() == [[0.55, -0.2], [0.55, 0.2], [0.85, -0.2], [0.85, 0.2]]
    assert dataset.metadata["grid"] == 2 and dataset.metadata["camera"]["image_size"] == 32
    assert "pybullet" in dataset.metadata["versions"]


def test_random_scenes_are_seeded_and_inside_bounds(walls):
    task, world = walls
    first = generate_dataset("wall-avoidance", grid=None, random=2, seed=7, image_size=16, world=world)
    again = task.sample(2, 7)
    assert [d.task_parameters for d in first.demos] == again
    for parameters in again:
        task.validate(parameters)


def test_execute_cli_with_npy_and_json(peg_dir, tmp_path, capsys):
    dataset = load_dataset(peg_dir)
    wrong = dataset.trajectories(100)[::-1].copy()  # every scene gets another scene's expert
    np.save(tmp_path / "wrong.npy", wrong)
    assert _cli("execute", "peg-in-hole", "--data", peg_dir, "--trajectories", tmp_path / "wrong.npy", "--json", tmp_path / "r.json") == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["num_scenes"] == 4 and report["success_rate"] == 0.0
    assert all(scene["reasons"] for scene in report["scenes"])
    (tmp_path / "own.json").write_text(json.dumps({"trajectories": dataset.trajectories(50).tolist()}))
    assert _cli("execute", "peg-in-hole", "--data", peg_dir, "--trajectories", tmp_path / "own.json") == 0
    assert "success: 4/4 = 100.0 %" in capsys.readouterr().out


def test_execute_with_a_trained_run_folder(peg_dir, tmp_path, capsys):
    from nfmp.cli import main

    assert main(["train", str(peg_dir), "--out", str(tmp_path / "run"), "--method", "nearest"]) == 0
    assert main(["execute", "peg-in-hole", "--data", str(peg_dir), "--trajectories", str(tmp_path / "run")]) == 0
    assert "success: 4/4 = 100.0 %" in capsys.readouterr().out  # the nearest demo of a training scene is its own
    assert _cli("execute", "peg-in-hole", "--data", peg_dir, "--trajectories", tmp_path / "run") == 2  # the simulator's
    assert "replays trajectory files only" in capsys.readouterr().err  # own parser knows no methods


def test_execute_without_trajectories_replays_the_experts(peg, peg_dir):
    task, world = peg
    report = execute_trajectories("peg-in-hole", load_dataset(peg_dir), world=world)
    assert report.success_rate == 1.0
    json.dumps(report.to_dict())


def test_bad_inputs_are_refused_with_clear_messages(peg, peg_dir, capsys):
    task, world = peg
    with pytest.raises(ConfigError, match="unknown task 'pick'; known tasks: peg-in-hole, wall-avoidance"):
        get_task("pick")
    with pytest.raises(ConfigError, match="grid size must be an integer from 2 to 20, got 1"):
        task.grid(1)
    with pytest.raises(ConfigError, match=r"parameter x = 1.2 m is outside its bounds \[0.55, 0.85\] m"):
        task.validate({"x": 1.2, "y": 0.0})
    with pytest.raises(ConfigError, match="missing \\['y'\\]"):
        task.validate({"x": 0.7})
    with pytest.raises(ConfigError, match="got 3 trajectories for a dataset of 4 scenes"):
        execute_trajectories("peg-in-hole", load_dataset(peg_dir), np.zeros((3, 100, 6)), world=world)
    with pytest.raises(ConfigError, match="the dataset is for task 'peg-in-hole', not 'wall-avoidance'"):
        execute_trajectories("wall-avoidance", load_dataset(peg_dir))
    assert _cli("generate", "peg-in-hole", "--grid", 0, "--out", peg_dir / "never") == 2
    assert "grid size must be an integer" in capsys.readouterr().err
    assert _cli("generate", "peg-in-hole", "--grid", 2, "--supersampling", 0, "--out", peg_dir / "never") == 2
    assert "supersampling must be a whole number of rays per pixel side from 1, got 0" in capsys.readouterr().err
    assert not (peg_dir / "never").exists()
    with pytest.raises(SystemExit):
        _cli("generate", "juggling", "--out", peg_dir / "never")


def test_commands_import_without_pybullet_and_print_the_install_hint(tmp_path):
    script = (
        "import sys; sys.modules['pybullet'] = None\n"
        "import argparse, nfmp.sim.commands as c\n"
        "p = argparse.ArgumentParser(); c.register(p.add_subparsers())\n"
        f"a = p.parse_args(['generate', 'peg-in-hole', '--out', {str(tmp_path / 'x')!r}])\n"
        "sys.exit(a.func(a))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "pip install 'nfmp[sim]'" in done.stderr


def test_generate_refuses_a_folder_that_holds_something_unless_overwrite(peg_dir, tmp_path, capsys):
    before = load_dataset(peg_dir)
    assert _cli("generate", "peg-in-hole", "--grid", 2, "--out", peg_dir, "--image-size", 32) == 2
    assert "already exists and is not an empty folder" in capsys.readouterr().err
    assert [d.name for d in load_dataset(peg_dir).demos] == [d.name for d in before.demos]
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "stale_demo").mkdir()
    assert _cli("generate", "peg-in-hole", "--grid", 2, "--out", tmp_path / "old", "--image-size", 32, "--overwrite") == 0
    assert not (tmp_path / "old" / "stale_demo").exists() and len(load_dataset(tmp_path / "old")) == 4


def test_execute_refuses_motions_outside_the_ur10_limits_unless_forced(peg_dir, tmp_path, capsys):
    dataset = load_dataset(peg_dir)
    assert dataset.joint_limits["elbow_joint"] == pytest.approx((-np.pi, np.pi)) and 0.1 < dataset.max_joint_step < 0.12
    far = dataset.trajectories(100)
    far[:, :, 1] += 50.0  # shoulder lift at +50 rad
    jump = dataset.trajectories(100)
    jump[:, 40:, 0] += 3.0  # a 3 rad jump in one step
    for name, trajectories, fragment in (("far", far, "outside its limits"), ("jump", jump, "max_joint_step")):
        np.save(tmp_path / f"{name}.npy", trajectories)
        assert _cli("execute", "peg-in-hole", "--data", peg_dir, "--trajectories", tmp_path / f"{name}.npy") == 2
        err = capsys.readouterr().err
        assert fragment in err and "demo_000" in err
    assert _cli("execute", "peg-in-hole", "--data", peg_dir, "--trajectories", tmp_path / "jump.npy", "--force") == 0
    assert "warning (--force)" in capsys.readouterr().err


def test_a_sequence_moves_the_box_its_step_per_frame_inside_the_bounds(tmp_path, capsys):
    out = tmp_path / "seq"
    assert _cli("generate", "peg-in-hole", "--sequence", 4, "--step-mm", 2, "--seed", 3, "--out", out, "--image-size", 16) == 0
    dataset = load_dataset(out)
    boxes = dataset.task_parameter_matrix()
    assert [d.name for d in dataset.demos] == ["demo_000", "demo_001", "demo_002", "demo_003"]
    np.testing.assert_allclose(np.linalg.norm(np.diff(boxes, axis=0), axis=1), 0.002, atol=1e-12)
    assert dataset.metadata["sequence"] == 4 and dataset.metadata["step_mm"] == 2.0 and dataset.trajectories(100).shape == (4, 100, 6)
    assert get_task("peg-in-hole").sequence(4, 0.002, 3) == [d.task_parameters for d in dataset.demos]  # seeded
    walls = np.array([list(p.values()) for p in get_task("wall-avoidance").sequence(400, 0.01, 0)])  # a long walk stays inside
    assert (walls >= [0.05, -0.15, 0.05]).all() and (walls <= [0.26, 0.15, 0.26]).all()
    for argv, message in (
        (["--sequence", 1], "at least 2 frames, got 1"),
        (["--sequence", 3, "--step-mm", -2], "must be > 0"),
        (["--step-mm", 2], "give --sequence N too"),
    ):
        assert _cli("generate", "peg-in-hole", *argv, "--out", tmp_path / "never") == 2
        assert message in capsys.readouterr().err
    assert _cli("generate", "tilted-box", "--sequence", 3, "--out", tmp_path / "never") == 2
    assert "are not lengths in m" in capsys.readouterr().err


def test_probe_scenes_past_the_range_are_generated_recorded_and_replayed(tmp_path, capsys):
    """``--scene`` takes task parameters; past the bounds only with ``--outside-range``, which records itself and
    the expert's failures, and ``execute`` rebuilds such scenes."""
    from nfmp.assignments import number_assignments

    out = tmp_path / "probe"
    assert _cli("generate", "peg-in-hole", "--scene", "x=0.7,y=0.1", "--scene", "x=0.95,y=0.1", "--out", out, "--image-size", 32) == 2
    assert "outside its bounds" in capsys.readouterr().err and not out.exists()
    assert _cli("generate", "peg-in-hole", "--scene", "x=0.7,y=0.1", "--scene", "x=0.95,y=0.1", "--outside-range", "--out", out, "--image-size", 32) == 0
    dataset = load_dataset(out)
    assert [d.task_parameters for d in dataset.demos] == [{"x": 0.7, "y": 0.1}, {"x": 0.95, "y": 0.1}]
    assert dataset.metadata["outside_range"] is True and dataset.metadata["expert_failures"] == {}
    assert dataset.task_parameter_bounds == get_task("peg-in-hole").bounds()
    assert _cli("execute", "peg-in-hole", "--data", out) == 0
    assert "success: 2/2" in capsys.readouterr().out
    assert _cli("generate", "peg-in-hole", "--scene", "x=5,y=0", "--outside-range", "--out", tmp_path / "far", "--image-size", 32) == 2
    assert "what the simulator can build" in capsys.readouterr().err
    assert number_assignments("x=0.7, y=-0.1", "--scene") == {"x": 0.7, "y": -0.1}
    for bad in ("x=0.7,y", "x=0.7,=1", "x=seven"):
        with pytest.raises(NfmpError, match="--scene .* is not name=number"):
            number_assignments(bad, "--scene")


def test_execute_replays_every_mode_of_a_predictions_file(peg_dir, tmp_path, capsys):
    """``execute --modes all`` replays each mode of each scene of a ``predict --modes all`` JSON as ``<scene>#k``."""
    dataset = load_dataset(peg_dir)
    expert = dataset.trajectories(100)
    wrong = expert[::-1].copy()  # another scene's motion: misses this scene's slot
    scenes = [{"scene": d.name, "modes": [{"cost": 0.0, "trajectory": expert[i].tolist()}, {"cost": 1.0, "trajectory": wrong[i].tolist()}]} for i, d in enumerate(dataset.demos)]
    modes = tmp_path / "modes.json"
    modes.write_text(json.dumps({"trajectories": expert.tolist(), "scenes": scenes}))
    report = tmp_path / "report.json"
    assert _cli("execute", "peg-in-hole", "--data", peg_dir, "--trajectories", modes, "--modes", "all", "--json", report) == 0
    rows = json.loads(report.read_text())["scenes"]
    assert [r["name"] for r in rows[:2]] == [f"{dataset.demos[0].name}#0", f"{dataset.demos[0].name}#1"]
    assert all(r["success"] for r in rows[::2]) and len(rows) == 2 * len(dataset)
    assert _cli("execute", "peg-in-hole", "--data", peg_dir, "--trajectories", peg_dir, "--modes", "all") == 2
    assert "predict --modes all" in capsys.readouterr().err
    plain = tmp_path / "plain.json"
    plain.write_text(json.dumps({"trajectories": expert.tolist(), "scenes": [{"scene": d.name} for d in dataset.demos]}))
    assert _cli("execute", "peg-in-hole", "--data", peg_dir, "--trajectories", plain, "--modes", "all") == 2
    assert "no modes" in capsys.readouterr().err
