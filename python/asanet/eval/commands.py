"""``asanet eval-depth``, ``eval-odometry``, ``predict``, ``odometry`` and ``export``: a trained
checkpoint on benchmarks, on the user's own images and videos, and out to ``torch.export``."""

from __future__ import annotations

import argparse
import math
import sys
from functools import partial
from pathlib import Path
from typing import Optional

from .._arguments import parse_size, path_argument, positive_int, positive_number
from .._progress import ProgressLine
from ..geometry.commands import add_file_arguments
from ..metrics import DEPTH_METRIC_NAMES

#: Horizontal field of view assumed for a video without intrinsics, degrees (announced as a guess).
GUESSED_FIELD_OF_VIEW = 60.0


def _progress(label: str, quiet: bool) -> Optional[ProgressLine]:
    """A progress line counting frames, or None with ``--quiet``."""
    return None if quiet else ProgressLine(label, "frames")


def _add_checkpoint(parser: argparse.ArgumentParser, required: bool = True) -> None:
    parser.add_argument("--checkpoint", required=required, type=path_argument, metavar="CKPT",
                        help="a checkpoint of `asanet train` (RUN/checkpoints/last.pt), or its run folder")
    parser.add_argument("--device", default="cpu", help="cpu (default) or cuda")


def _add_frames_in_and_out(parser: argparse.ArgumentParser, what: str) -> None:
    """The arguments of the commands that run a checkpoint over the user's frames."""
    _add_checkpoint(parser)
    parser.add_argument("input", type=path_argument, help=what)
    parser.add_argument("--out", required=True, type=path_argument, help="output folder")
    parser.add_argument("--max-frames", type=positive_int, help="at most this many frames of a folder or video")
    parser.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def _add_intrinsics(parser: argparse.ArgumentParser, guess: bool) -> None:
    """The camera arguments of ``predict`` and ``odometry`` (``guess``: and the field-of-view guess)."""
    parser.add_argument("--intrinsics", type=path_argument, help="intrinsics file of the original frames "
                        "(fx fy cx cy, a 3x3 K, or a KITTI calib)")
    for name in ("fx", "fy", "cx", "cy"):
        parser.add_argument(f"--{name}", type=float, help=f"intrinsic {name} of the original frames, pixels")
    if guess:
        parser.add_argument("--fov", type=positive_number, help="horizontal field of view in degrees for the guess "
                            f"(default {GUESSED_FIELD_OF_VIEW:g})")
    parser.add_argument("--match-training-camera", action="store_true",
                        help="crop the frames so that, resized to the network input, their focal lengths and "
                        "principal point are the training camera's (needs the intrinsics)")


def _model(args: argparse.Namespace):
    from .model import load_model

    if args.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ValueError(f"--device {args.device}: torch sees no CUDA device")
    return load_model(args.checkpoint, args.device)


def _refuse_existing(paths, overwrite: bool) -> None:
    """Raises FileExistsError naming the first of ``paths`` that exists, unless ``overwrite``."""
    if overwrite:
        return
    for path in paths:
        if Path(path).exists():
            raise FileExistsError(f"{path} exists; pass --overwrite to replace it")


def _write_json(path: Optional[Path], data: dict) -> None:
    if path is not None:
        from .._atomic import write_json_atomic

        write_json_atomic(path, data)


# --- eval-depth ------------------------------------------------------------------------------
def _depth_line(name: str, result: dict) -> str:
    metrics = result["median_scaled"]
    cells = "  ".join(f"{key} {metrics[key]:.4f}" for key in DEPTH_METRIC_NAMES)
    return f"{name:<8} {cells}"


def run_eval_depth(args: argparse.Namespace) -> int:
    data = args.data
    if not data.is_dir():
        raise FileNotFoundError(f"--data: folder not found: {data}")
    odometry_layout = (data / "sequences").is_dir()
    if odometry_layout and args.split is not None:
        raise ValueError("--split is for KITTI raw folders; this is a KITTI odometry-layout folder (use --sequences)")
    if not odometry_layout and args.split is None:
        raise ValueError(f"--data {data} is not in the KITTI odometry layout (no sequences/); for KITTI raw "
                         "pass --split FILE (e.g. Monodepth2's splits/eigen/test_files.txt)")
    if not odometry_layout and args.sequences:
        raise ValueError("--sequences is for KITTI odometry-layout folders; KITTI raw takes --split")
    model = _model(args)
    if odometry_layout:
        from ..data import KittiOdometryDataset
        from ..train.validation import validate

        dataset = KittiOdometryDataset(data, args.sequences or None, size=model.size)
        summary = validate(model.system, model.config.objective, dataset, range(len(dataset)), model.device)
        if not summary["depth_ground_truth"]:
            raise ValueError(f"{data}: the sequences have no ground-truth depth (sequences/NN/depth/*.png)")
        regions = {region: result for region, result in summary["depth"].items() if result["images"]}
        result = {"layout": "odometry", "sequences": dataset.sequences, "snippets": len(dataset), **regions,
                  **{name: {key: summary[f"{name}_{key}"] for key in ("precision", "recall", "iou", "share")}
                     for name in ("dynamic", "attention")},
                  "movers_share": summary["movers_share"]}
    else:
        from .kitti_depth import evaluate_kitti_depth

        regions = {"all": evaluate_kitti_depth(model, data, args.split, args.gt_depth,
                                               progress=_progress("eval-depth", args.quiet))}
        result = {"layout": "kitti_raw", **regions}
    print(f"depth of {model.source} on {data} (median-scaled; unscaled and scale ratios in --json)")
    for name, region in regions.items():
        print(_depth_line(name, region))
    all_pixels = regions["all"]
    print(f"unscaled abs_rel {all_pixels['unscaled']['abs_rel']:.4f}; scale ratio median "
          f"{all_pixels['scale_ratio_median']:.3f}, std {all_pixels['scale_ratio_std']:.3f}; "
          f"{all_pixels['images']} images")
    for name, label in (("dynamic", "M_dynamic"), ("attention", "ASA attention")):
        if result.get(name) and not math.isnan(result[name]["iou"]):
            found = result[name]
            print(f"{label}  precision {found['precision']:.3f}  recall {found['recall']:.3f}  "
                  f"IoU {found['iou']:.3f}  selects {100 * found['share']:.1f} % of the pixels "
                  f"(true movers {100 * result['movers_share']:.1f} %)")
    _write_json(args.json, {"checkpoint": model.source, "data": str(data), **result})
    return 0


# --- eval-odometry ---------------------------------------------------------------------------
def run_eval_odometry(args: argparse.Namespace) -> int:
    if args.checkpoint is None:
        if args.gt is None or args.est is None:
            raise ValueError("give GT and EST trajectory files, or --checkpoint CKPT --data DIR --sequences NN")
        if args.data is not None or args.sequences:
            raise ValueError("--data and --sequences go with --checkpoint, not with trajectory files")
        from ..geometry.commands import run_files

        return run_files(args)
    if args.gt is not None:
        raise ValueError("--checkpoint evaluates a model on --data; it takes no trajectory files")
    if args.data is None or not args.sequences:
        raise ValueError("--checkpoint needs --data DIR (KITTI odometry layout) and --sequences NN [NN ...]")
    from ..geometry import align_trajectories, write_trajectory
    from ..geometry.commands import format_metrics
    from ..geometry.plot import draw_top_view
    from .odometry import evaluate_odometry

    model = _model(args)
    results = {}
    for sequence in args.sequences:
        result = evaluate_odometry(model, args.data, sequence, progress=_progress(f"sequence {sequence}", args.quiet))
        metrics = result["metrics"]
        print(f"sequence {sequence} ({model.source}, 7-DoF aligned)")
        print(format_metrics(metrics))
        print(f"ATE 5-frame   {metrics['ate_5frame']:.4f} m  (std {metrics['ate_5frame_std']:.4f}; "
              "Monodepth2's protocol)")
        results[sequence] = metrics
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            write_trajectory(args.out / f"{sequence}.txt", result["est"], "kitti")
            aligned = align_trajectories(result["gt"], result["est"], "7dof")
            draw_top_view(args.out / f"{sequence}.png", [aligned.gt[:, :3, 3], aligned.est[:, :3, 3]],
                          labels=("ground truth", "estimate (7-DoF aligned)"),
                          title=f"sequence {sequence}: t_err {metrics['t_err']:.2f} %  ATE {metrics['ate']:.3f} m")
    _write_json(args.json, {"checkpoint": model.source, "data": str(args.data), "sequences": results})
    return 0


# --- predict ---------------------------------------------------------------------------------
def _frames_of(source: Path, max_frames: Optional[int]):
    """``[(name, uint8 RGB (H, W, 3))]`` of an image, a folder of frames or a video file."""
    from ..data.images import read_image
    from ..data.video import FRAME_EXTENSIONS, decode_video

    if source.is_dir():
        paths = sorted(p for p in source.iterdir() if p.suffix.lower() in FRAME_EXTENSIONS)
        if not paths:
            raise ValueError(f"{source} holds no images ({', '.join(FRAME_EXTENSIONS)})")
        paths = paths[:max_frames] if max_frames else paths
        return [(path.stem, lambda path=path: read_image(path)) for path in paths]
    if not source.is_file():
        raise FileNotFoundError(f"input not found: {source}")
    if source.suffix.lower() in FRAME_EXTENSIONS:
        return [(source.stem, lambda: read_image(source))]
    frames, _ = decode_video(source, None, max_frames)
    return [(f"frame_{index:06d}", lambda frame=frame: frame) for index, frame in enumerate(frames)]


def resolve_intrinsics(args: argparse.Namespace, width: int, height: int, guess: bool = True) -> tuple:
    """``(K (3, 3), how)`` from ``--intrinsics``, ``--fx --fy --cx --cy``, or a field-of-view guess
    (``guess``; else ``(None, "not given")``)."""
    import numpy as np

    from ..data.calibration import intrinsics_from_values, read_intrinsics_file

    values = (args.fx, args.fy, args.cx, args.cy)
    if args.intrinsics is not None:
        if any(value is not None for value in values):
            raise ValueError("give --intrinsics FILE or --fx --fy --cx --cy, not both")
        return read_intrinsics_file(args.intrinsics), f"from {args.intrinsics}"
    if any(value is not None for value in values):
        if any(value is None for value in values):
            raise ValueError("--fx, --fy, --cx and --cy go together: give all four")
        return intrinsics_from_values(values, "--fx/--fy/--cx/--cy"), "from --fx/--fy/--cx/--cy"
    if not guess:
        return None, "not given"
    fov = args.fov if args.fov is not None else GUESSED_FIELD_OF_VIEW
    focal = 0.5 * width / math.tan(math.radians(fov) / 2)
    K = np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return K, f"GUESSED from a horizontal field of view of {fov:g} degrees"


def _camera_of_frames(args: argparse.Namespace, model, frames, guess: bool) -> tuple:
    """The frames' camera checked against the model's training camera, and the frames cropped to
    its view with ``--match-training-camera``: ``(frames, K, how, CameraCheck, crop or None)``.

    Prints each of the check's warnings to stderr.
    """
    from .camera import check_camera, crop_intrinsics, training_view_crop

    first = frames[0][1]()
    height, width = first.shape[:2]
    K, how = resolve_intrinsics(args, width, height, guess)
    guessed = how.startswith("GUESSED")
    crop = None
    if args.match_training_camera:
        if K is None or guessed:
            raise ValueError("--match-training-camera needs the frames' intrinsics: --intrinsics FILE or "
                             "--fx --fy --cx --cy")
        if model.camera is None:
            raise ValueError(f"--match-training-camera: {model.source} records no training camera")
        crop = training_view_crop(K, (width, height), model.size, model.camera["K"])
        x0, y0, crop_width, crop_height = crop
        frames = [(name, lambda load=load: load()[y0:y0 + crop_height, x0:x0 + crop_width]) for name, load in frames]
        K, width, height = crop_intrinsics(K, x0, y0), crop_width, crop_height
    check = check_camera(None if guessed else K, (width, height), model.size, model.camera)
    for warning in check.warnings:
        print(f"asanet {args.command}: warning: {warning}", file=sys.stderr)
    return frames, K, how, check, crop


def _camera_record(check, K, how: str, crop) -> dict:
    """The camera entries of ``predict.json`` / ``odometry.json``."""
    record = check.as_dict()
    record.update({"intrinsics": None if K is None else K.tolist(), "intrinsics_source": how,
                   "crop": None if crop is None else dict(zip(("x0", "y0", "width", "height"), crop))})
    return record


def run_predict(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from .._atomic import write_json_atomic, write_npy_atomic
    from ..data.snippets import to_tensor_image
    from .pictures import depth_picture, write_picture

    frames = _frames_of(args.input, args.max_frames)
    targets = [(args.out / f"{name}_depth.png", args.out / f"{name}_depth.npy") for name, _ in frames]
    info_path = args.out / "predict.json"
    _refuse_existing([path for pair in targets for path in pair] + [info_path], args.overwrite)
    model = _model(args)
    frames, K, how, check, crop = _camera_of_frames(args, model, frames, guess=False)
    args.out.mkdir(parents=True, exist_ok=True)
    progress = _progress("predict", args.quiet)
    for number, ((name, load), (png, npy)) in enumerate(zip(frames, targets), start=1):
        image = np.ascontiguousarray(load())
        with torch.inference_mode():
            depth = model.depth(to_tensor_image(image)[None])[0, 0].cpu().numpy().astype(np.float32)
        write_npy_atomic(npy, depth)
        write_picture(png, depth_picture(depth))
        if progress is not None:
            progress(number, len(frames))
    write_json_atomic(info_path, {"input": str(args.input), "checkpoint": model.source, "frames": len(frames),
                                  **_camera_record(check, K, how, crop)})
    where = "the crop to the training view" if crop is not None else "their own size"
    print(f"wrote depth of {len(frames)} frame(s) at {where} to {args.out} (*_depth.png magma, "
          "*_depth.npy float32 metres up to the monocular scale)")
    return 0


# --- odometry --------------------------------------------------------------------------------
def run_odometry(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from .._atomic import write_json_atomic
    from ..data.snippets import to_tensor_image
    from ..geometry import write_trajectory
    from ..geometry.plot import draw_top_view

    frames = _frames_of(args.input, args.max_frames)
    if len(frames) < 2:
        raise ValueError(f"{args.input}: odometry needs at least 2 frames, got {len(frames)}")
    trajectory_path, plot_path, info_path = (args.out / name for name in ("trajectory.txt", "trajectory.png",
                                                                           "odometry.json"))
    _refuse_existing([trajectory_path, plot_path, info_path], args.overwrite)
    height, width = frames[0][1]().shape[:2]
    resolve_intrinsics(args, width, height, True)  # bad intrinsics refused before the checkpoint is read
    model = _model(args)
    frames, K, how, check, crop = _camera_of_frames(args, model, frames, guess=True)
    if how.startswith("GUESSED"):
        print(f"asanet odometry: no intrinsics given; {how}: fx = fy = {K[0, 0]:.1f} px, centre "
              f"({K[0, 2]:.1f}, {K[1, 2]:.1f}). Pass --intrinsics or --fx/--fy/--cx/--cy if you know them.",
              file=sys.stderr)

    def tensors():
        for _, load in frames:
            yield to_tensor_image(np.ascontiguousarray(load()))

    with torch.inference_mode():
        poses = model.trajectory(tensors(), progress=_progress("odometry", args.quiet), total=len(frames))
    args.out.mkdir(parents=True, exist_ok=True)
    timestamps = np.arange(len(poses), dtype=np.float64) / args.fps
    write_trajectory(trajectory_path, poses, args.format, timestamps=timestamps if args.format == "tum" else None)
    draw_top_view(plot_path, [poses[:, :3, 3]], labels=("estimate (monocular scale)",),
                  title=f"{args.input.name}: {len(poses)} frames")
    write_json_atomic(info_path, {"input": str(args.input), "checkpoint": model.source, "frames": len(poses),
                                  "format": args.format, "fps": args.fps, **_camera_record(check, K, how, crop)})
    print(f"wrote {len(poses)} poses ({args.format}, camera-to-world, monocular scale) to {trajectory_path}, "
          f"the top view to {plot_path}")
    return 0


# --- export ----------------------------------------------------------------------------------
def run_export(args: argparse.Namespace) -> int:
    from .export import export_model

    targets = [args.out / name for name in ("depth.pt2", "vo.pt2", "export.json")]
    _refuse_existing(targets, args.overwrite)
    model = _model(args)
    report = export_model(model, args.out, size=args.size)
    for name, entry in report["programs"].items():
        print(f"{name}: {entry['file']}  inputs {entry['inputs']}  "
              f"max |exported - eager| {entry['max_difference']:.2e}")
    print(f"wrote {args.out / 'export.json'}")
    return 0


def register(subparsers) -> None:
    """Adds ``eval-depth``, ``eval-odometry``, ``predict``, ``odometry`` and ``export``."""
    for add in (_add_eval_depth, _add_eval_odometry, _add_predict, _add_odometry, _add_export):
        add(subparsers)


def _add_eval_depth(subparsers) -> None:
    depth = subparsers.add_parser(
        "eval-depth", help="depth metrics of a checkpoint: KITTI Eigen split or synthetic / odometry-layout data",
        description=(
            "KITTI raw (Monodepth2 layout) with --split and the ground truth of `asanet export-gt-depth`: the Eigen "
            "protocol (Garg crop, 1e-3 < gt < 80 m, per-image median scaling, 7 metrics averaged per image). A "
            "KITTI odometry-layout folder with depth/ (`asanet synth`): the same metrics on all, static and "
            "moving-object pixels, and M_dynamic against the true masks (docs/evaluation.md)."
        ),
    )
    _add_checkpoint(depth)
    depth.add_argument("--data", required=True, type=path_argument,
                       help="KITTI raw folder, or a KITTI odometry-layout folder")
    depth.add_argument("--sequences", nargs="+", metavar="NN", help="odometry layout: sequences (default all)")
    depth.add_argument("--split", type=path_argument, help="KITTI raw: split file, lines '<date>/<drive> <frame> l|r'")
    depth.add_argument("--gt-depth", type=path_argument, help="KITTI raw: exported ground truth (default gt_depths.npz "
                       "beside the split file)")
    depth.add_argument("--json", type=path_argument, help="write every metric (median-scaled, unscaled, ratios) here")
    depth.add_argument("--quiet", action="store_true", help="no progress line")
    depth.set_defaults(run=run_eval_depth)


def _add_eval_odometry(subparsers) -> None:
    odometry_eval = subparsers.add_parser(
        "eval-odometry", help="odometry errors: of trajectory files, or of a checkpoint on sequences",
        description=(
            "Either GT EST: evaluates an estimated trajectory file against ground truth (both relative to their "
            "first frame, the estimate aligned, Umeyama Sim(3) by default; TUM files associated by timestamp). Or "
            "--checkpoint CKPT --data DIR --sequences NN: chains the model's frame-to-frame ego-motion over each "
            "sequence and evaluates it after 7-DoF alignment, with Monodepth2's 5-frame ATE too. Prints KITTI "
            "segment errors (t_err %, r_err deg/100 m), ATE and RPE (docs/evaluation.md)."
        ),
    )
    add_file_arguments(odometry_eval)
    _add_checkpoint(odometry_eval, required=False)
    odometry_eval.add_argument("--data", type=path_argument, help="with --checkpoint: a KITTI odometry-layout folder")
    odometry_eval.add_argument("--sequences", nargs="+", metavar="NN", help="with --checkpoint: sequences to run")
    odometry_eval.add_argument("--out", type=path_argument,
                               help="with --checkpoint: write NN.txt (KITTI) and NN.png here")
    odometry_eval.add_argument("--quiet", action="store_true", help="no progress line")
    odometry_eval.set_defaults(run=run_eval_odometry)


def _add_predict(subparsers) -> None:
    predict = subparsers.add_parser(
        "predict", help="depth of an image, a folder of frames or a video (colour PNG + .npy per frame)",
        description="Runs DepthNet on every frame and writes NAME_depth.png (disparity in magma) and "
        "NAME_depth.npy (float32 depth, metres up to the monocular scale) at the input resolution, and "
        "OUT/predict.json. Given the camera's intrinsics, rescales them to the network input and warns where they "
        "differ from the training camera's (the networks learn that camera); --match-training-camera crops the "
        "frames to its view first.",
    )
    _add_frames_in_and_out(predict, "an image, a folder of images, or a video file")
    _add_intrinsics(predict, guess=False)
    predict.set_defaults(run=run_predict)


def _add_odometry(subparsers) -> None:
    odometry = subparsers.add_parser(
        "odometry", help="camera trajectory of a video or a folder of frames (KITTI or TUM file + top view)",
        description=(
            "Chains MotionNet's frame-to-frame ego-motion into camera-to-world poses (first frame = identity, "
            "monocular scale) and writes OUT/trajectory.txt, OUT/trajectory.png and OUT/odometry.json. The "
            "ego-motion network takes no intrinsics but has learned its training camera: the frames' intrinsics (a "
            "file: 3x3 K or a KITTI calib; --fx --fy --cx --cy; else a guess from --fov, announced) are rescaled "
            "to the network input, compared with the training camera (a warning where they differ) and recorded; "
            "--match-training-camera crops the frames to the training camera's view first."
        ),
    )
    _add_frames_in_and_out(odometry, "a video file or a folder of frames (sorted by name)")
    _add_intrinsics(odometry, guess=True)
    odometry.add_argument("--format", choices=("kitti", "tum"), default="kitti", help="trajectory file format")
    odometry.add_argument("--fps", type=positive_number, default=10.0,
                          help="frame rate for TUM timestamps (default 10, KITTI's)")
    odometry.set_defaults(run=run_odometry)


def _add_export(subparsers) -> None:
    export = subparsers.add_parser(
        "export", help="torch.export DepthNet and the VO path of a checkpoint, checked against eager",
        description=(
            "Writes OUT/depth.pt2 (images (B, 3, H, W) in [0, 1] -> depth (B, 1, H, W) metres), OUT/vo.pt2 "
            "((earlier, later) -> later_T_earlier (B, 4, 4) and the pose vector (B, 6)) and OUT/export.json; "
            "each exported program is run against the eager networks and must agree. Load with "
            "torch.export.load(PATH).module()."
        ),
    )
    _add_checkpoint(export)
    export.add_argument("--out", required=True, type=path_argument, help="output folder")
    export.add_argument("--size", type=partial(parse_size, multiple=32, minimum=64),
                        help="input WIDTHxHEIGHT (default: the checkpoint's training size)")
    export.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    export.set_defaults(run=run_export)
