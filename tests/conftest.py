"""Suite-wide pytest hooks: ``cuda``-marked tests are skipped where no CUDA GPU is available."""

import pytest


def pytest_collection_modifyitems(config, items):
    """Skip the tests marked ``@pytest.mark.cuda`` when ``torch.cuda.is_available()`` is false."""
    marked = [item for item in items if item.get_closest_marker("cuda") is not None]
    if not marked:
        return
    import torch

    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs a CUDA GPU (scripts/gpu/check.sh runs these on a GPU machine)")
    for item in marked:
        item.add_marker(skip)
