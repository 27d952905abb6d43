"""NFMP generalises: on held-out interpolated scenes of the synthetic task it beats the nearest training demo."""

import numpy as np

from nfmp.eval.demo import nearest_demo_error
from nfmp.eval.evaluate import evaluate


def test_nfmp_beats_the_nearest_demo_on_unseen_scenes(trained_run, synthetic_train, synthetic_test):
    evaluation = evaluate(trained_run, synthetic_test)
    reference = nearest_demo_error(synthetic_train, synthetic_test, 100)
    nfmp_error = evaluation.joint_error.mean()
    print(f"NFMP {nfmp_error:.2f} deg, nearest demo {reference.mean():.2f} deg")
    assert reference.mean() > 4.0  # the task really needs interpolation
    assert nfmp_error < 0.75 * reference.mean()
    assert np.isfinite(evaluation.joint_mae).all() and evaluation.joint_mae.shape == (16, 3)
