"""Injectable noise: off, drawn from a seeded generator, or an exact array (Stone Soup style)."""

from __future__ import annotations

import numpy as np

NoiseSpec = bool | np.ndarray


def gaussian(
    noise: NoiseSpec, std: float, shape: tuple[int, ...], rng: np.random.Generator | None
) -> np.ndarray:
    """Return Gaussian noise of ``shape`` with standard deviation ``std``.

    Args:
        noise: ``False`` for zeros, ``True`` to draw from ``rng``, or an array used exactly as given.
        std: Standard deviation of the drawn noise (ignored for ``False`` and arrays).
        shape: Shape of the result.
        rng: The generator to draw from when ``noise`` is ``True``.

    Raises:
        ValueError: an exact array of the wrong shape, or ``noise=True`` without a generator.
    """
    if isinstance(noise, np.ndarray):
        if noise.shape != shape:
            raise ValueError(f"exact noise has shape {noise.shape}, expected {shape}")
        return noise.astype(float, copy=True)
    if not noise:
        return np.zeros(shape)
    if rng is None:
        raise ValueError("noise=True needs a generator")
    return rng.normal(0.0, std, size=shape)
