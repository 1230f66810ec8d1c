"""Shared small inputs and models for the network tests (64x96 images, ResNet-18)."""

import pytest
import torch

import asanet.networks as networks
from network_testing import HEIGHT, WIDTH


@pytest.fixture
def image_pair():
    generator = torch.Generator().manual_seed(0)
    target = torch.rand(2, 3, HEIGHT, WIDTH, generator=generator)
    source = torch.rand(2, 3, HEIGHT, WIDTH, generator=generator)
    return target, source


@pytest.fixture(scope="module")
def depth_net():
    torch.manual_seed(0)
    return networks.DepthNet(18)


@pytest.fixture(scope="module")
def motion_net():
    torch.manual_seed(1)
    return networks.MotionNet(18)
