"""rigkit._check: every image check gives H x W x 3 uint8 back or names the argument."""

import numpy as np
import pytest

from rigkit import _check
from rigkit.errors import InputError


@pytest.mark.parametrize("shape", [(4, 5), (4, 5, 1), (4, 5, 3)])
def test_bgr_gives_three_channels_for_grey_and_colour(shape):
    img = np.arange(np.prod(shape), dtype=np.uint8).reshape(shape)
    out = _check.bgr(img, "mono")
    assert out.shape == (4, 5, 3) and out.dtype == np.uint8
    grey = img if img.ndim == 2 else img[:, :, 0]
    if shape[-1] != 3:
        assert all(np.array_equal(out[:, :, c], grey) for c in range(3))


@pytest.mark.parametrize("shape", [(4, 5, 2), (4, 5, 4), (4,), (0, 5, 3)])
def test_bgr_names_the_argument_for_other_shapes(shape):
    with pytest.raises(InputError, match="mono must be an H x W image"):
        _check.bgr(np.zeros(shape, np.uint8), "mono")
