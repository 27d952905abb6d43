import pytest

pybullet = pytest.importorskip("pybullet")

import numpy as np  # noqa: E402

from nfmp.sim.execute import execute_scene  # noqa: E402
from nfmp.sim.experts import ExpertError, plan_expert  # noqa: E402

# The 5x5x5 wall grid (125 replays, about 50 s) is left to `nfmp generate`, which replays every expert it writes and
# refuses a dataset where one fails (ExpertError): the benchmark's test_5 set is checked whenever it is generated.
GRIDS = [("peg", 3), ("peg", 4), ("peg", 5), ("walls", 3), ("walls", 4)]


@pytest.mark.parametrize(("fixture", "grid"), GRIDS)
def test_expert_succeeds_on_every_grid_scene(fixture, grid, request):
    task, world = request.getfixturevalue(fixture)
    failures = []
    for index, parameters in enumerate(task.grid(grid)):
        motion = plan_expert(task, world.robot, parameters)
        result = execute_scene(task, world, f"s{index}", parameters, motion.trajectory)
        if not result.success:
            failures.append((parameters, result.reasons))
    assert not failures


def _replay_other(task, world, planned_for, executed_in):
    trajectory = plan_expert(task, world.robot, planned_for).trajectory
    return execute_scene(task, world, "wrong", executed_in, trajectory)


@pytest.mark.parametrize(
    ("planned_for", "executed_in", "expected"),
    [
        ({"x": 0.55, "y": -0.2}, {"x": 0.85, "y": 0.2}, "outside the slot"),
        ({"x": 0.7, "y": 0.0}, {"x": 0.7, "y": 0.2}, "outside the slot"),
        ({"x": 0.7, "y": 0.0}, {"x": 0.75, "y": 0.0}, "pressed on box"),
    ],
)
def test_peg_wrong_trajectory_fails(peg, planned_for, executed_in, expected):
    task, world = peg
    result = _replay_other(task, world, planned_for, executed_in)
    assert not result.success
    assert any(expected in reason for reason in result.reasons), result.reasons


@pytest.mark.parametrize(
    ("planned_for", "executed_in", "wall"),
    [
        ({"wall_1_height": 0.05, "gap_y": 0.0, "wall_3_height": 0.155}, {"wall_1_height": 0.26, "gap_y": 0.0, "wall_3_height": 0.155}, "wall_1"),
        ({"wall_1_height": 0.155, "gap_y": -0.15, "wall_3_height": 0.155}, {"wall_1_height": 0.155, "gap_y": 0.0, "wall_3_height": 0.155}, "wall_2"),
        ({"wall_1_height": 0.155, "gap_y": 0.0, "wall_3_height": 0.05}, {"wall_1_height": 0.155, "gap_y": 0.0, "wall_3_height": 0.155}, "wall_3"),
    ],
)
def test_walls_wrong_trajectory_fails(walls, planned_for, executed_in, wall):
    task, world = walls
    result = _replay_other(task, world, planned_for, executed_in)
    assert not result.success
    assert any(f"touched {wall}" in reason for reason in result.reasons), result.reasons


def test_walls_missing_the_goal_fails(walls):
    task, world = walls
    parameters = {"wall_1_height": 0.155, "gap_y": 0.0, "wall_3_height": 0.155}
    trajectory = plan_expert(task, world.robot, parameters).trajectory
    short = trajectory[: int(0.9 * len(trajectory))]
    result = execute_scene(task, world, "short", parameters, short)
    assert not result.success and any("from the goal" in r for r in result.reasons)
    assert np.isfinite(result.details["goal_error_mm"])


def test_peg_failure_reason_and_offsets_agree(peg):
    """The reason names the per-axis offsets the slot test uses, and the details carry the same numbers (plus
    their distance)."""
    task, world = peg
    result = _replay_other(task, world, {"x": 0.7, "y": 0.0}, {"x": 0.7, "y": 0.2})
    dx, dy = result.details["tip_offset_x_mm"], result.details["tip_offset_y_mm"]
    assert abs(dy + 200) < 15 and abs(dx) < 15, (dx, dy)  # planned 200 mm to the -y side of this box
    assert f"{dx:+.0f} mm in x and {dy:+.0f} mm in y" in " ".join(result.reasons), result.reasons
    assert result.details["tip_offset_mm"] == pytest.approx(np.hypot(dx, dy))


def test_generation_refuses_a_dataset_whose_expert_fails(walls, monkeypatch):
    """What stands in for replaying the 5x5x5 wall grid in the tests: every generated demo is replayed, and a
    failing one stops the generation with its scene and reason."""
    import nfmp.sim.generate as generate

    task, world = walls
    replay = generate.judged_replay

    def failing_second(task, world, name, scene, joints):
        result = replay(task, world, name, scene, joints)
        if name.endswith("001"):
            result.success, result.reasons = False, ["touched wall_2"]
        return result

    monkeypatch.setattr(generate, "judged_replay", failing_second)
    with pytest.raises(ExpertError, match=r"wall-avoidance .*gap_y.*the expert's own trajectory fails: touched wall_2"):
        generate.generate_dataset("wall-avoidance", grid=2, image_size=32, world=world)
