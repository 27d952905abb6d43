"""The spread of the numbers that the accuracy tests check, over seeds and torch thread counts.

The same seed gives other floating-point results on another CPU model (AVX2 against AVX-512/AMX) or thread count,
and a CNMP or NFMP fit can land far away from a tiny difference; a test limit must sit outside the whole spread.
This fits every case of ``tests/test_baselines.py`` (synthetic task, 3x3 grid, scored on it and on the 4x4 grid),
the NFMP model of ``tests/test_end_to_end.py``, the out-of-distribution margins of ``tests/test_ood.py``
(``ood``: the largest error / bound of an unseen scene, the smallest of a blank or noise image; the same trained
model as ``nfmp``), test_tto's field TTO on the training scenes of that model (``own-demo``: how many of the 9
find their own demo, and the 8th smallest joint error of their motions, deg), the third-party toy modalities of ``tests/test_plugins.py`` (``plugin``: worst end-point error and final motion loss) and the grouped-demo fit of
``tests/test_grouped_demos.py`` (``grouped``: worst error to the mean of a scene's two trajectories and least
error to the first one, rad), the two-way implicit fit of ``tests/test_implicit.py`` (``implicit``: the worst
mean error of a side's expert to its matched mode and the least to the other mode, rad) and the surface field of
``tests/test_sdf.py`` (``surface-volume``: the largest |volume ratio - 1| of a decoded sphere and the largest centre
error, mm; ``surface-mixture``: the largest weight error and motion error, deg, of TTO on known mixtures) and the
diffusion recipe of ``tests/test_diffusion.py`` (``diffusion-count``: the 9 / 2-demo error ratio and the 9-demo
error; ``diffusion-modes``: the worst distance of an expert's nearest sample and of the median sample) with
every seed and thread count, and prints min / median / max:

    .venv/bin/python benchmarks/bench_test_spread.py [--seeds 0 1 2 3 4] [--threads 1 2] [--cases tp-cnmp c-cnmp nfmp ood ood-foreign own-demo plugin grouped implicit surface-volume surface-mixture diffusion-count diffusion-modes]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from conftest import SMALL_CONFIG, _tiny_config  # noqa: E402
from test_baselines import CASES, STEPS  # noqa: E402
from test_diffusion import RECIPE_LIMITS, demo_count_errors, two_mode_errors  # noqa: E402
from test_grouped_demos import fit_grouped  # noqa: E402
from test_implicit import train_two_way, two_way_errors  # noqa: E402
from test_ood import odd_scenes  # noqa: E402
from test_plugins import CENTRES, LineMotion, SignalScenes, train_toy  # noqa: E402
from test_sdf import MIXTURES, mixture_errors, train_spheres, volume_errors  # noqa: E402
from test_tto import own_demo_errors  # noqa: E402

from nfmp.data.synthetic import grid_dataset, render_scene  # noqa: E402
from nfmp.eval.statistics import machine  # noqa: E402
from nfmp.eval.demo import nearest_demo_error  # noqa: E402
from nfmp.eval.evaluate import evaluate  # noqa: E402
from nfmp.metrics import joint_error  # noqa: E402
from nfmp.methods import METHODS, NFMPMethod  # noqa: E402
from nfmp.motions import register_motion_modality  # noqa: E402
from nfmp.predict import load_run, predict  # noqa: E402
from nfmp.scenes import register_scene_modality  # noqa: E402
from nfmp.train import train  # noqa: E402


def baseline_errors(case: str, seed: int, train_set, test_set, folder: Path) -> tuple[float, float]:
    """Mean train and test joint error (deg) of a test_baselines case fitted with ``seed``."""
    name, config, _, _ = CASES[case]
    method = METHODS[name](config)
    method.fit(train_set, folder / f"{case}_{seed}_{torch.get_num_threads()}", seed=seed, show_progress=False)
    errors = []
    for dataset in (train_set, test_set):
        predicted = method.predict(dataset.scenes(), dataset.task_parameter_matrix(), STEPS).trajectories
        errors.append(float(np.degrees(joint_error(predicted, dataset.trajectories(STEPS))).mean()))
    return errors[0], errors[1]


def small_nfmp_run(seed: int, train_set, folder: Path) -> Path:
    """The run folder of the tests' small NFMP model trained with ``seed`` at the current thread count (trained
    once, shared by the ``nfmp`` and ``ood`` cases)."""
    run_dir = folder / f"nfmp_{seed}_{torch.get_num_threads()}"
    if not run_dir.exists():
        train(train_set, SMALL_CONFIG.replace(train=dataclasses.replace(SMALL_CONFIG.train, seed=seed)), run_dir, show_progress=False)
    return run_dir


def nfmp_ratio(seed: int, train_set, test_set, folder: Path) -> tuple[float, float]:
    """test_end_to_end's NFMP error on the 4x4 grid (deg) and its ratio to the nearest demo's."""
    run_dir = small_nfmp_run(seed, train_set, folder)
    error = float(evaluate(NFMPMethod.load(run_dir), test_set).joint_error.mean())
    return error, error / float(nearest_demo_error(train_set, test_set, STEPS).mean())


def ood_ratios(seed: int, train_set, test_set, folder: Path) -> tuple[float, float]:
    """test_ood's margins: the largest error / bound over the unseen 4x4 grid and the in-range probe scene, and the
    smallest error / bound over the white, black and noise images."""
    run_dir = small_nfmp_run(seed, train_set, folder)
    scenes = test_set.scene_list() + [render_scene(0.3, 0.6)]
    odd = list(odd_scenes(scenes[0].shape).values())
    result = predict(load_run(run_dir), scenes + odd)
    ratio = result.tto.reconstruction_error / result.verdict.error_bound
    return float(ratio[: len(scenes)].max()), float(ratio[len(scenes) :].min())


def foreign_ratios(seed: int, train_set, test_set, folder: Path) -> tuple[float, float]:
    """test_ood's foreign-pixel test: the judged error of the scene with a green patch / the plain scene's, and the
    distracted scene's full error / the plain scene's judged error."""
    plain = render_scene(0.3, 0.6)
    foreign = plain.copy()
    foreign[2:5, 26:29] = (20, 230, 40)
    result = predict(load_run(small_nfmp_run(seed, train_set, folder)), [plain, foreign])
    judged, full = result.verdict.error, result.tto.reconstruction_error
    return float(judged[1] / judged[0]), float(full[1] / judged[0])


def own_demo_numbers(seed: int, train_set, folder: Path) -> tuple[float, float]:
    """test_tto's field TTO on the training scenes of the small NFMP model: how many of the 9 find their own demo
    (largest weight), and the 8th smallest joint error (deg) of their motions to their own demos (the test lets
    one scene miss)."""
    own, errors = own_demo_errors(load_run(small_nfmp_run(seed, train_set, folder)), train_set)
    print(f"    per scene (deg): {np.array2string(errors, precision=2)}, own demo: {own.astype(int)}", file=sys.stderr)
    return float(own.sum()), float(np.sort(errors)[-2])


def plugin_errors(seed: int, folder: Path) -> tuple[float, float]:
    """test_plugins' worst end-point error over the unseen signals and its final motion loss."""
    config = _tiny_config(steps=400, seed=seed)
    motion_loss, predicted = train_toy(folder / f"plugin_{seed}_{torch.get_num_threads()}", config)
    return float(np.abs(predicted[:, -1, 0] - np.array(CENTRES)).max()), motion_loss


def grouped_errors(seed: int, folder: Path) -> tuple[float, float]:
    """test_grouped_demos' worst error to a scene's mean trajectory and least error to its first one (rad)."""
    _, to_mean, to_first = fit_grouped(folder / f"grouped_{seed}_{torch.get_num_threads()}", _tiny_config(steps=500), seed)
    return float(to_mean.max()), float(to_first.min())


def implicit_errors(seed: int, folder: Path) -> tuple[float, float]:
    """test_implicit's worst right-mode and least wrong-mode mean error (rad); infinite when a scene lacks a mode."""
    right, wrong, counts = two_way_errors(train_two_way(folder / f"implicit_{seed}_{torch.get_num_threads()}", SMALL_CONFIG, seed))
    return (float(right.max()) if counts == [2, 2] else float("inf")), float(wrong.min())


def surface_errors(case: str, seed: int, folder: Path) -> tuple[float, float]:
    """test_sdf's numbers for the sphere field trained with ``seed`` (once for both cases): (|volume ratio - 1|,
    centre error mm) or (weight error, motion error deg), each the worst over the spheres or mixtures."""
    run_dir = folder / f"spheres_{seed}_{torch.get_num_threads()}"
    run = load_run(run_dir) if run_dir.exists() else train_spheres(run_dir, seed)
    if case == "surface-volume":
        ratio, centre = volume_errors(run)
        return float(np.abs(ratio - 1).max()), 1000 * centre
    weights, motion = mixture_errors(run)
    return float(np.abs(weights - MIXTURES.numpy()).max()), float(motion.max())


LIMITS = {
    "nfmp": "NFMP deg / ratio to nearest < 0.75",
    "ood": "unseen error / bound <= 1 / blank or noise error / bound > 1.3",
    "ood-foreign": "judged error with a foreign patch / plain < 1.2 / full error / plain > 1.2",
    "own-demo": "own demo found >= 8 of 9 / 8th smallest error < 2.0 deg",
    "plugin": "end-point error < 0.06 / motion loss < 1e-3",
    "grouped": "to the mean < 0.04 / to the first > 0.06",
    "implicit": "two modes in each scene; right mode < 0.32 / wrong mode > 0.45",
    "surface-volume": "|volume ratio - 1| < 0.15 / centre < 6 mm",
    "surface-mixture": "weights < 0.03 / motion < 0.5 deg",
    "diffusion-count": f"9 / 2 demos error ratio < {RECIPE_LIMITS['ratio']} / 9-demo error < {RECIPE_LIMITS['error']}",
    "diffusion-modes": f"expert's nearest sample < {RECIPE_LIMITS['nearest']} / median sample to nearest expert < {RECIPE_LIMITS['median']}",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--cases", nargs="+", default=[c for c in CASES if CASES[c][1] is not None] + ["nfmp", "ood", "ood-foreign", "own-demo", "plugin", "grouped", "implicit", "surface-volume", "surface-mixture", "diffusion-count", "diffusion-modes"])
    args = parser.parse_args()
    register_scene_modality(SignalScenes)
    register_motion_modality(LineMotion)
    train_set, test_set = grid_dataset(3), grid_dataset(4)
    print(f"{machine('cpu').split(' with ')[0]}, {platform.machine()}; seeds {args.seeds}, threads {args.threads}")
    print("| case | limits | first value min / median / max | second value min / median / max |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for case in args.cases:
            values = []
            for threads in args.threads:
                torch.set_num_threads(threads)
                for seed in args.seeds:
                    if case == "nfmp":
                        values.append(nfmp_ratio(seed, train_set, test_set, Path(folder)))
                    elif case == "ood":
                        values.append(ood_ratios(seed, train_set, test_set, Path(folder)))
                    elif case == "ood-foreign":
                        values.append(foreign_ratios(seed, train_set, test_set, Path(folder)))
                    elif case == "own-demo":
                        values.append(own_demo_numbers(seed, train_set, Path(folder)))
                    elif case == "plugin":
                        values.append(plugin_errors(seed, Path(folder)))
                    elif case == "grouped":
                        values.append(grouped_errors(seed, Path(folder)))
                    elif case == "implicit":
                        values.append(implicit_errors(seed, Path(folder)))
                    elif case == "diffusion-count":
                        values.append(demo_count_errors(seed))
                    elif case == "diffusion-modes":
                        values.append(two_mode_errors(seed))
                    elif case.startswith("surface-"):
                        values.append(surface_errors(case, seed, Path(folder)))
                    else:
                        values.append(baseline_errors(case, seed, train_set, test_set, Path(folder)))
                    print(f"  {case} threads {threads} seed {seed}: {values[-1][0]:.3f} / {values[-1][1]:.3f}", file=sys.stderr, flush=True)
            table = np.array(values)
            limits = LIMITS.get(case) or f"train < {CASES[case][2]}, test < {CASES[case][3]}"
            cells = [f"{np.min(col):.2f} / {np.median(col):.2f} / {np.max(col):.2f}" for col in table.T]
            print(f"| {case} | {limits} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
