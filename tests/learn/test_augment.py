import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bricklax.learn import augment


def _ramp(b=64, h=16, w=16):
    # pixel (i, j) of channel 0 holds i, of channel 1 holds j: a shift reads off directly
    i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    img = np.stack([i, j, np.zeros_like(i), np.full_like(i, 7)], -1).astype(np.uint8)
    return jnp.asarray(np.broadcast_to(img, (b, h, w, 4)))


def test_zero_pad_is_identity_and_bad_pad_refused():
    x = _ramp()
    assert augment.random_shift(jax.random.key(0), x, 0) is x
    with pytest.raises(ValueError, match=">= 0"):
        augment.random_shift(jax.random.key(0), x, -1)


def test_shifts_are_integer_translations_within_pad():
    x = _ramp()
    y = np.asarray(augment.random_shift(jax.random.key(1), x, 2))
    assert y.shape == x.shape and y.dtype == np.uint8
    # the interior moves as a whole: the offset is the same at every interior pixel
    di = y[:, 4:12, 4:12, 0].astype(int) - np.arange(4, 12)[None, :, None]
    dj = y[:, 4:12, 4:12, 1].astype(int) - np.arange(4, 12)[None, None, :]
    assert np.all(di == di[:, :1, :1]) and np.all(dj == dj[:, :1, :1])
    offsets = np.stack([di[:, 0, 0], dj[:, 0, 0]], -1)
    assert offsets.min() >= -2 and offsets.max() <= 2
    assert len({tuple(o) for o in offsets}) > 10  # each image its own shift
    # the border is repeated, never filled with zeros; constant channels stay constant
    assert np.all(y[..., 3] == 7)
    assert y[..., 0].max() <= 15 and y[..., 1].max() <= 15
