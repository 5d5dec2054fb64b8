"""Shared fixtures: a small synthetic dataset (episodes.synthetic) for trainer, evaluation and sweep tests."""

from __future__ import annotations

import pytest

from episodes.synthetic import synthetic_dataset


def make_dataset(root, **kwargs):
    return synthetic_dataset(root, **kwargs)


@pytest.fixture(scope="session")
def synth_data(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("synth") / "data")
