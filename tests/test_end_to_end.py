"""NFMP generalises: on held-out interpolated scenes of the synthetic task it beats the nearest training demo.

One small model is chaotic in the seed and in the floating-point order: the same seed has scored between 0.57 and
1.01 times the nearest demo's error with 2 or 1 torch threads on one CPU, and an Intel CPU gave 0.80 where the
project's AMD one passed. So the claim is tested on the median of three seeds (BENCHMARKS.md, "Test limits",
gives the spread, measured with benchmarks/bench_test_spread.py).
"""

import dataclasses

import numpy as np
import pytest

from nfmp.eval.demo import nearest_demo_error
from nfmp.eval.evaluate import evaluate
from nfmp.methods import NFMPMethod
from nfmp.train import train

SEEDS = (0, 1, 2)


@pytest.fixture(scope="module")
def evaluations(trained_run, small_config, synthetic_train, synthetic_test, tmp_path_factory):
    """The evaluation on the 4x4 grid of the shared model (seed 0) and of the same config with seeds 1 and 2."""
    methods = [NFMPMethod.load(trained_run.path)]
    for seed in SEEDS[1:]:
        run_dir = tmp_path_factory.mktemp("seeds") / f"seed_{seed}"
        config = small_config.replace(train=dataclasses.replace(small_config.train, seed=seed))
        train(synthetic_train, config, run_dir, show_progress=False)
        methods.append(NFMPMethod.load(run_dir))
    return [evaluate(method, synthetic_test) for method in methods]


def test_nfmp_beats_the_nearest_demo_on_unseen_scenes(evaluations, synthetic_train, synthetic_test):
    reference = nearest_demo_error(synthetic_train, synthetic_test, 100).mean()
    errors = np.array([evaluation.joint_error.mean() for evaluation in evaluations])
    print(f"NFMP {np.round(errors, 2)} deg (seeds {SEEDS}), nearest demo {reference:.2f} deg")
    assert reference > 4.0  # the task really needs interpolation
    assert np.median(errors) < 0.75 * reference
    assert errors.max() < 1.5 * reference  # no seed far off (the worst measured: 1.01 times the nearest demo)
    for evaluation in evaluations:
        assert np.isfinite(evaluation.joint_mae).all() and evaluation.joint_mae.shape == (16, 3)
