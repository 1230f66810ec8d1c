"""Inference-time rewrites: BatchNorm folded into the preceding convolution, channels-last, and
an ahead-of-use ``torch.compile`` of the result.

All are exact up to float rounding. They change the module tree (BatchNorm layers become
``nn.Identity``), so a fused copy is for inference only: it cannot be trained or loaded from a
training checkpoint.
"""

from __future__ import annotations

import copy
from typing import Callable

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from .asa import ASANetEncoder
from .resnet import BasicBlock, Bottleneck, ResNetEncoder

#: ``(conv, bn)`` attribute pairs of the modules whose forward applies ``bn(conv(x))``.
_CONV_BN_PAIRS = {
    BasicBlock: (("conv1", "bn1"), ("conv2", "bn2")),
    Bottleneck: (("conv1", "bn1"), ("conv2", "bn2"), ("conv3", "bn3")),
    ResNetEncoder: (("conv1", "bn1"),),
    ASANetEncoder: (("conv1", "bn1"),),
}


def _fold_pair(module: nn.Module, conv_name: str, bn_name: str) -> None:
    conv, bn = getattr(module, conv_name), getattr(module, bn_name)
    if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
        setattr(module, conv_name, fuse_conv_bn_eval(conv, bn))
        setattr(module, bn_name, nn.Identity())


def fuse_for_inference(model: nn.Module, channels_last: bool = True) -> nn.Module:
    """Returns an eval-mode copy of ``model`` with every ResNet ``conv -> BatchNorm`` folded.

    Folds the stems and residual blocks of :class:`ResNetEncoder` / :class:`ASANetEncoder` (and
    every network built from them) and the ``downsample`` shortcuts, using the running
    statistics. With ``channels_last`` the weights are stored NHWC (feed inputs made with
    ``x.contiguous(memory_format=torch.channels_last)`` for the full benefit; outputs match
    within float rounding either way). ``model`` itself is left unchanged.

    Args:
        model: any module; submodules of the supported types are rewritten.
        channels_last: also convert parameters to ``torch.channels_last``.

    Returns:
        The fused copy, in eval mode, with ``requires_grad=False`` parameters.
    """
    if not isinstance(model, nn.Module):
        raise TypeError(f"model must be a torch.nn.Module, got {type(model).__name__}")
    fused = copy.deepcopy(model).eval()
    for module in fused.modules():
        for conv_name, bn_name in _CONV_BN_PAIRS.get(type(module), ()):
            _fold_pair(module, conv_name, bn_name)
        downsample = getattr(module, "downsample", None)
        if isinstance(module, (BasicBlock, Bottleneck)) and isinstance(downsample, nn.Sequential):
            module.downsample = nn.Sequential(fuse_conv_bn_eval(downsample[0], downsample[1]))
    for parameter in fused.parameters():
        parameter.requires_grad_(False)
    if channels_last:
        fused = fused.to(memory_format=torch.channels_last)
    return fused


def compile_for_inference(model: nn.Module, channels_last: bool = True) -> Callable:
    """``torch.compile`` of :func:`fuse_for_inference`'s copy, with Inductor's weight freezing.

    Freezing treats the (now constant) weights as constants: Inductor pre-packs them for oneDNN and
    fuses each convolution with the element-wise work around it (the ASA blocks' attention
    products, sums and ReLUs), which removes most of the per-operator overhead of the two-path
    encoder. Call the result under ``torch.inference_mode()`` or ``torch.no_grad()``; the first
    call compiles (tens of seconds on a few cores), later calls with the same input shapes reuse
    the compiled code. Feed channels-last inputs when ``channels_last`` is set.

    Args:
        model: the module to compile, e.g. ``EgoMotionPath(motion_net)`` for the VO path.
        channels_last: store the weights NHWC (see :func:`fuse_for_inference`).

    Returns:
        The compiled callable, with the same signature and outputs as ``model``.
    """
    return torch.compile(fuse_for_inference(model, channels_last), options={"freezing": True})
