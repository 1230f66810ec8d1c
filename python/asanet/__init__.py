"""asanet: self-supervised monocular depth and ego-motion in dynamic scenes (ASANet, CoRL 2020).

Subpackages:
    ops        fused C++ operators (inverse warp, SSIM, photometric error, auto-select) and their
               pure-PyTorch references
    geometry   SE(3)/Sim(3), trajectories, Umeyama alignment, KITTI odometry metrics (Eigen)
    networks   ResNet encoders, DepthNet, the ASA block, ASANet encoder, MotionNet
    data       synthetic dynamic scenes, KITTI raw / odometry and video loaders

Conventions (pixels, intrinsics, depth, poses, trajectories) are those of docs/conventions.md; the
operators are described in docs/operators.md, the method in docs/method.md and the evaluation
in docs/evaluation.md.
"""

__version__ = "0.1.0"
