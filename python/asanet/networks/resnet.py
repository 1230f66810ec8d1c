"""ResNet-18/50 encoders with torchvision's parameter names (docs/method.md, networks).

torchvision is not a dependency: the blocks are written here, laid out exactly like
``torchvision.models.resnet`` (v1.5: the stride sits on the 3x3 conv of a bottleneck), so a local
ImageNet checkpoint loads by name. ``fc`` is not built (a dense encoder does not use it).
"""

from __future__ import annotations

import os
import re
from typing import Mapping, Union

import torch
from torch import nn

from ._validation import check_images, check_num_layers

#: ``(mean, std)`` of the input normalisation ``(x - 0.45) / 0.225`` (docs/conventions.md, images; Monodepth2).
IMAGE_MEAN = 0.45
IMAGE_STD = 0.225

#: Residual blocks per layer of each supported depth.
BLOCKS_PER_LAYER = {18: (2, 2, 2, 2), 50: (3, 4, 6, 3)}


class BasicBlock(nn.Module):
    """torchvision's two-conv residual block: ``relu(residual(x) + shortcut(x))``."""

    expansion = 1

    def __init__(self, in_channels: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = _make_downsample(in_channels, planes * self.expansion, stride)
        self.out_channels = planes * self.expansion

    def residual(self, x: torch.Tensor) -> torch.Tensor:
        """The non-identity branch ``F_tr`` of the block (paper §3.1)."""
        return self.bn2(self.conv2(self.relu(self.bn1(self.conv1(x)))))

    def shortcut(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.downsample is None else self.downsample(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.relu(self.residual(x) + self.shortcut(x))


class Bottleneck(nn.Module):
    """torchvision's 1x1-3x3-1x1 bottleneck block (stride on the 3x3 conv)."""

    expansion = 4

    def __init__(self, in_channels: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * self.expansion, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _make_downsample(in_channels, planes * self.expansion, stride)
        self.out_channels = planes * self.expansion

    def residual(self, x: torch.Tensor) -> torch.Tensor:
        """The non-identity branch ``F_tr`` of the block (paper §3.1)."""
        x = self.relu(self.bn1(self.conv1(x)))
        x = self.relu(self.bn2(self.conv2(x)))
        return self.bn3(self.conv3(x))

    def shortcut(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.downsample is None else self.downsample(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.relu(self.residual(x) + self.shortcut(x))


def _make_downsample(in_channels: int, out_channels: int, stride: int) -> Union[nn.Sequential, None]:
    if stride == 1 and in_channels == out_channels:
        return None
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 1, stride, bias=False), nn.BatchNorm2d(out_channels)
    )


def make_resnet_layers(num_layers: int) -> list[nn.Sequential]:
    """The four residual stages ``layer1..layer4`` of a ResNet, as torchvision builds them."""
    block_type = BasicBlock if num_layers == 18 else Bottleneck
    layers = []
    in_channels = 64
    for index, (planes, count) in enumerate(zip((64, 128, 256, 512), BLOCKS_PER_LAYER[num_layers])):
        stride = 1 if index == 0 else 2
        blocks = []
        for block_index in range(count):
            block = block_type(in_channels, planes, stride if block_index == 0 else 1)
            in_channels = block.out_channels
            blocks.append(block)
        layers.append(nn.Sequential(*blocks))
    return layers


def initialise_resnet_weights(module: nn.Module) -> None:
    """torchvision's initialisation: Kaiming-normal (fan-out) convs, BatchNorm ``(1, 0)``."""
    for child in module.modules():
        if isinstance(child, nn.Conv2d):
            nn.init.kaiming_normal_(child.weight, mode="fan_out", nonlinearity="relu")
        elif isinstance(child, nn.BatchNorm2d):
            nn.init.ones_(child.weight)
            nn.init.zeros_(child.bias)


def encoder_channels(num_layers: int) -> tuple[int, int, int, int, int]:
    """Channels of the five feature maps, at strides 2, 4, 8, 16 and 32."""
    if check_num_layers(num_layers) == 18:
        return (64, 64, 128, 256, 512)
    return (64, 256, 512, 1024, 2048)


def normalise_images(x: torch.Tensor) -> torch.Tensor:
    """``(x - 0.45) / 0.225`` for images in ``[0, 1]`` (docs/conventions.md, images)."""
    return (x - IMAGE_MEAN) / IMAGE_STD


def read_torchvision_resnet(
    path: Union[str, os.PathLike], num_input_images: int = 1
) -> dict[str, torch.Tensor]:
    """Reads a local torchvision ResNet checkpoint for an encoder of ``num_input_images`` images.

    ``fc.*`` is dropped. A 3-channel ``conv1.weight`` is repeated ``num_input_images`` times along
    its input channels and divided by ``num_input_images`` (Monodepth2's rule, so that a stack of
    identical images gives the single-image response); a ``conv1.weight`` that already has
    ``3 * num_input_images`` input channels is kept.

    Args:
        path: a file written by ``torch.save(state_dict)`` with torchvision's key names.
        num_input_images: how many RGB images the encoder stacks along channels.

    Returns:
        The state dict with torchvision names, ``fc`` removed, ``conv1`` adapted.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"path must name a torchvision checkpoint file, {path!r} does not exist")
    try:
        state_dict = torch.load(path, map_location="cpu", weights_only=True)
    except (PermissionError, IsADirectoryError, MemoryError):
        raise
    except Exception as error:  # pickle.UnpicklingError, RuntimeError (not a zip), EOFError, ...
        reason = (str(error).strip().splitlines() or [""])[0][:200]
        raise ValueError(
            f"{path!r} is not a readable torch checkpoint (torch.save of a ResNet state dict): "
            f"{type(error).__name__}: {reason}"
        ) from error
    if not isinstance(state_dict, Mapping) or not all(isinstance(v, torch.Tensor) for v in state_dict.values()):
        raise ValueError(f"{path!r} must hold a state dict (names to tensors) of a torchvision ResNet")
    state_dict = {name: tensor for name, tensor in state_dict.items() if not name.startswith("fc.")}
    if "conv1.weight" not in state_dict:
        raise ValueError(f"{path!r} has no 'conv1.weight': not a torchvision ResNet state dict")
    conv1 = state_dict["conv1.weight"]
    if conv1.dim() != 4 or conv1.shape[1] not in (3, 3 * num_input_images):
        raise ValueError(
            f"conv1.weight in {path!r} must have 3 or {3 * num_input_images} input channels, "
            f"got shape {tuple(conv1.shape)}"
        )
    if conv1.shape[1] == 3 and num_input_images > 1:
        state_dict["conv1.weight"] = conv1.repeat(1, num_input_images, 1, 1) / num_input_images
    return state_dict


def load_state_dict_checked(module: nn.Module, state_dict: Mapping[str, torch.Tensor], source: str,
                            optional: str = r"$^") -> None:
    """Loads ``state_dict`` into ``module``, raising ``ValueError`` on any name or shape mismatch.

    Keys of ``module`` matching the regular expression ``optional`` may be absent (they keep their
    initial values, e.g. the ASA attention that ImageNet checkpoints lack), and so may BatchNorm's
    ``num_batches_tracked`` counters, which torchvision's published checkpoints do not store.
    """
    own = module.state_dict()
    missing = [
        name for name in own
        if name not in state_dict and not re.search(optional, name) and not name.endswith(".num_batches_tracked")
    ]
    unexpected = [name for name in state_dict if name not in own]
    if missing or unexpected:
        raise ValueError(
            f"{source} does not match the encoder: missing {missing[:8]}{'...' if len(missing) > 8 else ''}, "
            f"unexpected {unexpected[:8]}{'...' if len(unexpected) > 8 else ''}"
        )
    wrong_shapes = [
        f"{name}: expected {tuple(own[name].shape)}, got {tuple(tensor.shape)}"
        for name, tensor in state_dict.items() if tensor.shape != own[name].shape
    ]
    if wrong_shapes:
        raise ValueError(f"{source} has tensors of the wrong shape: {wrong_shapes[:8]}")
    module.load_state_dict(state_dict, strict=False)


class ResNetStemEncoder(nn.Module):
    """What every ResNet encoder here shares: the argument checks and the stem (docs/method.md, networks).

    Builds ``conv1`` (7x7, stride 2, ``3 * num_input_images`` -> 64 channels), ``bn1``, ``relu``
    and ``maxpool`` under torchvision's names, and sets :attr:`num_layers`,
    :attr:`num_input_images` and :attr:`num_channels`. Subclasses add ``layer1..layer4`` and
    initialise the weights (the stem keeps PyTorch's default initialisation until then).

    Args:
        num_layers: 18 or 50.
        num_input_images: images stacked along channels.
    """

    def __init__(self, num_layers: int, num_input_images: int) -> None:
        super().__init__()
        num_layers = check_num_layers(num_layers)
        if isinstance(num_input_images, bool) or not isinstance(num_input_images, int) or num_input_images < 1:
            raise ValueError(f"num_input_images must be a positive int, got {num_input_images!r}")
        self.num_layers = num_layers
        self.num_input_images = num_input_images
        self.num_channels = encoder_channels(num_layers)
        self.conv1 = nn.Conv2d(3 * num_input_images, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)

    def check_input(self, images: object) -> torch.Tensor:
        """Checks ``images`` is ``(B, 3 * num_input_images, H, W)``, ``H, W`` multiples of 32."""
        return check_images("images", images, 3 * self.num_input_images)

    def stem(self, images: torch.Tensor) -> torch.Tensor:
        """Normalisation, ``conv1``, ``bn1``, ReLU: the stride-2 features ``(B, 64, H/2, W/2)``."""
        return self.relu(self.bn1(self.conv1(normalise_images(images))))


class ResNetEncoder(ResNetStemEncoder):
    """ResNet-18/50 feature encoder over ``num_input_images`` stacked RGB images (docs/method.md, networks).

    Parameter names are torchvision's (``conv1``, ``bn1``, ``layer1.0.conv1``, ...), without
    ``fc``. Input images in ``[0, 1]`` are normalised inside, ``(x - 0.45) / 0.225``.

    Args:
        num_layers: 18 or 50.
        num_input_images: images stacked along channels (``conv1`` takes ``3 * N`` channels).

    Shapes:
        forward: ``(B, 3N, H, W)``, ``H`` and ``W`` multiples of 32 -> list of five feature maps
        ``(B, C_k, H / 2^(k+1), W / 2^(k+1))`` with ``C = (64, 64, 128, 256, 512)`` for ResNet-18
        and ``(64, 256, 512, 1024, 2048)`` for ResNet-50 (:attr:`num_channels`).
    """

    def __init__(self, num_layers: int = 18, num_input_images: int = 1) -> None:
        super().__init__(num_layers, num_input_images)
        self.layer1, self.layer2, self.layer3, self.layer4 = make_resnet_layers(self.num_layers)
        initialise_resnet_weights(self)

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        self.check_input(images)
        features = [self.stem(images)]
        x = self.maxpool(features[0])
        for layer in (self.layer1, self.layer2, self.layer3, self.layer4):
            x = layer(x)
            features.append(x)
        return features

    def load_pretrained(self, path: Union[str, os.PathLike]) -> None:
        """Loads a local torchvision ResNet checkpoint (see :func:`read_torchvision_resnet`)."""
        state_dict = read_torchvision_resnet(path, self.num_input_images)
        load_state_dict_checked(self, state_dict, repr(os.fspath(path)))
