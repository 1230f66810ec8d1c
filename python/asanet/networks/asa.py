"""The ASA block and the ASANet encoder (paper §3.1, Fig. 1b; docs/method.md, networks).

Two feature paths, static ``S`` and dynamic ``D``, run through every residual block with the
same weights. In a block, each path's residual branch output ``U_i`` is split by a spatial soft
attention ``M_i`` into a static part ``M_i ⊙ U_i`` and a dynamic part ``(1 - M_i) ⊙ U_i``; the
static parts of both paths are added to the static shortcut, the dynamic parts to the dynamic one.

Because the paths share all weights they run as one batch: the encoder carries them stacked along
the batch dimension, static first, ``(2B, C, H, W)``. BatchNorm therefore normalises over both
paths in training (one set of statistics per layer, like the weights). The first block sees the
stem output on both paths, so it runs once on ``B`` images and forms both aggregates from that
(exactly what the stacked pass would compute, at half the cost; in training only the Bessel
correction of that block's running variances sees ``B·H·W`` instead of ``2B·H·W`` samples).
"""

from __future__ import annotations

import os
from typing import Union

import torch
from torch import nn

from .resnet import (
    BasicBlock,
    Bottleneck,
    ResNetStemEncoder,
    initialise_resnet_weights,
    load_state_dict_checked,
    make_resnet_layers,
    read_torchvision_resnet,
)

#: Hidden channels of the excitation convolutions ``F_ex``.
ATTENTION_HIDDEN_CHANNELS = 8


class SpatialAttention(nn.Module):
    """Static-likelihood map ``M = sigmoid(F_ex(F_sq(U)))`` (paper §3.1, "attention generation").

    ``F_sq`` is a 1x1 convolution from ``C`` channels to one, the spatial descriptor ``Ψ``;
    ``F_ex`` is 3x3 conv (1 -> 8), ReLU, 3x3 conv (8 -> 1), zero-padded. ``C + 154`` parameters.

    Shapes:
        forward: ``(N, C, H, W)`` -> ``(N, 1, H, W)`` in ``(0, 1)``.
    """

    def __init__(self, channels: int, hidden_channels: int = ATTENTION_HIDDEN_CHANNELS) -> None:
        super().__init__()
        self.squeeze = nn.Conv2d(channels, 1, 1)
        self.excite = nn.Sequential(
            nn.Conv2d(1, hidden_channels, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden_channels, 1, 3, padding=1),
        )

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.excite(self.squeeze(features)))


class ASABlock(nn.Module):
    """Attentional separation-and-aggregation around one ResNet residual block (paper §3.1).

    For path ``i ∈ {S, D}``: ``U_i = F_tr(X_i)`` (the block's residual branch), ``M_i`` from
    :class:`SpatialAttention`, and (SE-ResNet-style aggregation with the shortcut)
    ``X_S' = relu(shortcut(X_S) + M_S U_S + M_D U_D)``,
    ``X_D' = relu(shortcut(X_D) + (1 - M_S) U_S + (1 - M_D) U_D)``.
    Both paths use the same ``block`` and ``attention`` modules: one parameter set.

    Args:
        block: a :class:`BasicBlock` or :class:`Bottleneck` (its weights keep torchvision's names
            under ``block.``).

    Shapes:
        forward: ``paths (2B, C, H, W)``, ``[X_S; X_D]`` stacked along the batch, or ``(B, C, H, W)``
        with ``identical_paths=True`` when ``X_S = X_D`` -> ``(outputs (2B, C', H', W'),
        attention (2B, 1, H', W'))`` with ``[X_S'; X_D']`` and ``[M_S; M_D]``.
    """

    def __init__(self, block: Union[BasicBlock, Bottleneck]) -> None:
        super().__init__()
        if not isinstance(block, (BasicBlock, Bottleneck)):
            raise TypeError(f"block must be a BasicBlock or Bottleneck, got {type(block).__name__}")
        self.block = block
        self.attention = SpatialAttention(block.out_channels)

    def forward(self, paths: torch.Tensor, identical_paths: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        residual = self.block.residual(paths)  # U
        shortcut = self.block.shortcut(paths)
        mask = self.attention(residual)  # M, static likelihood
        if identical_paths:
            # U_S = U_D = U and M_S = M_D = M: the static sum is 2 M U, the dynamic 2 (1 - M) U.
            static_part = 2.0 * mask * residual
            dynamic_part = 2.0 * residual - static_part
            outputs = torch.cat([shortcut + static_part, shortcut + dynamic_part], dim=0)
            return outputs.relu_(), torch.cat([mask, mask], dim=0)
        if paths.shape[0] % 2:
            raise ValueError(f"paths must stack the static and dynamic batches (even size), got {tuple(paths.shape)}")
        batch = paths.shape[0] // 2
        weighted = mask * residual  # U_{i->S}
        static_part = weighted[:batch] + weighted[batch:]  # U_{S->S} + U_{D->S}
        dynamic_part = residual[:batch] + residual[batch:] - static_part  # U_{S->D} + U_{D->D}
        return (shortcut + torch.cat([static_part, dynamic_part], dim=0)).relu_(), mask


class ASANetEncoder(ResNetStemEncoder):
    """ResNet-18/50 encoder whose residual blocks are ASA blocks (paper §3.1; docs/method.md, networks).

    The stem (normalisation ``(x - 0.45) / 0.225``, ``conv1``, ``bn1``, ReLU) feeds both paths;
    every residual block of ``layer1..layer4`` is an :class:`ASABlock`. ResNet weights keep
    torchvision's names with ``block.`` inserted (``layer1.0.block.conv1.weight``), so
    :meth:`load_pretrained` reads a torchvision checkpoint; the attention adds ``C + 154``
    parameters per block (0.03 % of ResNet-18).

    Args:
        num_layers: 18 or 50.
        num_input_images: images stacked along channels (2 for MotionNet: target, source).

    Shapes:
        forward: ``(B, 3N, H, W)`` in ``[0, 1]``, ``H, W`` multiples of 32 ->
        ``(static_features, dynamic_features)``, each a list of 5 maps
        ``(B, C_k, H/2^(k+1), W/2^(k+1))`` (the first, the stem output, is shared); with
        ``return_attention=True`` also a list with one ``(B, 2, h, w)`` map per block
        (channel 0: ``M_S``, channel 1: ``M_D``), shallowest first.
    """

    def __init__(self, num_layers: int = 18, num_input_images: int = 2) -> None:
        super().__init__(num_layers, num_input_images)
        layers = make_resnet_layers(self.num_layers)
        initialise_resnet_weights(nn.ModuleList(layers))
        # Before the ASA blocks wrap the layers: only the stem is registered yet, and the
        # attention keeps PyTorch's default initialisation.
        initialise_resnet_weights(self)
        self.layer1, self.layer2, self.layer3, self.layer4 = (
            nn.ModuleList(ASABlock(block) for block in layer) for layer in layers
        )

    def forward(self, images: torch.Tensor, return_attention: bool = False):
        self.check_input(images)
        batch = images.shape[0]
        stem = self.stem(images)
        static_features, dynamic_features = [stem], [stem]
        attention_maps: list[torch.Tensor] = []
        paths = self.maxpool(stem)
        first_block = True
        for layer in (self.layer1, self.layer2, self.layer3, self.layer4):
            for block in layer:
                paths, mask = block(paths, identical_paths=first_block)
                first_block = False
                if return_attention:
                    attention_maps.append(torch.cat([mask[:batch], mask[batch:]], dim=1))
            static_features.append(paths[:batch])
            dynamic_features.append(paths[batch:])
        if return_attention:
            return static_features, dynamic_features, attention_maps
        return static_features, dynamic_features

    def load_pretrained(self, path: Union[str, os.PathLike]) -> None:
        """Loads a local torchvision ResNet checkpoint (N-image ``conv1`` rule); attention keeps its init."""
        state_dict = {}
        for name, tensor in read_torchvision_resnet(path, self.num_input_images).items():
            if name.startswith("layer"):
                layer, index, rest = name.split(".", 2)
                name = f"{layer}.{index}.block.{rest}"
            state_dict[name] = tensor
        load_state_dict_checked(self, state_dict, repr(os.fspath(path)), optional=r"\.attention\.")
