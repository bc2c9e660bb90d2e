"""``weldscope stereo ...``: sub-commands come from ``app/commands/stereo_<name>.py``."""
from app.commands._group import register_group


def register(subparsers) -> None:
    register_group(subparsers, "stereo", "Stereo tools (triangulate pixel pairs through a calibration).",
                   "register_stereo", "stereo_")
