"""``train.precision`` / ``tto.precision``: bf16 autocast where the hardware has it, a clear refusal where not."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from nfmp.config import preset, with_overrides
from nfmp.data.synthetic import grid_dataset
from nfmp.device import bf16_problem
from nfmp.errors import ConfigError
from nfmp.predict import load_run, predict
from nfmp.train import Trainer, train


def _pretend_cpu(monkeypatch, flags: set[str]) -> None:
    monkeypatch.setattr("nfmp.device._cpu_flags_and_model", lambda: (flags, "Test CPU 9000"))


def test_bf16_is_refused_with_the_reason_on_a_cpu_without_bf16_instructions(monkeypatch, tiny_config):
    _pretend_cpu(monkeypatch, {"avx2", "fma"})
    config = with_overrides(tiny_config(), ["train.precision=bf16"])
    with pytest.raises(ConfigError, match=r"train.precision=bf16 .*\(Test CPU 9000\) has neither AMX nor AVX-512 BF16.*use train.precision=fp32"):
        Trainer(grid_dataset(2, size=16), config, "unused")
    assert bf16_problem(torch.device("cpu")) is not None


def test_an_unknown_precision_is_refused():
    with pytest.raises(ConfigError, match="precision must be one of"):
        with_overrides(preset("demo"), ["tto.precision=fp16"])


@pytest.mark.parametrize("flag", ["amx_bf16", "avx512_bf16"])
def test_bf16_trains_and_infers_under_autocast_where_the_cpu_has_it(monkeypatch, tmp_path, tiny_config, flag):
    """Autocast runs on any CPU (emulated where the instructions are missing), so the bf16 path is tested here by
    pretending the CPU has them: losses stay finite and differ from fp32's (the products did run in bf16)."""
    _pretend_cpu(monkeypatch, {flag})
    data = grid_dataset(2, size=16)
    train(data, tiny_config(steps=20), tmp_path / "fp32", show_progress=False)
    train(data, with_overrides(tiny_config(steps=20), ["train.precision=bf16", "tto.precision=bf16"]), tmp_path / "bf16", show_progress=False)
    fp32, bf16 = ([json.loads(line)["loss"] for line in (tmp_path / name / "log.jsonl").read_text().splitlines()] for name in ("fp32", "bf16"))
    assert np.isfinite(bf16).all()
    np.testing.assert_allclose(bf16, fp32, rtol=0.02)  # measured: within 0.3 % over 60 steps
    assert bf16 != fp32
    run = load_run(tmp_path / "bf16")
    assert run.config.train.precision == "bf16"
    prediction = predict(run, data.scene_list(), 10)
    assert prediction.trajectories.dtype == np.float64 and np.isfinite(prediction.trajectories).all()
    np.testing.assert_allclose(prediction.tto.weights.sum(axis=1), 1.0, atol=1e-5)
