"""Fixtures of the operator tests: the device and dtype every reference comparison runs in.

On CUDA the public operators run the pure-PyTorch reference (there is no CUDA kernel); the
``device`` fixture runs those tests there too wherever a CUDA device exists, so that branch of
every operator is exercised.
"""

import pytest
import torch

DEVICES = [
    "cpu",
    pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")),
]


@pytest.fixture(params=DEVICES)
def device(request) -> torch.device:
    return torch.device(request.param)


@pytest.fixture(params=[torch.float32, torch.float64], ids=["float32", "float64"])
def dtype(request) -> torch.dtype:
    return request.param
