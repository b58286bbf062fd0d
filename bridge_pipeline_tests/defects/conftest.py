"""Fixtures of the defect tests: tiny synthetic photos and a tiny trained model."""

from __future__ import annotations

import numpy as np
import pytest

from bridge_pipeline.defects.synthetic import synthetic_photo, synthetic_training_set
from bridge_pipeline.defects.train import TrainingParams, train_crack_model


@pytest.fixture(scope="session")
def tiny_model():
    """A crack model trained in seconds on four 160x160 synthetic photos."""
    pairs = synthetic_training_set(4, seed=3, shape=(160, 160))
    return train_crack_model(
        pairs, training=TrainingParams(max_negatives_per_image=2000, max_epochs=5)
    )


@pytest.fixture()
def crack_photo():
    """A 256x256 synthetic photo with two cracks, and its crack mask.

    Seed 8: a photo whose cracks the shipped model finds in part (2 px recall 0.52). The
    layout and stage tests need a crack found; how much of the generator's cracks the
    model finds is held to a floor over several photos in ``test_imageio_detect``.
    """
    return synthetic_photo(np.random.default_rng(8), (256, 256), n_cracks=2)
