"""asanet: self-supervised monocular depth and ego-motion in dynamic scenes (ASANet, CoRL 2020).

The layers, each using only the ones above it in this list (tests/test_layers.py checks it):

    geometry   SE(3)/Sim(3), trajectories, Umeyama alignment, KITTI odometry metrics (Eigen)
    ops        fused C++ operators (inverse warp, SSIM, photometric error, auto-select, geometric
               error, motion-field poses) and their pure-PyTorch references
    metrics    depth, moving-object mask and ego-motion direction metrics (imports no other
               asanet module)
    networks   ResNet encoders, DepthNet, the ASA block, ASANet encoder, MotionNet, and
               DepthMotionSystem, the networks of a training step or of inference
    losses     the self-supervised objective of the three phases
    data       synthetic dynamic scenes, KITTI raw / odometry and video loaders, augmentation
    train      configuration, the trainer, validation, checkpoints
    eval       trained models for inference, the KITTI depth and odometry protocols, export
    demo       the main job: synthetic data, three-phase training, evaluation, report
    ablation   the paper's ablation over seeds: rows of configuration overlays, trained and
               evaluated with one budget, reported as a table and learning curves
    cli        the ``asanet`` command (each layer adds its subcommands from its ``commands`` module;
               ``bench`` adds ``asanet bench``)

Below them all, the private helpers the layers share: ``_validation`` (input checks), ``_atomic``
(files written atomically), ``_native`` (loading the C++ modules), ``_arguments`` and
``_progress`` (the commands' argument types and progress line).

Conventions (pixels, intrinsics, depth, poses, trajectories) are those of docs/conventions.md; the
operators are described in docs/operators.md, the method in docs/method.md and the evaluation
in docs/evaluation.md.
"""

__version__ = "0.1.0"
