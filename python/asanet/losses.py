"""The self-supervised objective of ASANet (paper §3.2-3.4; docs/method.md, losses).

View synthesis (paper eq. 1): each source frame ``I_s`` is warped into the target view with the
target depth and either the ego-motion ``T`` (rigid) or the motion field ``T^F`` (per pixel),
and compared with the target ``I_t``. Every term is built on :mod:`asanet.ops` (one formula,
one home):

- photometric error ``pe`` (eq. 2, :func:`asanet.ops.photometric_error`), per-pixel minimum over
  sources and auto-mask (eq. 3-4, :func:`asanet.ops.auto_select`);
- geometric error ``ge`` (eq. 5-6, :func:`asanet.ops.geometric_error`) between the target depth
  seen from the source camera and the source depth sampled at the warped pixels; warping
  ``(I_s, D_s)`` as the two parts of one :func:`asanet.ops.inverse_warp` gives both samples in one
  pass, without concatenating them, and its backward computes no gradient for the image (data);
- first-order edge-aware disparity smoothness ``L_ds`` (eq. 7, :func:`disparity_smoothness`);
- second-order motion-field smoothness ``L_fs`` (eq. 8, :func:`motion_field_smoothness`) on
  the flow of the motion-field warp (eq. 9);
- the auto-selecting rule between ego-motion and motion field (eq. 10-13).

The phases (eq. 14-16): phase 1 ``L_pe + λ_G L_ge + λ_D L_ds`` with the rigid warp only;
phase 2 ``L_pe(T^F) + λ_G L_ge(T^F) + λ_F L_fs`` with the motion-field warp only; phase 3
``L_pe^M + λ_G L_ge^M + λ_F L_fs + λ_D L_ds`` with auto-selecting. Each of the ``num_scales``
decoder outputs is upsampled to the input resolution before warping (Monodepth2) and the
per-scale losses are averaged; the disparity smoothness of scale ``s`` is computed at that
scale's own resolution on the image area-resized to it, weighted ``1 / 2^s``.

Equation numbers are those of the paper, counted in order from the view synthesis (eq. 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import torch
import torch.nn.functional as F

from . import ops
from ._validation import check_integer, check_real, check_shape, check_tensor
from .networks.depth import MAX_DEPTH, MIN_DEPTH, disp_to_depth

#: Phases of the schedule (paper §3.4): 1 rigid, 2 motion field only, 3 auto-selecting.
PHASES = (1, 2, 3)

#: Names of the loss terms reported by :class:`Objective` (each averaged over the scales); a
#: motion-field regulariser is reported where its weight is positive.
TERM_NAMES = (
    "photometric", "geometric", "disparity_smoothness", "motion_smoothness", "motion_sparsity",
    "motion_group_smoothness",
)


@dataclass(frozen=True)
class ObjectiveConfig:
    """Weights and switches of the objective (paper §4.2 values by default).

    Attributes:
        geometric_weight: ``λ_G`` of the geometric consistency term; 0 disables it (and the
            source depths are then not needed).
        motion_smoothness_weight: ``λ_F`` of the motion-field smoothness.
        disparity_smoothness_weight: ``λ_D`` of the disparity smoothness.
        motion_sparsity_weight: weight of :func:`motion_field_sparsity` on the motion-field
            residuals (phases 2 and 3; not in the paper, 0 there): it keeps the field at the
            ego-motion wherever the ego-motion explains the pixel.
        motion_group_smoothness_weight: weight of :func:`motion_field_group_smoothness` on the
            residuals (phases 2 and 3; not in the paper, 0 there): a piecewise-constant field,
            one motion per object.
        eta: margin of the auto-selecting test (eq. 10), > 0; 1.2 prefers the ego-motion.
        auto_select_pe_floor, auto_select_ge_floor: ``ε_p, ε_g >= 0`` added to every error the
            auto-selecting rule compares (phase 3; not in the paper, 0 there), so that eq. 10
            reads ``[pe_r + ε_p > η (pe_d + ε_p)] · [ge_r + ε_g > η (ge_d + ε_g)]``: where both errors
            are near zero (flat surfaces, whose error is rounding), a field that differs from the
            ego-motion by a hair no longer counts as a 20 % better explanation. Errors well above
            the floor keep the paper's test; the minima, the auto-mask and the loss are unchanged
            (the floor is added to the identity error too and taken off the selected errors).
        num_scales: decoder scales that enter the loss (1-4), finest first.
        ssim_weight: ``α`` of the photometric error (eq. 2).
        auto_mask: use Monodepth2's auto-mask (pixels the unwarped source explains better are
            dropped). :meth:`Objective.__call__` can switch it off per step (warm-up).
        auto_mask_ego_motion: whether the pixels the auto-mask drops are dropped for the ego-motion
            too (Monodepth2, the paper). False: they still train the ego-motion (not the depth)
            through their rigid photometric error with the depth detached, added to the
            ``photometric`` term. Measured on the synthetic data: with the pixels dropped for the
            ego-motion too, its rotation drifts (pixels a rotation error moves are explained better
            by the unwarped source, so they drop out and nothing corrects it; docs/training.md).
        padding_mode: ``"border"`` (Monodepth2) or ``"zeros"`` sampling outside the source.
        min_depth, max_depth: range of the disparity-to-depth map, metres.
    """

    geometric_weight: float = 0.1
    motion_smoothness_weight: float = 1e-3
    disparity_smoothness_weight: float = 1e-3
    motion_sparsity_weight: float = 0.0
    motion_group_smoothness_weight: float = 0.0
    eta: float = 1.2
    auto_select_pe_floor: float = 0.0
    auto_select_ge_floor: float = 0.0
    num_scales: int = 4
    ssim_weight: float = 0.85
    auto_mask: bool = True
    auto_mask_ego_motion: bool = True
    padding_mode: str = "border"
    min_depth: float = MIN_DEPTH
    max_depth: float = MAX_DEPTH

    def __post_init__(self) -> None:
        for name in ("geometric_weight", "motion_smoothness_weight", "disparity_smoothness_weight",
                     "motion_sparsity_weight", "motion_group_smoothness_weight", "auto_select_pe_floor",
                     "auto_select_ge_floor"):
            check_real(name, getattr(self, name), 0)
        check_real("eta", self.eta, 0, low_open=True)
        if check_integer("num_scales", self.num_scales, 1) > 4:
            raise ValueError(f"num_scales must be an int in 1..4, got {self.num_scales!r}")
        check_real("ssim_weight", self.ssim_weight, 0, 1)
        if self.padding_mode not in ("border", "zeros"):
            raise ValueError(f"padding_mode must be 'border' or 'zeros', got {self.padding_mode!r}")
        for name in ("auto_mask", "auto_mask_ego_motion"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if not 0.0 < self.min_depth < self.max_depth:
            raise ValueError(f"need 0 < min_depth < max_depth, got {self.min_depth}, {self.max_depth}")


@dataclass
class ObjectiveResult:
    """What one evaluation of the objective returns.

    Attributes:
        loss: scalar total loss of the phase (differentiable).
        terms: each term of :data:`TERM_NAMES` averaged over scales (detached scalars; a term the
            phase does not use is absent).
        auto_mask: ``(B, 1, H, W)`` ``M_auto`` of the finest scale (eq. 3).
        dynamic_mask: ``(B, S, H, W)`` ``M_dynamic`` of the finest scale (zeros outside phase 3).
        source_index: ``(B, 1, H, W)`` int64, the source whose error the photometric minimum took
            at the finest scale: ``dynamic_mask`` at that source says whether the pixel was warped
            with the motion field (:func:`selected_dynamic_mask`).
        warped: ``(B, S, 3, H, W)`` the selected warp of each source at the finest scale (rigid in
            phase 1, motion field in phase 2, per-pixel choice in phase 3), detached.
        pe_rigid: ``(B, 1, H, W)`` ``min_s pe`` of the rigid warp at the finest scale (None in
            phase 2), detached: with ``pe_selected`` it shows what auto-selecting changes.
        pe_selected: ``(B, 1, H, W)`` ``min_s`` of the error the phase optimises, detached.
        used_auto_mask: whether the auto-mask was applied (else ``auto_mask`` is all ones).
    """

    loss: torch.Tensor
    terms: dict[str, torch.Tensor] = field(default_factory=dict)
    auto_mask: Optional[torch.Tensor] = None
    dynamic_mask: Optional[torch.Tensor] = None
    source_index: Optional[torch.Tensor] = None
    warped: Optional[torch.Tensor] = None
    pe_rigid: Optional[torch.Tensor] = None
    pe_selected: Optional[torch.Tensor] = None
    used_auto_mask: bool = True


def _check_map(name: str, tensor: object, channels: Optional[int] = None) -> torch.Tensor:
    """A floating-point ``(B, C, H, W)`` tensor (with ``channels`` channels when given)."""
    check_tensor(name, tensor, (4,))
    check_shape(name, tensor, ("B", "C" if channels is None else channels, "H", "W"))
    return tensor


def map_mean(error_map: torch.Tensor) -> torch.Tensor:
    """The mean of a per-pixel error map, as ``error_map.sum() / error_map.numel()``.

    On the CPU the same value as ``error_map.mean()``, bit for bit (torch divides the sum), and
    the same gradient, ``1/N`` everywhere; but the gradient reaches the map as one value broadcast
    over it, which :func:`asanet.ops.auto_select`'s backward reads as it is, where the backward of
    ``mean()`` writes out a full tensor of ``1/N`` first (2 MB a map at 640x192, B = 4; the
    training-shaped photometric path took 0.98x the time).
    """
    return error_map.sum() / error_map.numel()


def disparity_smoothness(disparity: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware first-order smoothness of the mean-normalised disparity (paper eq. 7).

    ``d* = d / mean(d)`` per image; ``L_ds = mean|∂x d*| e^{-mean_c |∂x I|} + mean|∂y d*| e^{-mean_c |∂y I|}``
    with forward differences (Monodepth2's ``get_smooth_loss`` on the normalised disparity).

    Args:
        disparity: ``(B, 1, h, w)`` disparity (DepthNet's sigmoid output) at one scale.
        image: ``(B, 3, h, w)`` the image at the same resolution, in ``[0, 1]``.

    Returns:
        Scalar loss (a direction in which the map is one pixel long contributes 0).
    """
    _check_map("disparity", disparity, 1)
    _check_map("image", image)
    if image.shape[0] != disparity.shape[0] or image.shape[-2:] != disparity.shape[-2:]:
        raise ValueError(
            f"image must match disparity in batch and size, got {tuple(image.shape)} and {tuple(disparity.shape)}"
        )
    normalised = disparity / (disparity.mean(dim=(2, 3), keepdim=True) + 1e-7)
    loss = disparity.new_zeros(())
    for dim in (3, 2):  # x, then y; a direction of length 1 has no differences and adds nothing
        length = disparity.shape[dim]
        if length < 2:
            continue
        gradient = (normalised.narrow(dim, 0, length - 1) - normalised.narrow(dim, 1, length - 1)).abs()
        edges = (image.narrow(dim, 0, length - 1) - image.narrow(dim, 1, length - 1)).abs().mean(1, keepdim=True)
        loss = loss + (gradient * torch.exp(-edges)).mean()
    return loss


def _second_difference(tensor: torch.Tensor, dim: int) -> torch.Tensor:
    """``t[i+1] - 2 t[i] + t[i-1]`` along ``dim`` (length shrinks by 2)."""
    length = tensor.shape[dim]
    return tensor.narrow(dim, 2, length - 2) - 2 * tensor.narrow(dim, 1, length - 2) + tensor.narrow(dim, 0, length - 2)


def motion_field_smoothness(flow: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """Second-order smoothness of the motion-field flow, weighted by the depth (paper eq. 8).

    ``L_fs = mean|∂²x F| e^{-|∂²x D|} + mean|∂²y F| e^{-|∂²y D|}`` with central second
    differences; the mean runs over both flow channels and all interior pixels.

    Args:
        flow: ``(B, 2, H, W)`` warping flow ``F = coords - (u, v)`` of the motion field (eq. 9),
            pixels.
        depth: ``(B, 1, H, W)`` target depth ``D`` (metres) at the same resolution, at least 3x3.

    Returns:
        Scalar loss.
    """
    _check_map("flow", flow, 2)
    _check_map("depth", depth, 1)
    if depth.shape[0] != flow.shape[0] or depth.shape[-2:] != flow.shape[-2:]:
        raise ValueError(f"depth must match flow in batch and size, got {tuple(depth.shape)} and {tuple(flow.shape)}")
    if min(flow.shape[-2:]) < 3:
        raise ValueError(f"flow must be at least 3x3 for second differences, got {tuple(flow.shape)}")
    flow_x, flow_y = _second_difference(flow, 3), _second_difference(flow, 2)
    depth_x, depth_y = _second_difference(depth, 3), _second_difference(depth, 2)
    return (flow_x.abs() * torch.exp(-depth_x.abs())).mean() + (flow_y.abs() * torch.exp(-depth_y.abs())).mean()


def _per_image_magnitude(field_map: torch.Tensor) -> torch.Tensor:
    """``(B, C, 1, 1)`` mean absolute value of each image's channels, detached: the scale that
    makes the motion-field regularisers the same for a field and its multiple."""
    return field_map.abs().mean(dim=(2, 3), keepdim=True).detach()


def motion_field_sparsity(residual: torch.Tensor) -> torch.Tensor:
    """Square-root sparsity of a motion-field residual, normalised by its mean magnitude.

    Per image and channel ``c``, with ``m_c = mean_p |ΔT_c(p)|`` held constant (no gradient):
    ``L_sp = mean_{c, p} 2 m_c sqrt(|ΔT_c(p)| / m_c + 1)``. Its gradient with respect to
    ``|ΔT_c(p)|`` is ``1 / sqrt(|ΔT_c(p)| / m_c + 1)``: about 1 where the residual is small against
    its mean (an L1 pull towards the ego-motion) and smaller where it is large (the few pixels that
    move on their own are hardly held back), whatever the field's overall magnitude. The idea of
    Li et al. 2020 ("Unsupervised Monocular Depth Learning in Dynamic Scenes").

    Args:
        residual: ``(B, C, h, w)`` residual (e.g. ``ΔT``, ``C = 6``) at one scale.

    Returns:
        Scalar loss; 0 for a zero residual.
    """
    _check_map("residual", residual)
    magnitude = residual.abs()
    mean = _per_image_magnitude(residual)
    return (2.0 * mean * torch.sqrt(magnitude / (mean + 1e-12) + 1.0)).mean()


def motion_field_group_smoothness(residual: torch.Tensor) -> torch.Tensor:
    """Total-variation smoothness of a motion-field residual normalised by its mean magnitude.

    ``r = ΔT / m`` per image and channel (``m`` as in :func:`motion_field_sparsity`, no gradient),
    then ``L_gs = mean_{c, p} sqrt(∂x r_c(p)² + ∂y r_c(p)² + ε)`` with forward differences over the
    pixels that have both neighbours: an L1 penalty on the field's edges, which favours a field that
    is constant over each moving object (one rigid motion per object) with sharp borders.

    Args:
        residual: ``(B, C, h, w)`` residual at one scale, at least 2x2.

    Returns:
        Scalar loss; 0 (up to ``sqrt(ε)``, ``ε = 1e-12``) for a constant residual.
    """
    _check_map("residual", residual)
    if min(residual.shape[-2:]) < 2:
        raise ValueError(f"residual must be at least 2x2 for differences, got {tuple(residual.shape)}")
    normalised = residual / (_per_image_magnitude(residual) + 1e-12)
    height, width = residual.shape[-2:]
    d_x = normalised[..., : height - 1, 1:] - normalised[..., : height - 1, : width - 1]
    d_y = normalised[..., 1:, : width - 1] - normalised[..., : height - 1, : width - 1]
    return torch.sqrt(d_x.square() + d_y.square() + 1e-12).mean()


def _plus(tensor: Optional[torch.Tensor], value: float) -> Optional[torch.Tensor]:
    """``tensor + value`` (None stays None)."""
    return None if tensor is None else tensor + value


def selected_dynamic_mask(dynamic_mask: torch.Tensor, source_index: torch.Tensor) -> torch.Tensor:
    """``(B, 1, H, W)`` ``M_dynamic`` of the target as the objective uses it: the auto-selecting
    decision (eq. 10) of the source whose error the per-pixel minimum took (eq. 11-13), i.e. 1
    where the target pixel's loss came from the motion-field warp.

    Args:
        dynamic_mask: ``(B, S, H, W)`` per-source ``M_dynamic`` (:class:`ObjectiveResult`).
        source_index: ``(B, 1, H, W)`` int64 source index of the photometric minimum.
    """
    return dynamic_mask.gather(1, source_index)


def pixel_flow(coords: torch.Tensor) -> torch.Tensor:
    """Optical flow ``coords - (u, v)`` of a warp (``(B, 2, H, W)``, pixels, integer centres)."""
    _check_map("coords", coords, 2)
    _, _, height, width = coords.shape
    grid = ops.reference.pixel_grid(height, width, coords.dtype, coords.device)  # rows u, v, 1
    return coords - grid[:2].reshape(2, height, width)


def _upsample(tensor: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear upsampling to ``size`` (Monodepth2's ``align_corners=False``); identity at that size."""
    if tuple(tensor.shape[-2:]) == size:
        return tensor
    return F.interpolate(tensor, size=size, mode="bilinear", align_corners=False)


def _upsample_each(tensors: Sequence[torch.Tensor], size: tuple[int, int]) -> list[torch.Tensor]:
    """:func:`_upsample` of each ``(B, C, h, w)`` tensor (one shape), as one call on their
    concatenation when there is anything to resize (bitwise the values of one call each)."""
    if tuple(tensors[0].shape[-2:]) == size or len(tensors) == 1:
        return [_upsample(tensor, size) for tensor in tensors]
    return list(_upsample(torch.cat(list(tensors)), size).split(tensors[0].shape[0]))


def _downsample(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Area resize of an image to a decoder scale (an average over each 2^s x 2^s cell)."""
    if tuple(image.shape[-2:]) == size:
        return image
    return F.interpolate(image, size=size, mode="area")


def _check_per_source_scales(name: str, per_source, count: int, scales: int, channels=None) -> None:
    """``per_source`` holds, for each of ``count`` sources, at least ``scales`` maps."""
    if per_source is None or len(per_source) != count:
        raise ValueError(f"{name} must hold one list of maps per source ({count}), got {type(per_source).__name__}")
    for index, per_scale in enumerate(per_source):
        if len(per_scale) < scales:
            raise ValueError(f"{name}[{index}] must hold at least {scales} scales, got {len(per_scale)}")
        if channels is not None:
            for scale, tensor in enumerate(per_scale[:scales]):
                _check_map(f"{name}[{index}][{scale}]", tensor, channels)


def check_objective_inputs(phase: int, inputs, config: ObjectiveConfig, uses_geometric: bool) -> None:
    """Raises ``ValueError`` naming the first argument of ``inputs`` (an :class:`ObjectiveInputs`)
    that does not fit ``phase`` and ``config``."""
    if phase not in PHASES:
        raise ValueError(f"phase must be 1, 2 or 3, got {phase!r}")
    target, sources = _check_map("target", inputs.target, 3), inputs.sources
    if not isinstance(sources, (list, tuple)) or not sources:
        raise ValueError(f"sources must be a non-empty list of (B, 3, H, W) images, got {type(sources).__name__}")
    for index, source in enumerate(sources):
        _check_map(f"sources[{index}]", source, 3)
        if source.shape != target.shape:
            raise ValueError(
                f"sources[{index}] must have the target's shape {tuple(target.shape)}, got {tuple(source.shape)}"
            )
    count, scales = len(sources), config.num_scales
    if not isinstance(inputs.src_T_tgt, (list, tuple)) or len(inputs.src_T_tgt) != count:
        raise ValueError(
            f"src_T_tgt must hold one (B, 4, 4) pose per source ({count}), got {type(inputs.src_T_tgt).__name__}"
        )
    if len(inputs.target_disparities) < scales:
        raise ValueError(f"target_disparities must hold at least {scales} scales, got {len(inputs.target_disparities)}")
    if uses_geometric and (inputs.source_disparities is None or len(inputs.source_disparities) != count):
        raise ValueError(f"source_disparities must hold the disparities of each of the {count} sources "
                         "when geometric_weight > 0")
    if uses_geometric:
        _check_per_source_scales("source_disparities", inputs.source_disparities, count, scales)
    if phase in (2, 3):
        if inputs.motion_residuals is None or len(inputs.motion_residuals) != count:
            raise ValueError(f"phase {phase} needs motion_residuals for each of the {count} sources")
        _check_per_source_scales("motion_residuals", inputs.motion_residuals, count, scales, channels=6)


@dataclass(frozen=True)
class PhaseTerms:
    """Which warps a phase of the schedule optimises (paper eq. 14-16).

    Attributes:
        rigid: the ego-motion warp, and with it DepthNet's smoothness (phases 1 and 3).
        dynamic: the motion-field warp and the field's regularisers (phases 2 and 3).
    The auto-selecting rule (eq. 10-13) runs when both are on.
    """

    rigid: bool
    dynamic: bool

    @property
    def selects(self) -> bool:
        return self.rigid and self.dynamic

    def pick(self, rigid, dynamic, dynamic_mask: torch.Tensor):
        """What the phase uses: the rigid entry, the motion-field one, or the per-pixel choice."""
        if not self.dynamic:
            return rigid
        if not self.rigid:
            return dynamic
        return torch.where(dynamic_mask > 0, dynamic, rigid)


#: The phases of the schedule (paper §3.4): 1 rigid, 2 motion field only, 3 auto-selecting.
PHASE_TERMS = {1: PhaseTerms(rigid=True, dynamic=False), 2: PhaseTerms(rigid=False, dynamic=True),
               3: PhaseTerms(rigid=True, dynamic=True)}


@dataclass
class ObjectiveInputs:
    """What the objective compares, laid out per source (``S`` of them).

    Attributes:
        target: ``(B, 3, H, W)`` un-augmented target image ``I_t`` in ``[0, 1]``.
        sources: ``S`` un-augmented source images ``(B, 3, H, W)``.
        K: ``(B, 3, 3)`` or ``(3, 3)`` intrinsics of the input resolution, pixels.
        target_disparities: DepthNet's disparities of ``I_t``, ``(B, 1, H/2^s, W/2^s)`` per scale.
        source_disparities: per source, its disparities per scale (when ``geometric_weight > 0``).
        src_T_tgt: per source, the ego-motion ``(B, 4, 4)`` (target camera to source camera).
        motion_residuals: per source, the motion-field residuals ``ΔT`` per scale
            ``(B, 6, h, w)`` on the target's pixels (phases 2 and 3).
    """

    target: torch.Tensor
    sources: Sequence[torch.Tensor]
    K: torch.Tensor
    target_disparities: Sequence[torch.Tensor]
    source_disparities: Optional[Sequence[Sequence[torch.Tensor]]]
    src_T_tgt: Sequence[torch.Tensor]
    motion_residuals: Optional[Sequence[Sequence[torch.Tensor]]] = None

    @classmethod
    def of_batch(cls, batch: dict, outputs) -> "ObjectiveInputs":
        """A batch of snippets (``image``, ``image_prev``, ``image_next``, ``K``: the un-augmented
        frames the losses compare) and the networks' outputs on it (a
        :class:`~asanet.networks.system.NetworkOutputs`)."""
        return cls(
            batch["image"],
            [batch["image_prev"], batch["image_next"]],
            batch["K"],
            outputs.target_disparities,
            outputs.source_disparities,
            outputs.src_T_tgt,
            outputs.motion_residuals,
        )


@dataclass
class _ScaleErrors:
    """The per-source error maps and warps of one scale, before the selection."""

    errors: dict
    warps: dict
    field_smoothness: list


class Objective:
    """The phase-dependent loss of ASANet over ``S`` sources and several scales (paper eq. 14-16).

    Args:
        config: an :class:`ObjectiveConfig`.
        operators: the module whose ``inverse_warp``, ``photometric_error``, ``geometric_error``,
            ``auto_select`` and ``motion_field_pose`` compute the terms: :mod:`asanet.ops` (default,
            the fused kernels) or :mod:`asanet.ops.reference` (the pure-PyTorch definitions, e.g.
            to check or to time against).

    Call with ``phase`` (1, 2 or 3), then the fields of :class:`ObjectiveInputs` in order
    (``target, sources, K, target_disparities, source_disparities, src_T_tgt, motion_residuals``)
    and ``auto_mask`` (overrides ``config.auto_mask`` for this call, e.g. off during a warm-up);
    or use :meth:`of_batch` with a batch of snippets and the networks' outputs, or
    :meth:`compute` with an :class:`ObjectiveInputs`. Each returns an :class:`ObjectiveResult`;
    no batch size is fixed anywhere: a partial batch works.

    In phase 3 the photometric and geometric gradients reach the motion field only through the
    pixels where ``M_dynamic`` chose it (:func:`asanet.ops.auto_select` routes them), and the
    motion-field smoothness reaches only the motion field (paper eq. 16 lists ``Θ_ASA, Θ_F``): its
    flow comes from a warp of the detached depth.
    """

    def __init__(self, config: Optional[ObjectiveConfig] = None, operators=None) -> None:
        self.config = config if config is not None else ObjectiveConfig()
        self.ops = operators if operators is not None else ops
        for name in ("inverse_warp", "inverse_warp_geometric", "photometric_error", "geometric_error", "auto_select",
                     "motion_field_pose"):
            if not callable(getattr(self.ops, name, None)):
                raise TypeError(f"operators must provide {name} (like asanet.ops), got {self.ops!r}")
        if not isinstance(self.config, ObjectiveConfig):
            raise TypeError(f"config must be an ObjectiveConfig, got {type(self.config).__name__}")

    @property
    def uses_geometric(self) -> bool:
        return self.config.geometric_weight > 0

    def __call__(
        self,
        phase: int,
        target: torch.Tensor,
        sources: Sequence[torch.Tensor],
        K: torch.Tensor,
        target_disparities: Sequence[torch.Tensor],
        source_disparities: Optional[Sequence[Sequence[torch.Tensor]]],
        src_T_tgt: Sequence[torch.Tensor],
        motion_residuals: Optional[Sequence[Sequence[torch.Tensor]]] = None,
        auto_mask: Optional[bool] = None,
    ) -> ObjectiveResult:
        inputs = ObjectiveInputs(target, sources, K, target_disparities, source_disparities, src_T_tgt,
                                 motion_residuals)
        return self.compute(phase, inputs, auto_mask)

    def of_batch(self, phase: int, batch: dict, outputs, auto_mask: Optional[bool] = None) -> ObjectiveResult:
        """The objective of a batch of snippets on the networks' outputs
        (:meth:`ObjectiveInputs.of_batch`): the losses compare the un-augmented frames."""
        return self.compute(phase, ObjectiveInputs.of_batch(batch, outputs), auto_mask)

    def compute(self, phase: int, inputs: ObjectiveInputs, auto_mask: Optional[bool] = None) -> ObjectiveResult:
        """The loss of ``phase`` on ``inputs`` (paper eq. 14-16), averaged over the scales."""
        check_objective_inputs(phase, inputs, self.config, self.uses_geometric)
        terms, config = PHASE_TERMS[phase], self.config
        use_auto_mask = config.auto_mask if auto_mask is None else bool(auto_mask)
        pe_identity = self._identity_errors(inputs) if use_auto_mask else None
        totals = {name: inputs.target.new_zeros(()) for name in TERM_NAMES}
        result = ObjectiveResult(loss=inputs.target.new_zeros(()), used_auto_mask=use_auto_mask)
        for scale in range(config.num_scales):
            depths = self._scale_depths(inputs, scale)
            scale_errors = self._scale_errors(inputs, terms, scale, depths)
            stacked = {key: torch.cat(value, 1) if value else None for key, value in scale_errors.errors.items()}
            selection = self._select(terms, stacked, pe_identity)
            self._add_scale_terms(totals, inputs, terms, scale, depths[0], selection, use_auto_mask)
            if terms.dynamic:
                totals["motion_smoothness"] = totals["motion_smoothness"] + torch.stack(
                    scale_errors.field_smoothness).mean()
                self._add_field_regularisers(totals, inputs.motion_residuals, scale)
            if scale == 0:
                self._record_finest(result, terms, stacked, scale_errors.warps, selection)
        return self._weighted_total(result, totals, terms)

    def _identity_errors(self, inputs: ObjectiveInputs) -> torch.Tensor:
        """``(B, S, H, W)`` identity error ``pe(I_t, I_s)`` of the auto-mask (eq. 3): data only."""
        with torch.no_grad():
            return torch.cat([self.ops.photometric_error(source, inputs.target, self.config.ssim_weight)
                              for source in inputs.sources], 1)

    def _scale_depths(self, inputs: ObjectiveInputs, scale: int) -> list[torch.Tensor]:
        """The target's depth (first) and, with the geometric term, each source's, upsampled to
        the input resolution (one call on their concatenation: a per-image operation)."""
        config = self.config
        disparities = [inputs.target_disparities[scale]]
        if self.uses_geometric:
            disparities += [per_scale[scale] for per_scale in inputs.source_disparities]
        size = tuple(inputs.target.shape[-2:])
        return [disp_to_depth(d, config.min_depth, config.max_depth) for d in _upsample_each(disparities, size)]

    def _scale_errors(self, inputs: ObjectiveInputs, terms: PhaseTerms, scale: int, depths) -> _ScaleErrors:
        """Every warp of every source at one scale: images, ``pe`` and ``ge`` per kind (``rigid``
        with ``T``, ``dynamic`` with ``T^F``), and the motion-field smoothness of each source."""
        config, operators, depth = self.config, self.ops, depths[0]
        size = tuple(inputs.target.shape[-2:])
        residuals = _upsample_each([per[scale] for per in inputs.motion_residuals], size) if terms.dynamic else None
        scale_errors = _ScaleErrors({key: [] for key in ("pe_rigid", "ge_rigid", "pe_dynamic", "ge_dynamic")},
                                    {"rigid": [], "dynamic": []}, [])
        for index, source in enumerate(inputs.sources):
            # With the geometric term the image and the source depth are sampled in one pass; only
            # the depth gets a gradient.
            sampled = (source, depths[1 + index]) if self.uses_geometric else source
            kinds = [("rigid", inputs.src_T_tgt[index])] if terms.rigid else []
            if terms.dynamic:
                kinds.append(("dynamic", operators.motion_field_pose(residuals[index], inputs.src_T_tgt[index])))
                scale_errors.field_smoothness.append(
                    self._field_flow_smoothness(residuals[index], inputs.src_T_tgt[index], depth, inputs.K))
            for kind, pose in kinds:
                image, geometric_error = self._warp(sampled, depth, inputs.K, pose)
                scale_errors.warps[kind].append(image)
                scale_errors.errors[f"pe_{kind}"].append(
                    operators.photometric_error(image, inputs.target, config.ssim_weight))
                if self.uses_geometric:
                    scale_errors.errors[f"ge_{kind}"].append(geometric_error)
        return scale_errors

    def _warp(self, sampled, depth, K, pose):
        """The source image warped into the target (eq. 1) and, with the geometric term, the
        geometric error of eq. 5 (``sampled`` is then ``(image, source depth)``), from one pass
        (``inverse_warp_geometric``); else None for it."""
        if self.uses_geometric:
            (image, _), geometric_error = self.ops.inverse_warp_geometric(sampled, depth, K, pose,
                                                                          self.config.padding_mode)
            return image, geometric_error
        return self.ops.inverse_warp(sampled, depth, K, pose, self.config.padding_mode).warped, None

    def _field_flow_smoothness(self, residual, src_T_tgt, depth, K) -> torch.Tensor:
        """``L_fs`` (eq. 8) of one source's motion field on the flow of its warp (eq. 9).

        ``exp(ΔT) · T`` with a detached ``T`` and the detached depth: ``L_fs`` trains ``Θ_ASA`` and
        ``Θ_F`` only (eq. 16).
        """
        flow_pose = self.ops.motion_field_pose(residual, src_T_tgt.detach())
        flow_warp = self.ops.inverse_warp(depth.detach(), depth.detach(), K, flow_pose, self.config.padding_mode)
        return motion_field_smoothness(pixel_flow(flow_warp.coords), depth.detach())

    def _select(self, terms: PhaseTerms, stacked: dict, pe_identity):
        """The phase's selection (eq. 3-4, 10-13): per-pixel minimum over sources and auto-mask; in
        phase 2 the motion field alone plays the part of the rigid warp (eq. 15), in phase 3 the
        auto-selecting rule chooses per pixel between the two."""
        operators, config = self.ops, self.config
        if not terms.dynamic:
            return operators.auto_select(stacked["pe_rigid"], pe_identity, ge_rigid=stacked["ge_rigid"])
        if not terms.rigid:
            return operators.auto_select(stacked["pe_dynamic"], pe_identity, ge_rigid=stacked["ge_dynamic"])
        pe_floor, ge_floor = config.auto_select_pe_floor, config.auto_select_ge_floor
        if pe_floor == 0 and ge_floor == 0:
            return operators.auto_select(stacked["pe_rigid"], pe_identity, stacked["pe_dynamic"], stacked["ge_rigid"],
                                         stacked["ge_dynamic"], config.eta)
        raised = {key: _plus(value, pe_floor if key.startswith("pe") else ge_floor) for key, value in stacked.items()}
        selection = operators.auto_select(raised["pe_rigid"], _plus(pe_identity, pe_floor), raised["pe_dynamic"],
                                          raised["ge_rigid"], raised["ge_dynamic"], config.eta)
        kept = selection.auto_mask.to(selection.pe.dtype)  # the floor off the selected errors again
        return selection._replace(pe=selection.pe - pe_floor * kept,
                                  ge=None if selection.ge is None else selection.ge - ge_floor * kept)

    def _add_scale_terms(self, totals, inputs, terms, scale, depth, selection, use_auto_mask) -> None:
        """Adds one scale's selected photometric and geometric means and, where the phase trains
        DepthNet, the disparity smoothness of that scale (eq. 7, weighted ``1 / 2^s``)."""
        config = self.config
        totals["photometric"] = totals["photometric"] + map_mean(selection.pe)
        if terms.rigid and use_auto_mask and not config.auto_mask_ego_motion:
            totals["photometric"] = totals["photometric"] + self._dropped_pixels_ego_motion_error(
                inputs, depth, selection.auto_mask)
        if self.uses_geometric:
            totals["geometric"] = totals["geometric"] + map_mean(selection.ge)
        if terms.rigid and config.disparity_smoothness_weight > 0:
            disparity = inputs.target_disparities[scale]
            image = _downsample(inputs.target, (disparity.shape[-2], disparity.shape[-1]))
            totals["disparity_smoothness"] = (
                totals["disparity_smoothness"] + disparity_smoothness(disparity, image) / 2**scale
            )

    def _add_field_regularisers(self, totals, motion_residuals, scale) -> None:
        """Adds the sparsity and group smoothness of every source's residual at its own scale
        (:func:`motion_field_sparsity`, :func:`motion_field_group_smoothness`), where weighted."""
        config = self.config
        per_source = [per[scale] for per in motion_residuals]
        if config.motion_sparsity_weight > 0:
            totals["motion_sparsity"] = totals["motion_sparsity"] + torch.stack(
                [motion_field_sparsity(residual) for residual in per_source]).mean()
        if config.motion_group_smoothness_weight > 0:
            totals["motion_group_smoothness"] = totals["motion_group_smoothness"] + torch.stack(
                [motion_field_group_smoothness(residual) for residual in per_source]).mean()

    def _record_finest(self, result: ObjectiveResult, terms: PhaseTerms, stacked: dict, warps: dict,
                       selection) -> None:
        """Fills the finest scale's masks, warps and error maps of ``result`` (all detached)."""
        result.auto_mask = selection.auto_mask.detach()
        result.dynamic_mask = selection.dynamic_mask.detach()
        result.source_index = selection.pe_index.detach()
        stacked_warps = {kind: torch.stack(images, 1).detach() if images else None for kind, images in warps.items()}
        result.warped = terms.pick(stacked_warps["rigid"], stacked_warps["dynamic"], result.dynamic_mask.unsqueeze(2))
        if terms.rigid:
            result.pe_rigid = stacked["pe_rigid"].detach().amin(1, keepdim=True)
        selected = terms.pick(stacked["pe_rigid"], stacked["pe_dynamic"], result.dynamic_mask)
        result.pe_selected = selected.detach().amin(1, keepdim=True)  # before the auto-mask

    def _weighted_total(self, result: ObjectiveResult, totals: dict, terms: PhaseTerms) -> ObjectiveResult:
        """``result`` with the phase's terms averaged over the scales and their weighted sum."""
        config = self.config
        weights = {"photometric": 1.0}
        if self.uses_geometric:
            weights["geometric"] = config.geometric_weight
        if terms.rigid:
            weights["disparity_smoothness"] = config.disparity_smoothness_weight
        if terms.dynamic:
            weights["motion_smoothness"] = config.motion_smoothness_weight
            for name, weight in (("motion_sparsity", config.motion_sparsity_weight),
                                 ("motion_group_smoothness", config.motion_group_smoothness_weight)):
                if weight > 0:
                    weights[name] = weight
        loss = result.loss
        for name, weight in weights.items():
            term = totals[name] / config.num_scales
            result.terms[name] = term.detach()
            loss = loss + weight * term
        result.loss = loss
        return result

    def _dropped_pixels_ego_motion_error(self, inputs: ObjectiveInputs, depth, auto_mask) -> torch.Tensor:
        """``mean((1 - M_auto) min_s pe(I_t, I_s<T_s, D detached>))``: the pixels the auto-mask dropped
        train the ego-motion, not the depth (``auto_mask_ego_motion=False``)."""
        config, operators = self.config, self.ops
        errors = []
        for source, pose in zip(inputs.sources, inputs.src_T_tgt):
            warp = operators.inverse_warp(source, depth.detach(), inputs.K, pose, config.padding_mode)
            errors.append(operators.photometric_error(warp.warped, inputs.target, config.ssim_weight))
        dropped = 1.0 - auto_mask.detach().to(inputs.target.dtype)
        return (dropped * torch.cat(errors, 1).amin(1, keepdim=True)).mean()
