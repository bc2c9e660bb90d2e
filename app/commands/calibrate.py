"""``weldscope calibrate KIND ...``: kinds come from ``app/commands/calibrate_<kind>.py``."""
from app.commands._group import register_group


def register(subparsers) -> None:
    register_group(subparsers, "calibrate", "Compute a calibration from images (camera, light-plane, hand-eye, preset-stereo).",
                   "register_calibrate", "calibrate_")
