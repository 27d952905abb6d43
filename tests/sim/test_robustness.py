"""``nfmp benchmark robustness`` end to end on a tiny configuration (peg-in-hole, 2x2 grid, 2 unseen scenes, 32 px,
the nearest demo), and its refusals."""

import pytest

pytest.importorskip("pybullet")

import json  # noqa: E402

from nfmp.cli import main  # noqa: E402
from nfmp.errors import ConfigError  # noqa: E402
from nfmp.eval.robustness import RobustnessConfig, run_robustness  # noqa: E402

TINY = RobustnessConfig(
    tasks=("peg-in-hole",),
    methods=("nearest",),
    seeds=1,
    perturbations=("noise", "clutter"),
    factors=(2.0,),
    trainings=("clean", "realistic"),
    train_grid=2,
    test_scenes=2,
    image_size=32,
)


def test_robustness_benchmark_scores_every_set_and_continues(tmp_path):
    report = run_robustness(tmp_path, TINY, progress=False)
    sets = report["sets"]["peg-in-hole"]
    assert list(sets) == ["test_clean", "test_noise_x2", "test_clutter_x2", "test_realistic", "test_realistic_x2"]
    assert sets["test_noise_x2"]["perturbations"] == {"noise": {"level": 6.0, "unit": "grey levels"}}
    assert sets["test_clutter_x2"]["perturbations"]["clutter"]["level"] == 4
    for training in ("clean", "realistic"):
        scores = report["results"]["peg-in-hole"][training]["nearest"]
        assert set(scores) == set(sets) and all(0 <= s["seed_0"]["success_rate"] <= 1 for s in scores.values())
    # the nearest demo reads no image: its success is the same on every perturbed copy of the same scenes
    nearest = report["summary"]["peg-in-hole"]["clean"]["nearest"]
    assert len({round(entry["success_rate"]["mean"], 6) for entry in nearest.values()}) == 1
    table = (tmp_path / "table.md").read_text()
    assert "| noise 6 grey levels (×2) |" in table and "realistic − clean (points)" in table and (tmp_path / "robustness.png").stat().st_size > 10_000
    train = json.loads((tmp_path / "data" / "peg-in-hole" / "train_realistic" / "manifest.json").read_text())
    assert train["metadata"]["perturbations"]["light"]["level"] == 0.3
    again = run_robustness(tmp_path, TINY, progress=False)  # every set and run reused
    assert again["results"] == report["results"]
    with pytest.raises(ConfigError, match="other settings"):
        run_robustness(tmp_path, RobustnessConfig(**{**TINY.__dict__, "test_scenes": 3}), progress=False)


def test_the_multi_valued_task_is_run_with_the_implicit_motion_field_and_its_error_in_metres(tmp_path):
    config = RobustnessConfig(**{**TINY.__dict__, "tasks": ("pick-place-wall",), "perturbations": ("noise",), "trainings": ("clean",)})
    assert config.task_method("pick-place-wall", "nfmp").config.model.motion.name == "implicit"
    assert config.task_method("peg-in-hole", "nfmp").config == config.method("nfmp").config
    report = run_robustness(tmp_path, config, progress=False)
    assert report["units"] == {"pick-place-wall": "m"}
    assert "simulated success (%) and error (m) to the nearer demonstration on 2 unseen scenes" in (tmp_path / "table.md").read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--perturbations", "fog"], "unknown or no perturbation(s) ['fog']"),
        (["--trainings", "dirty"], "unknown or no training(s)"),
        (["--factors", "1,x"], "--factors: expected comma-separated numbers"),
        (["--factors", "0"], "factors of the realistic levels must be in (0, 10]"),
        (["--tasks", "tilted-box"], "c-cnmp cannot read the sdf scenes of tilted-box"),
        (["--jobs", "2"], "the robustness benchmark runs in this process"),
        (["--diffusion-set", "steps=10"], "--diffusion-set, --backend, --jobs and --address are options of the generalisation benchmark"),
        (["--methods", "nearest", "--set", "diffusion_steps=3"], "unknown option 'diffusion_steps'"),
    ],
)
def test_robustness_command_refuses_bad_options(tmp_path, capsys, argv, message):
    assert main(["benchmark", "robustness", "--out", str(tmp_path / "b"), *argv]) == 2
    error = capsys.readouterr().err
    assert message in error and "Traceback" not in error
    assert not (tmp_path / "b" / "data").exists()


def test_generalisation_refuses_the_robustness_options(tmp_path, capsys):
    assert main(["benchmark", "generalisation", "--out", str(tmp_path / "b"), "--test-scenes", "3"]) == 2
    assert "--test-scenes: options of the robustness benchmark" in capsys.readouterr().err
