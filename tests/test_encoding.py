import math

import pytest
import torch

from nfmp.fields import BandMask, CoarseToFine, FourierEncoding


def test_encoding_shape_and_values():
    encoding = FourierEncoding(in_dim=2, bands=3)
    x = torch.tensor([[0.25, -0.5]])
    out = encoding(x)
    assert encoding.out_dim == 2 * (1 + 2 * 3) == out.shape[-1]
    assert torch.equal(out[0, :2], x[0])
    # band j: cos of both dims, then sin of both dims, at frequency 2^j * pi
    for j in range(3):
        f = math.pi * 2**j
        block = out[0, 2 + 4 * j : 2 + 4 * (j + 1)]
        expected = torch.tensor([math.cos(f * 0.25), math.cos(f * -0.5), math.sin(f * 0.25), math.sin(f * -0.5)])
        torch.testing.assert_close(block, expected, atol=1e-6, rtol=0)


def test_encoding_handles_leading_batch_dims():
    encoding = FourierEncoding(1, 4)
    assert encoding(torch.zeros(3, 5, 1)).shape == (3, 5, 9)


@pytest.mark.parametrize(
    "alpha, expected",
    [
        (0.0, [0.0, 0.0, 0.0, 0.0]),
        (1.0, [1.0, 0.0, 0.0, 0.0]),
        (2.5, [1.0, 1.0, 0.5, 0.0]),
        (1.25, [1.0, (1 - math.cos(math.pi * 0.25)) / 2, 0.0, 0.0]),
        (10.0, [1.0, 1.0, 1.0, 1.0]),
        (None, [1.0, 1.0, 1.0, 1.0]),
    ],
)
def test_band_weights(alpha, expected):
    torch.testing.assert_close(BandMask(alpha).weights(4), torch.tensor(expected), atol=1e-6, rtol=0)


def test_coarse_to_fine_opens_every_band_at_open_at():
    schedule = CoarseToFine(bands=8, open_at=0.5)
    assert schedule.at(0.0) == BandMask(0.0)
    assert schedule.at(0.25) == BandMask(4.0)
    assert schedule.at(0.5) == schedule.at(1.0) == BandMask(8.0)


def test_closed_bands_leave_only_the_raw_input():
    encoding = FourierEncoding(2, 5)
    x = torch.rand(7, 2)
    out = encoding(x, BandMask(0.0))
    assert torch.equal(out[:, :2], x)
    assert torch.count_nonzero(out[:, 2:]) == 0
    partially = encoding(x, BandMask(2.0))
    assert torch.count_nonzero(partially[:, 2 + 2 * 4 :]) == 0  # bands 2..4 closed
    assert torch.count_nonzero(partially[:, 2 : 2 + 2 * 4]) > 0


def test_bad_arguments_rejected():
    with pytest.raises(ValueError):
        FourierEncoding(0, 3)
