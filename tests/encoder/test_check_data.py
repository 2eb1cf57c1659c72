"""FunctionEncoder.check_data: the public check tooling runs on a dataset before using it."""

import numpy as np
import pytest
import torch

from fe_envs.encoder import FunctionEncoder


def test_check_data_batches_single_functions_and_names_the_expected_shape():
    encoder = FunctionEncoder(3, 2, n_basis=4, hidden_size=8, n_layers=1)
    xs, ys, unbatched = encoder.check_data(np.zeros((5, 3)), np.zeros((5, 2)))
    assert unbatched and xs.shape == (1, 5, 3) and ys.shape == (1, 5, 2) and xs.dtype == torch.float32
    _, _, unbatched = encoder.check_data(np.zeros((2, 5, 3)), np.zeros((2, 5, 2)))
    assert not unbatched
    with pytest.raises(ValueError, match=r"xs must have shape \(d, 3\) or \(f, d, 3\), got \(5, 4\)"):
        encoder.check_data(np.zeros((5, 4)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="agree in every dimension"):
        encoder.check_data(np.zeros((5, 3)), np.zeros((6, 2)))
    with pytest.raises(ValueError, match="ys"):
        encoder.check_data(np.zeros((5, 3)), np.full((5, 2), np.nan))
