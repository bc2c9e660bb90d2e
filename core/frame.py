"""The one Frame type every source yields, and the FrameSource protocol.

A Frame is an image (or a synchronised stereo pair) with its timestamp, index and metadata.
The simulated cell, a replayed recording and a real camera all produce Frames, so every
pipeline, sink and view works with any of them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterator, Protocol, runtime_checkable

import numpy as np


@dataclass
class Frame:
    """One captured frame.

    Attributes:
        index: frame number in the stream, from 0.
        t_s: capture time in seconds since the stream started.
        image: the (left) image, HxW grey or HxWx3 **BGR** (OpenCV order), uint8 or uint16.
        right: the right image of a stereo pair, same shape and type, else None.
        meta: per-frame metadata, JSON-serialisable. Known keys:
            ``T_base_flange`` (4x4 list, mm) robot pose, ``encoder_mm`` travel position,
            ``source`` (str), ``scene`` (str), ``truth`` (dict of simulator ground truth).
    """

    index: int
    t_s: float
    image: np.ndarray
    right: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def is_stereo(self) -> bool:
        return self.right is not None

    @property
    def size(self) -> tuple[int, int]:
        """Image size as (width, height) in px."""
        h, w = self.image.shape[:2]
        return (w, h)


@runtime_checkable
class FrameSource(Protocol):
    """A stream of Frames. Iterate it, or call ``read()`` until it returns None.

    Sources are context managers; ``close()`` releases the device or file.
    """

    name: str
    nominal_fps: float

    def read(self) -> Frame | None: ...

    def close(self) -> None: ...

    def __iter__(self) -> Iterator[Frame]: ...
