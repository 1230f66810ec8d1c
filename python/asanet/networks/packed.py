"""The VO path of a trained MotionNet, rewritten for inference (docs/performance.md, VO latency).

:class:`PackedEgoMotionPath` computes what :meth:`MotionNet.ego_motion` computes, up to float
rounding, with these rewrites:

- every BatchNorm folded into the convolution before it (running statistics, eval mode);
- on float32 CPU inputs, every convolution's weight reordered once into oneDNN's blocked layout
  (``torch.ops.mkldnn._convolution_pointwise``, the kernel Inductor's weight freezing calls)
  instead of at every call, with the ReLU or sigmoid after it applied inside the convolution;
- the ASA aggregation as two multiply-adds per path, ``shortcut + M_S U_S + M_D U_D``, instead of
  products, sums, a concatenation and an addition;
- nothing that visual odometry leaves unused: the dynamic output ``X_D'`` of the last ASA block
  (only the final static features reach the ego-motion decoder) and the motion-field decoder.

The dynamic path itself is needed up to the last block, whose static output aggregates
``M_D U_D``. The copy is a snapshot: build it again after changing the MotionNet's weights.
"""

from __future__ import annotations

from typing import Optional, Union

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_weights

from ..geometry._torch_poses import pose_vector_to_matrix
from ._validation import check_image_pair
from .asa import ASABlock
from .motion import POSE_OUTPUT_SCALE, MotionNet
from .resnet import BasicBlock, Bottleneck, normalise_images

#: The activations a :class:`FoldedConvolution` can apply after the convolution.
ACTIVATIONS = {"none": lambda x: x, "relu": torch.relu, "sigmoid": torch.sigmoid}

#: Input shapes a :class:`FoldedConvolution` keeps packed weights for (a trajectory's batches and its last one).
MAX_PACKED_SHAPES = 4


def onednn_usable(x: torch.Tensor) -> bool:
    """Whether oneDNN's prepacked-weight convolution serves ``x``: float32, CPU, oneDNN enabled."""
    return (
        x.device.type == "cpu"
        and x.dtype == torch.float32
        and torch.backends.mkldnn.is_available()
        and torch.backends.mkldnn.enabled
    )


class FoldedConvolution(nn.Module):
    """``activation(batch_norm(conv(x)))`` as one convolution, for inference.

    The BatchNorm (eval mode) is folded into the weight and bias. Where :func:`onednn_usable`,
    the weight is reordered into oneDNN's layout once per input shape (at the first call with
    it; up to :data:`MAX_PACKED_SHAPES` shapes are kept) and the activation runs inside oneDNN's
    convolution; elsewhere (other dtypes, devices) ``F.conv2d`` with the folded weight and the
    activation run.

    Args:
        conv: the convolution (its weights are copied).
        batch_norm: the BatchNorm after it, or None.
        activation: a key of :data:`ACTIVATIONS`.

    Shapes:
        forward: ``(N, C_in, H, W)`` -> ``(N, C_out, H', W')``, channels-last for channels-last
        inputs.
    """

    def __init__(self, conv: nn.Conv2d, batch_norm: Optional[nn.BatchNorm2d] = None,
                 activation: str = "none") -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {tuple(ACTIVATIONS)}, got {activation!r}")
        if conv.padding_mode != "zeros" or isinstance(conv.padding, str):
            raise ValueError(f"conv must use numeric zero padding, got {conv.padding!r} ({conv.padding_mode})")
        with torch.no_grad():
            weight, bias = conv.weight, conv.bias
            if batch_norm is not None:  # its running statistics, whatever mode the modules are in
                weight, bias = fuse_conv_bn_weights(weight, bias, batch_norm.running_mean, batch_norm.running_var,
                                                    batch_norm.eps, batch_norm.weight, batch_norm.bias)
            self.register_buffer("weight", weight.detach().clone().contiguous())
            self.register_buffer("bias", None if bias is None else bias.detach().clone())
        self.stride, self.padding = list(conv.stride), list(conv.padding)
        self.dilation, self.groups = list(conv.dilation), conv.groups
        self.activation = activation
        self._packed_weights: dict[tuple[int, ...], torch.Tensor] = {}

    def _apply(self, fn, recurse=True):
        self._packed_weights.clear()  # packed from the weight before the move or cast
        return super()._apply(fn, recurse)

    def _packed_weight(self, x: torch.Tensor) -> torch.Tensor:
        key = tuple(x.shape)  # oneDNN's best layout can depend on the batch too
        if key not in self._packed_weights:
            if len(self._packed_weights) >= MAX_PACKED_SHAPES:
                self._packed_weights.clear()
            self._packed_weights[key] = torch._C._nn.mkldnn_reorder_conv2d_weight(
                self.weight.to_mkldnn(), self.padding, self.stride, self.dilation, self.groups, list(x.shape)
            )
        return self._packed_weights[key]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if onednn_usable(x):
            return torch.ops.mkldnn._convolution_pointwise(
                x, self._packed_weight(x), self.bias, self.padding, self.stride, self.dilation, self.groups,
                self.activation, [], "",
            )
        output = F.conv2d(x, self.weight, self.bias, self.stride, self.padding, self.dilation, self.groups)
        return ACTIVATIONS[self.activation](output)


def _residual_convolutions(block: Union[BasicBlock, Bottleneck]) -> nn.Sequential:
    """The block's residual branch ``F_tr`` as folded convolutions, ReLU inside all but the last."""
    names = ("conv1", "conv2") if isinstance(block, BasicBlock) else ("conv1", "conv2", "conv3")
    return nn.Sequential(*(
        FoldedConvolution(getattr(block, name), getattr(block, "bn" + name[-1]),
                          "relu" if index < len(names) - 1 else "none")
        for index, name in enumerate(names)
    ))


class PackedASABlock(nn.Module):
    """An :class:`~asanet.networks.ASABlock` for inference: folded convolutions, fused aggregation.

    Shapes:
        forward: ``paths (2B, C, H, W)`` (``[X_S; X_D]``) or ``(B, C, H, W)`` with
        ``identical_paths`` -> ``[X_S'; X_D'] (2B, C', H', W')``, or ``X_S' (B, C', H', W')``
        alone with ``static_only``.
    """

    def __init__(self, asa_block: ASABlock) -> None:
        super().__init__()
        block, attention = asa_block.block, asa_block.attention
        self.residual = _residual_convolutions(block)
        self.shortcut = None
        if block.downsample is not None:
            self.shortcut = FoldedConvolution(block.downsample[0], block.downsample[1])
        self.attention = nn.Sequential(
            FoldedConvolution(attention.squeeze),
            FoldedConvolution(attention.excite[0], activation="relu"),
            FoldedConvolution(attention.excite[2], activation="sigmoid"),
        )

    def forward(self, paths: torch.Tensor, identical_paths: bool = False, static_only: bool = False) -> torch.Tensor:
        residual = self.residual(paths)  # U
        shortcut = paths if self.shortcut is None else self.shortcut(paths)
        mask = self.attention(residual)  # M
        batch = paths.shape[0] if identical_paths else paths.shape[0] // 2
        outputs = _empty_like_batch(residual, batch if static_only else 2 * batch)
        if identical_paths:
            # U_S = U_D = U, M_S = M_D = M: X_S' = relu(shortcut + 2 M U), X_D' = relu(shortcut + 2 (1 - M) U).
            torch.addcmul(shortcut, mask, residual, value=2.0, out=outputs[:batch])
            if not static_only:
                torch.addcmul(shortcut, 1.0 - mask, residual, value=2.0, out=outputs[batch:])
            return outputs.relu_()
        static_residual, dynamic_residual = residual[:batch], residual[batch:]
        static = torch.addcmul(shortcut[:batch], mask[:batch], static_residual, out=outputs[:batch])
        static.addcmul_(mask[batch:], dynamic_residual)  # shortcut + U_{S->S} + U_{D->S}
        if not static_only:
            dynamic = torch.addcmul(shortcut[batch:], 1.0 - mask[:batch], static_residual, out=outputs[batch:])
            dynamic.addcmul_(1.0 - mask[batch:], dynamic_residual)  # shortcut + U_{S->D} + U_{D->D}
        return outputs.relu_()


def _empty_like_batch(like: torch.Tensor, batch: int) -> torch.Tensor:
    """An uninitialised ``(batch, *like.shape[1:])`` tensor in ``like``'s memory format."""
    channels_last = like.is_contiguous(memory_format=torch.channels_last) and not like.is_contiguous()
    memory_format = torch.channels_last if channels_last else torch.contiguous_format
    return torch.empty((batch, *like.shape[1:]), dtype=like.dtype, device=like.device, memory_format=memory_format)


class PackedEgoMotionPath(nn.Module):
    """:meth:`MotionNet.ego_motion <asanet.networks.MotionNet.ego_motion>` for inference (module docstring).

    A snapshot of ``motion_net``'s weights (eval mode, whatever mode ``motion_net`` is in); run it
    under ``torch.inference_mode()`` or ``torch.no_grad()``. Float32 CPU inputs run oneDNN's
    prepacked convolutions on channels-last features; other dtypes and devices run the same
    rewrites with ``F.conv2d``.

    Args:
        motion_net: an ASANet :class:`~asanet.networks.MotionNet` (ResNet-18 or -50 encoder).

    Shapes:
        forward: ``target, source (B, 3, H, W)`` in ``[0, 1]``, ``H, W`` multiples of 32 ->
        ``(src_T_tgt (B, 4, 4), pose_vector (B, 6))``, as ``MotionNet.ego_motion``.
    """

    def __init__(self, motion_net: MotionNet) -> None:
        super().__init__()
        if not isinstance(motion_net, MotionNet):
            raise TypeError(f"motion_net must be a MotionNet, got {type(motion_net).__name__}")
        encoder, decoder = motion_net.encoder, motion_net.ego_motion_decoder
        self.stem = FoldedConvolution(encoder.conv1, encoder.bn1, "relu")
        self.maxpool = nn.MaxPool2d(encoder.maxpool.kernel_size, encoder.maxpool.stride, encoder.maxpool.padding)
        self.blocks = nn.ModuleList(
            PackedASABlock(block) for layer in (encoder.layer1, encoder.layer2, encoder.layer3, encoder.layer4)
            for block in layer
        )
        self.decoder = nn.Sequential(
            FoldedConvolution(decoder.squeeze, activation="relu"),
            FoldedConvolution(decoder.pose_convs[0], activation="relu"),
            FoldedConvolution(decoder.pose_convs[2], activation="relu"),
            FoldedConvolution(decoder.pose_convs[4]),
        )

    def forward(self, target: torch.Tensor, source: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        check_image_pair(target, source)
        images = torch.cat([target, source], dim=1).contiguous(memory_format=torch.channels_last)
        paths = self.maxpool(self.stem(normalise_images(images)))
        last = len(self.blocks) - 1
        for index, block in enumerate(self.blocks):
            paths = block(paths, identical_paths=index == 0, static_only=index == last)
        pose_vector = POSE_OUTPUT_SCALE * self.decoder(paths).mean(dim=(2, 3))
        return pose_vector_to_matrix(pose_vector), pose_vector
