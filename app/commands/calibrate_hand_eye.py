"""``weldscope calibrate hand-eye``: where the camera sits on the robot flange (or in the cell).

    weldscope calibrate hand-eye --camera camera.json --images DIR --poses poses.csv \
        --pose-format kuka-abc [--setup eye-in-hand|eye-to-hand] --out handeye.json

``poses.csv`` has the header ``image,x,y,z,a,b,c[,d]`` (mm, then the convention's angles in
degrees or the quaternion w,x,y,z); each row names the image of that pose in DIR. See
docs/hand-eye.md for the conventions and the output file. ``--simulate DIR`` first writes a
simulated session (images, poses.csv, camera.json) into DIR and calibrates from it.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.errors import CalibrationError, InputError

DEFAULT_TARGET = "chessboard_9x6_7mm"


@dataclass
class LoadedSession:
    """Poses and board detections read from disk, ready for ``calibrate_hand_eye``."""

    T_base_flange: list[np.ndarray]
    views: list
    skipped: list[str] = field(default_factory=list)  #: "name: reason" of views that were not used
    unused_images: list[str] = field(default_factory=list)
    images: list = field(default_factory=list)  #: the used images (only with keep_images=True)


def load_session(camera, images_dir: str | Path, poses_csv: str | Path, pose_format: str, spec, progress=None,
                 keep_images: bool = False) -> LoadedSession:
    """Read the pose CSV, the images it names, and detect the board in each.

    Views whose board is not found (or whose orientation is ambiguous) are skipped with the
    reason; a missing image file or a wrong image size is an error naming the file.
    """
    from core.calib.detect import IMAGE_EXTENSIONS, detect_target, read_image
    from core.calib.hand_eye import BoardView
    from core.calib.robot_poses import read_pose_csv
    from core.progress import report

    images_dir = Path(images_dir)
    if not images_dir.is_dir():
        raise InputError(f"The image folder {images_dir} does not exist.")
    rows = read_pose_csv(poses_csv, pose_format)
    Tb, views, skipped, kept = [], [], [], []
    for k, row in enumerate(rows):
        path = images_dir / row.image
        if not path.is_file():
            raise InputError(f"{poses_csv}, line {row.line}: image '{row.image}' is not in {images_dir}.")
        img = read_image(path)
        h, w = img.shape[:2]
        camera.check_size((w, h), what=f"image {path.name}")
        det = detect_target(img, spec, name=row.image, diagnose=True)
        if not det.found:
            skipped.append(f"{row.image}: board not found ({det.message or 'no detection'})")
        elif det.orientation_ambiguous:
            skipped.append(f"{row.image}: board orientation is ambiguous (symmetric board); use a board with "
                           "an even x odd number of squares or a ChArUco board")
        else:
            Tb.append(row.T_base_flange)
            views.append(BoardView(det.image_points, det.object_points, row.image))
            if keep_images:
                kept.append(img)
        report(progress, 0.5 * (k + 1) / len(rows), f"Detected {k + 1}/{len(rows)}")
    listed = {r.image for r in rows}
    unused = sorted(p.name for p in images_dir.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS and p.name not in listed)
    return LoadedSession(Tb, views, skipped, unused, kept)


def write_simulated_session(folder: str | Path, pose_format: str = "kuka-abc", seed: int = 0, n_poses: int = 12,
                            target: str = DEFAULT_TARGET, setup: str = "eye-in-hand", supersample: int = 2) -> dict[str, Path]:
    """Render a simulated session into ``folder``: pose_NN.png, poses.csv, camera.json (sim truth), truth.json.

    ``setup`` "eye-in-hand": the sensor on the flange over a fixed board (scene "hand-eye"; truth
    T_flange_cam, T_base_board, T_flange_tcp); "eye-to-hand": a fixed camera watching a board on the
    flange (``make_eye_to_hand_scene``; truth T_base_cam, T_flange_board). ``supersample`` 1 renders
    4x faster with slightly harder edges (tests).
    """
    import cv2

    from core.calib.camera_file import KIND, SCHEMA_VERSION, save_camera_calibration
    from core.calib.robot_poses import write_pose_csv_text
    from core.io.atomic import write_json_atomic, write_text_atomic
    from core.sim.hand_eye_scene import make_eye_to_hand_scene, make_hand_eye_scene

    if setup not in ("eye-in-hand", "eye-to-hand"):
        raise InputError(f"Unknown setup '{setup}'; use eye-in-hand or eye-to-hand.")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    if setup == "eye-in-hand":
        scene = make_hand_eye_scene(seed=seed, n_poses=n_poses, target=target, supersample=supersample)
        truth = {"setup": setup, "T_flange_cam": scene.robot.T_flange_cam, "T_base_board": scene.T_base_board,
                 "T_flange_tcp": scene.robot.T_flange_tcp, "pose_noise_mm": scene.robot.pose_noise_mm,
                 "pose_noise_deg": scene.robot.pose_noise_deg}
    else:
        scene = make_eye_to_hand_scene(seed=seed, n_poses=n_poses, target=target, supersample=supersample)
        truth = {"setup": setup, "T_base_cam": scene.T_base_cam, "T_flange_board": scene.T_flange_board,
                 "pose_noise_mm": scene.pose_noise_mm, "pose_noise_deg": scene.pose_noise_deg}
    rows = []
    for k in range(scene.n_poses):
        fr = scene.capture(k)
        name = f"pose_{k + 1:02d}.png"
        cv2.imwrite(str(out / name), fr.image)
        rows.append((name, np.asarray(fr.meta["T_base_flange"])))
    write_text_atomic(out / "poses.csv", f"# simulated {setup} session, pose format {pose_format}\n"
                      + write_pose_csv_text(rows, pose_format))
    cam_doc = {"schema_version": SCHEMA_VERSION, "kind": KIND, **scene.camera.to_dict(),
               "rms_px": 0.0, "note": "simulator ground-truth intrinsics"}
    save_camera_calibration(out / "camera.json", cam_doc)
    write_json_atomic(out / "truth.json", truth)
    return {"images": out, "poses": out / "poses.csv", "camera": out / "camera.json", "truth": out / "truth.json"}


def register_calibrate(sub) -> None:
    from core.calib.robot_poses import POSE_FORMATS

    p = sub.add_parser(
        "hand-eye",
        help="Hand-eye calibration: the camera pose on the robot flange (or in the cell) from board images and robot poses.",
        description="Hand-eye calibration from images of a fixed board (eye-in-hand) or of a board held by the robot "
                    "(eye-to-hand), with the robot flange pose of each image in a CSV file "
                    "(header image,x,y,z,a,b,c[,d]; mm and degrees or quaternion w,x,y,z). Runs OpenCV's Tsai, Park, "
                    "Horaud, Andreff and Daniilidis methods, refines jointly on the reprojection error, and writes "
                    "a versioned JSON file (docs/hand-eye.md).",
    )
    p.add_argument("--camera", help="camera calibration file (weldscope calibrate camera)")
    p.add_argument("--images", help="folder with the board images named in poses.csv")
    p.add_argument("--poses", help="pose CSV: image,x,y,z,a,b,c[,d]")
    p.add_argument("--pose-format", choices=POSE_FORMATS, required=True,
                   help="xyzquat / abb-quat: quaternion w,x,y,z; kuka-abc: A,B,C = Rz(A)Ry(B)Rx(C); "
                        "fanuc-wpr: W,P,R = Rz(R)Ry(P)Rx(W); positions in mm, angles in degrees")
    p.add_argument("--setup", choices=("eye-in-hand", "eye-to-hand"), default="eye-in-hand",
                   help="eye-in-hand: camera on the flange, board fixed (default); eye-to-hand: camera fixed, board on the flange")
    p.add_argument("--target", default=DEFAULT_TARGET, help=f"board name or definition .json (default {DEFAULT_TARGET})")
    p.add_argument("--pose-noise-mm", type=float, default=0.1, help="robot pose noise per axis, mm (default 0.1)")
    p.add_argument("--pose-noise-deg", type=float, default=0.02, help="robot orientation noise, deg (default 0.02)")
    p.add_argument("--tcp", default=None,
                   help="torch tip on the flange as x,y,z,a,b,c[,d] in --pose-format (stored for the torch-offset step)")
    p.add_argument("--out", required=True, help="hand-eye file to write (versioned JSON)")
    p.add_argument("--simulate", metavar="DIR", default=None,
                   help="write a simulated session (images, poses.csv, camera.json, truth.json) of --setup into DIR "
                        "first and use it")
    p.add_argument("--max-uncertainty-mm", type=float, default=None,
                   help="refuse when the estimated 1-sigma position uncertainty of the result exceeds this (mm, default "
                        "0.3)")
    p.add_argument("--max-uncertainty-deg", type=float, default=None,
                   help="refuse when the estimated 1-sigma rotation uncertainty of the result exceeds this (deg, default "
                        "0.06)")
    p.add_argument("--force", action="store_true",
                   help="write the file even when the result is not trustworthy (residuals far above the noise, too "
                        "uncertain); not recommended")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def _summary(res, out: Path, session: LoadedSession) -> dict:
    cands = []
    for c in res.candidates:
        d = {"method": c.method, "ok": c.ok, "note": c.note}
        if c.ok:
            r = c.residuals
            d.update(rms_px=r.rms_px, rms_mm=r.rms_mm, rms_deg=r.rms_deg, score=r.score,
                     pose_rms_mm=r.pose_rms_mm, pose_rms_deg=r.pose_rms_deg,
                     T_X=np.asarray(c.T_X).round(6).tolist())
        cands.append(d)
    name = "T_flange_cam" if res.setup == "eye-in-hand" else "T_base_cam"
    return {
        "out": str(out), "setup": res.setup, "method": res.method, "pose_count": res.n_poses,
        name: np.asarray(res.T_X).round(6).tolist(), "residuals": res.residuals.to_dict(),
        "candidates": cands, "skipped_views": session.skipped, "unused_images": session.unused_images,
        "pose_diversity": res.diversity.to_dict(), "notes": res.notes,
        "uncertainty": None if res.uncertainty is None else res.uncertainty.to_dict(),
        "position_scale": res.position_scale, "acceptable": res.acceptable, "problems": list(res.problems),
    }


def _check_out(out: Path) -> None:
    """Refuse an --out that cannot be written before the (long) solve."""
    if out.is_dir():
        raise InputError(f"--out {out} is a folder; give a file name, e.g. {out / 'handeye.json'}.")
    if not out.parent.exists():
        raise InputError(f"--out {out}: the folder {out.parent} does not exist; create it or choose another place.")
    if out.parent.exists() and not out.parent.is_dir():
        raise InputError(f"--out {out}: {out.parent} is not a folder.")


def run(args) -> int:
    from calibration_targets.spec import find_target
    from core.calib.camera_file import load_camera_calibration
    from core.calib.hand_eye import MAX_UNCERTAINTY_DEG, MAX_UNCERTAINTY_MM, calibrate_hand_eye
    from core.calib.pose_diversity import MIN_POSES
    from core.calib.hand_eye_file import result_to_dict, save_hand_eye
    from core.calib.robot_poses import pose_to_T

    _check_out(Path(args.out))
    if args.simulate:
        paths = write_simulated_session(args.simulate, args.pose_format, setup=args.setup, target=args.target)
        args.camera = args.camera or str(paths["camera"])
        args.images = args.images or str(paths["images"])
        args.poses = args.poses or str(paths["poses"])
        if not args.json:
            print(f"simulated session written to {args.simulate} (truth in {paths['truth']})", file=sys.stderr)
    missing = [n for n in ("camera", "images", "poses") if not getattr(args, n)]
    if missing:
        raise InputError("Missing " + ", ".join(f"--{m}" for m in missing) + " (or use --simulate DIR).")
    camera = load_camera_calibration(args.camera).camera
    spec = find_target(args.target)
    tcp = None
    if args.tcp:
        try:
            tcp = pose_to_T([float(v) for v in args.tcp.split(",")], args.pose_format, "--tcp")
        except ValueError:
            raise InputError(f"--tcp '{args.tcp}' must be comma-separated numbers in the {args.pose_format} format.") from None
    session = load_session(camera, args.images, args.poses, args.pose_format, spec)
    n_rows = len(session.views) + len(session.skipped)
    if len(session.views) < MIN_POSES:
        raise CalibrationError(
            f"The board was found in only {len(session.views)} of the {n_rows} images listed in {args.poses} "
            f"({len(session.skipped)} skipped); hand-eye needs at least {MIN_POSES} poses (10 or more recommended). "
            + " ".join(session.skipped[:5]) + (" ..." if len(session.skipped) > 5 else "")
        )
    try:
        res = calibrate_hand_eye(
            session.T_base_flange, session.views, camera, setup=args.setup,
            pose_sigma_mm=args.pose_noise_mm, pose_sigma_deg=args.pose_noise_deg,
            max_uncertainty_mm=MAX_UNCERTAINTY_MM if args.max_uncertainty_mm is None else args.max_uncertainty_mm,
            max_uncertainty_deg=MAX_UNCERTAINTY_DEG if args.max_uncertainty_deg is None else args.max_uncertainty_deg)
    except CalibrationError as exc:
        if session.skipped:
            raise CalibrationError(f"{exc} ({len(session.skipped)} of the {n_rows} images were skipped: "
                                   + "; ".join(session.skipped[:3]) + ")") from None
        raise
    res.notes[:0] = [f"skipped {s}" for s in session.skipped]
    if not res.acceptable and not args.force:
        raise CalibrationError(
            f"Nothing was written: the result ({res.method}) is not trustworthy. " + " ".join(res.problems) +
            (f" Check --pose-format (this run: {args.pose_format}) and that each row of {args.poses} names the image "
             "taken at that pose." if res.residuals.score > 10 else "") +
            " Use --force to write it anyway."
        )
    doc = result_to_dict(res, camera, pose_format=args.pose_format,
                         inputs={"camera": args.camera, "images": args.images, "poses": args.poses, "target": spec.label()},
                         T_flange_tcp=tcp)
    out = save_hand_eye(args.out, doc)
    summary = _summary(res, out, session)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"hand-eye ({res.setup}) from {res.n_poses} poses -> {out}")
    print(f"{'method':26s} {'px rms':>8s} {'mm rms':>8s} {'deg rms':>8s} {'score':>7s}  note")
    for c in res.candidates:
        if c.ok:
            r = c.residuals
            mark = "  <- chosen" if c.method == res.method else ""
            print(f"{c.method:26s} {r.rms_px:8.3f} {r.rms_mm:8.3f} {r.rms_deg:8.4f} {r.score:7.2f}{mark}")
        else:
            print(f"{c.method:26s} {'-':>8s} {'-':>8s} {'-':>8s} {'-':>7s}  {c.note}")
    T = res.T_X
    name = "T_flange_cam" if res.setup == "eye-in-hand" else "T_base_cam"
    print(f"{name} (mm):")
    for row in T:
        print("  " + " ".join(f"{v:11.5f}" for v in row))
    if res.uncertainty is not None:
        u = res.uncertainty
        print(f"uncertainty (1 sigma): position +-{u.position_mm:.3f} mm (x, y, z: "
              + ", ".join(f"{v:.3f}" for v in u.sigma_mm) + f"), rotation +-{u.rotation_deg:.4f} deg")
    if not res.acceptable:
        print("NOT TRUSTWORTHY (written because of --force): " + " ".join(res.problems))
    for n in res.notes:
        print(f"note: {n}")
    return 0
