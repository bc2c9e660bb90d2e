"""``weldscope profile``: 3-D laser profiles (mm) from images, with the camera and light plane.

    weldscope profile --camera camera.json --plane plane.json frame_*.png --out points.csv
    weldscope profile --camera camera.json --plane plane.json frame_*.png --out points.csv --ply scan.ply --step-mm 0.2

CSV columns: ``image,u,v,x_mm,y_mm,z_mm,intensity,width_px,flags`` - one row per stripe point,
x/y/z in the camera frame (mm); ``--sensor`` adds ``xs_mm,ys_mm,zs_mm`` in the sensor frame
(docs/laser.md). ``--ply`` writes the points as a PLY cloud: in the camera frame, or with
``--step-mm`` as a scan in the sensor frame (image k shifted by k x step along the travel).
The plane file must come from the same camera calibration (checked). The line direction is
found per image (``--orientation auto``, the default: per column when the line runs closer to
horizontal, per row otherwise); ``--orientation horizontal`` forces the profile-sensor layout and
warns when the image's line runs the other way.
"""
from __future__ import annotations

import argparse
import io
import json
import sys
from dataclasses import replace

import numpy as np

from core.errors import InputError


def _handler(args: argparse.Namespace) -> int:
    from app.commands.stripe import stripe_params_from_args
    from core.calib.camera_file import load_camera_calibration
    from core.calib.detect import read_image
    from core.io.atomic import write_text_atomic
    from core.io.pointcloud import write_ply
    from core.laser.plane_file import load_light_plane
    from core.laser.profile import reconstruct_profile, sensor_frame
    from core.laser.scan import ScanAssembler
    from core.laser.stripe import extract_stripe

    cam = load_camera_calibration(args.camera).camera
    lp = load_light_plane(args.plane, camera=cam)
    params = stripe_params_from_args(args)
    T = sensor_frame(lp.plane)
    buf = io.StringIO()
    cols = ["image", "u", "v", "x_mm", "y_mm", "z_mm", "intensity", "width_px", "flags"]
    if args.sensor:
        cols += ["xs_mm", "ys_mm", "zs_mm"]
    buf.write(",".join(cols) + "\n")
    scan = ScanAssembler(T, mode="encoder") if args.step_mm else None
    cloud, inten, summary = [], [], []
    for k, path in enumerate(args.images):
        img = read_image(path)
        h, w = img.shape[:2]
        cam.check_size((w, h), what=f"image {path}")
        st = extract_stripe(img, params)
        if params.orientation != "auto":
            other = extract_stripe(img, replace(params, orientation="auto"))
            if other.orientation != st.orientation and len(other) > len(st):
                print(f"weldscope profile: warning: {path}: the line runs {other.orientation}ly in this image "
                      f"({len(other)} points that way, {len(st)} {st.orientation}); --orientation {params.orientation} "
                      "reads it across the line. Use --orientation auto.", file=sys.stderr)
        prof = reconstruct_profile(cam, lp.plane, st, T)
        if len(prof) == 0:
            print(f"weldscope profile: warning: {path}: no laser line found; no points.", file=sys.stderr)
        name = str(path).replace(",", "_")
        for i in range(len(prof)):
            (u, v), (x, y, z) = prof.uv[i], prof.points_cam[i]
            row = [name, f"{u:.4f}", f"{v:.4f}", f"{x:.5f}", f"{y:.5f}", f"{z:.5f}", f"{prof.intensity[i]:.1f}",
                   f"{prof.width_px[i]:.3f}", str(int(prof.flags[i]))]
            if args.sensor:
                row += [f"{c:.5f}" for c in prof.points_sensor[i]]
            buf.write(",".join(row) + "\n")
        if scan is not None:
            scan.add(prof, {"encoder_mm": k * args.step_mm}, index=k)
        else:
            cloud.append(prof.points_cam)
            inten.append(prof.intensity)
        summary.append({"image": str(path), "points": len(prof)})
    n_total = sum(s["points"] for s in summary)
    if n_total == 0:
        raise InputError("No laser line was found in any image; nothing was written. Check the exposure and the laser.")
    write_text_atomic(args.out, buf.getvalue())
    if args.ply:
        if scan is not None:
            write_ply(args.ply, scan.cloud(), scan.intensity(), comment="frame sensor scan (mm)")
        else:
            write_ply(args.ply, np.vstack(cloud), np.concatenate(inten), comment="frame camera (mm)")
    if args.json:
        print(json.dumps({"out": str(args.out), "ply": args.ply, "images": summary, "points": n_total}, indent=2))
    else:
        print(f"{n_total} points from {len(summary)} images -> {args.out}" + (f", {args.ply}" if args.ply else ""))
    return 0


def register(subparsers) -> None:
    from app.commands.stripe import add_stripe_options

    p = subparsers.add_parser("profile", help="3-D laser profiles (mm) from images with the camera and light plane.",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("images", nargs="+", metavar="IMAGE", help="laser-line images")
    p.add_argument("--camera", required=True, metavar="CAMERA.json", help="camera calibration file")
    p.add_argument("--plane", required=True, metavar="PLANE.json", help="light-plane calibration file")
    p.add_argument("--out", required=True, metavar="POINTS.csv", help="CSV file to write")
    p.add_argument("--sensor", action="store_true", help="add sensor-frame columns xs_mm, ys_mm, zs_mm")
    p.add_argument("--ply", metavar="CLOUD.ply", help="also write the points as a PLY point cloud")
    p.add_argument("--step-mm", type=float, default=None, help="travel per image (mm): assemble a scan (sensor frame)")
    p.add_argument("--json", action="store_true", help="print a summary as JSON")
    add_stripe_options(p)  # orientation auto: a vertical line is read per row, not as a horizontal feature
    p.set_defaults(func=_handler)
