"""Descriptor matching of paper 002 section 5.4: Euclidean distance (Eq. 19) and the ratio test.

A left keypoint is matched to its nearest right keypoint when the distance to the nearest is
less than ``ratio`` (0.6 in the paper) times the distance to the second nearest. A right
keypoint claimed by several left keypoints keeps only its best (smallest distance) match, so
the result is one-to-one.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class Matches:
    """Putative matches: indices into the left/right keypoints, distances, ratios (M,)."""

    left: np.ndarray
    right: np.ndarray
    distance: np.ndarray
    ratio: np.ndarray

    def __len__(self) -> int:
        return int(len(self.left))

    def select(self, idx: np.ndarray) -> "Matches":
        return Matches(self.left[idx], self.right[idx], self.distance[idx], self.ratio[idx])


def match_ratio(desc_left: np.ndarray, desc_right: np.ndarray, ratio: float = 0.6) -> Matches:
    """Nearest-neighbour matching with Lowe's ratio test on Euclidean distances (Eq. 19).

    Args:
        desc_left, desc_right: (N1, D), (N2, D) float32 descriptors.
        ratio: accept when d1 < ratio * d2.
    """
    empty = Matches(np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0))
    a = np.ascontiguousarray(desc_left, np.float32)
    b = np.ascontiguousarray(desc_right, np.float32)
    if len(a) == 0 or len(b) < 2:
        return empty
    bf = cv2.BFMatcher(cv2.NORM_L2, crossCheck=False)
    knn = bf.knnMatch(a, b, k=2)
    rows = [(m[0].queryIdx, m[0].trainIdx, m[0].distance, m[1].distance) for m in knn if len(m) == 2]
    if not rows:
        return empty
    arr = np.array(rows, float)
    q, t, d1, d2 = arr[:, 0].astype(int), arr[:, 1].astype(int), arr[:, 2], arr[:, 3]
    r = d1 / np.maximum(d2, 1e-12)
    ok = r < ratio
    q, t, d1, r = q[ok], t[ok], d1[ok], r[ok]
    # One-to-one: for every right point keep the left point with the smallest distance.
    order = np.lexsort((d1, t))
    first = np.ones(len(order), bool)
    first[1:] = t[order][1:] != t[order][:-1]
    keep = np.sort(order[first])
    return Matches(q[keep], t[keep], d1[keep], r[keep])
