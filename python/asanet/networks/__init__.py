"""Networks of ASANet (docs/method.md, networks): ResNet encoders, DepthNet, the ASA block and encoder, MotionNet,
and the system of them that training and inference run (:class:`DepthMotionSystem`).

Images are ``(B, 3, H, W)`` floats in ``[0, 1]`` with ``H, W`` multiples of 32; every network
normalises them inside. Poses follow docs/conventions.md, poses (``src_T_tgt``, 6-vectors ``(rx, ry, rz, tx, ty, tz)``).
"""

from .asa import ASABlock, ASANetEncoder, SpatialAttention
from .decoder import MultiScaleDecoder
from .depth import DepthNet, disp_to_depth
from .inference import compile_for_inference, fuse_for_inference
from .motion import FIELD_KINDS, FIELD_ROLES, EgoMotionDecoder, EgoMotionPath, MotionFieldDecoder, MotionNet, PoseNet
from .motion_field import motion_field_src_T_tgt
from .packed import FoldedConvolution, PackedASABlock, PackedEgoMotionPath
from .resnet import BasicBlock, Bottleneck, ResNetEncoder, read_torchvision_resnet
from .system import DepthMotionSystem, NetworkOutputs, run_networks

__all__ = [
    "ASABlock",
    "ASANetEncoder",
    "BasicBlock",
    "Bottleneck",
    "DepthMotionSystem",
    "DepthNet",
    "EgoMotionDecoder",
    "FIELD_KINDS",
    "FIELD_ROLES",
    "EgoMotionPath",
    "FoldedConvolution",
    "MotionFieldDecoder",
    "MotionNet",
    "MultiScaleDecoder",
    "NetworkOutputs",
    "PackedASABlock",
    "PackedEgoMotionPath",
    "PoseNet",
    "ResNetEncoder",
    "SpatialAttention",
    "compile_for_inference",
    "disp_to_depth",
    "fuse_for_inference",
    "motion_field_src_T_tgt",
    "read_torchvision_resnet",
    "run_networks",
]
