"""Output decoding (spec: 'Decoding'): argmax of the final-tick readout membrane."""

from __future__ import annotations

import numpy as np


def decode_action(output_potentials: np.ndarray) -> int | np.ndarray:
    """Index of the largest final-tick potential; the lowest index wins ties.

    Works on shape (n_actions,) -> int, or (batch, n_actions) -> int array.
    ``numpy.argmax`` returns the first maximum, which is the spec's tie rule.
    """
    v = output_potentials if type(output_potentials) is np.ndarray else np.asarray(output_potentials)
    if v.ndim == 1:
        return int(v.argmax())
    return v.argmax(axis=-1)
