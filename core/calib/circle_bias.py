"""Perspective (eccentricity) bias of circular calibration targets, and its correction.

A circle on a tilted board images as an ellipse whose centre is *not* the projection of the
circle's centre: the near half of the circle is magnified more than the far half, so the blob
centroid a circle-grid detector measures is shifted away from the true centre's projection,
by up to ~1.5 px on tilted views of large dots. Fitting a camera to those centroids biases the
focal length (0.03-0.05 % on the simulator) and distorts the solution.

Maths (pinhole, normalised image coordinates x = X/Z): a circle of radius R (mm) centred at
(X0, Y0) on the board plane z = 0 has the dual conic C* ~ T diag(R^2, R^2, -1) T^T with T the
translation to (X0, Y0). The plane maps to the normalised image by H = [r1 r2 t] (columns of
R_cam_board and t, mm). The image ellipse's centre is the pole of the line at infinity,
c ~ C_img^-1 e3 = H C* H^T e3, which simplifies to

    c ~ P - (R^2 / P_z) (r1_z r1 + r2_z r2)

with P = X0 r1 + Y0 r2 + t the circle centre in the camera frame (mm) and r1_z, r2_z the z
components of the board axes. Fronto-parallel (r1_z = r2_z = 0) gives c = P: no bias.
The ellipse's second moments follow from the same dual conic. Lens distortion is applied as
a local correction: the centroid of the distorted ellipse is expanded to second order about
its centre (``distorted_centroid_px``: the distortion of the centre, plus the curvature of the
mapping and the change of its area scale across the dot, both weighted by the ellipse's
second moments), and

    bias_px = centroid_px - distort(pi(P))

The neglected terms are 4th order in the dot size; against a densely sampled boundary the
result agrees to 1e-7 px without distortion and to under 1e-3 px with k1 = -0.3 for dots
up to 24 mm across at 250-500 mm and tilts up to 60 deg (biases up to 1.3 px; f = 1538 px,
``tests/core/test_circle_bias.py``); the first-order version (distorting only the ellipse
centre) was off by up to 0.25 px on large dots.

The centroid of a filled ellipse is its geometric centre, and a point-symmetric blur keeps it
there, so this is what blob detectors (``cv2.SimpleBlobDetector``, ``cv2.findCirclesGrid``)
measure.

All functions are pure: arrays in, arrays out. Units: mm for the board and poses
(``T_cam_board`` 4x4, board frame as in ``calibration_targets.spec``), px for images.
"""
from __future__ import annotations

import cv2
import numpy as np

#: Circle-grid kinds whose detected points are blob centroids.
CIRCLE_KINDS = ("circles", "acircles")


def ellipse_moments_normalised(T_cam_board: np.ndarray, centres_mm: np.ndarray,
                               radius_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each circle's image ellipse in undistorted normalised coordinates (pinhole, unitless).

    The image dual conic is ``H C*_board H^T`` with ``H = [r1 r2 t]`` and, per circle,
    ``C*_board ~ T diag(R^2, R^2, -1) T^T``; scaled so that its [2, 2] entry is -1 it reads
    ``[[S - e e^T, -e], [-e^T, -1]]`` with ``e`` the ellipse centre and ``S`` its shape matrix
    ((x - e)^T S^-1 (x - e) <= 1 inside); a uniform ellipse has second moments ``S / 4``.

    Args:
        T_cam_board: 4x4 pose of the board in the camera frame (mm).
        centres_mm: (N, 2) or (N, 3) circle centres in the board frame (mm, z = 0).
        radius_mm: circle radius (mm).

    Returns:
        (ellipse centres (N, 2), second-moment matrices (N, 2, 2), projected circle centres (N, 2)).
    """
    T = np.asarray(T_cam_board, float)
    R, t = T[:3, :3], T[:3, 3]
    xy = np.asarray(centres_mm, float)[:, :2]
    r2 = float(radius_mm) ** 2
    n = len(xy)
    Cb = np.zeros((n, 3, 3))                                   # T diag(R^2, R^2, -1) T^T per circle
    x0, y0 = xy[:, 0], xy[:, 1]
    Cb[:, 0, 0], Cb[:, 1, 1], Cb[:, 2, 2] = r2 - x0 * x0, r2 - y0 * y0, -1.0
    Cb[:, 0, 1] = Cb[:, 1, 0] = -x0 * y0
    Cb[:, 0, 2] = Cb[:, 2, 0] = -x0
    Cb[:, 1, 2] = Cb[:, 2, 1] = -y0
    H = np.column_stack([R[:, 0], R[:, 1], t])
    Ci = np.einsum("ij,njk,lk->nil", H, Cb, H)                  # image dual conic
    Ci = Ci / -Ci[:, 2:3, 2:3]
    e = -Ci[:, :2, 2]
    S = Ci[:, :2, :2] + e[:, :, None] * e[:, None, :]
    P = xy[:, :1] * R[:, 0] + xy[:, 1:2] * R[:, 1] + t           # circle centres, camera frame (mm)
    return e, S / 4.0, P[:, :2] / P[:, 2:3]


def ellipse_centres_normalised(T_cam_board: np.ndarray, centres_mm: np.ndarray,
                               radius_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalised image coordinates of each circle's image-ellipse centre and of
    its projected centre, by the closed form ``c ~ P - (R^2 / P_z)(r1_z r1 + r2_z r2)``.

    Args:
        T_cam_board: 4x4 pose of the board in the camera frame (mm).
        centres_mm: (N, 2) or (N, 3) circle centres in the board frame (mm, z = 0).
        radius_mm: circle radius (mm).

    Returns:
        (ellipse_xy (N, 2), centre_xy (N, 2)), both normalised (X/Z, Y/Z, unitless).
    """
    T = np.asarray(T_cam_board, float)
    R, t = T[:3, :3], T[:3, 3]
    xy = np.asarray(centres_mm, float)[:, :2]
    P = xy[:, :1] * R[:, 0] + xy[:, 1:2] * R[:, 1] + t            # (N, 3) camera frame, mm
    d = R[2, 0] * R[:, 0] + R[2, 1] * R[:, 1]                     # in-plane part of the optical axis
    C = P - (float(radius_mm) ** 2 / P[:, 2:3]) * d
    return C[:, :2] / C[:, 2:3], P[:, :2] / P[:, 2:3]


def _distort(xy: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    """Normalised undistorted (N, 2) -> distorted px (N, 2) with OpenCV's model."""
    pts = np.column_stack([xy, np.ones(len(xy))]).reshape(-1, 1, 3)
    d = np.zeros(5) if dist is None else np.asarray(dist, float).ravel()
    uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.asarray(K, float), d)
    return uv.reshape(-1, 2)


#: Finite-difference step (normalised units, ~2 px at f = 2000 px) for the distortion derivatives.
_FD_STEP = 1e-3


def distorted_centroid_px(K: np.ndarray, dist: np.ndarray | None, centres: np.ndarray,
                          moments: np.ndarray) -> np.ndarray:
    """Area centroid (N, 2) px of each ellipse (normalised centre ``centres`` (N, 2), second
    moments ``moments`` (N, 2, 2)) after the lens mapping f (normalised -> distorted px).

    Second-order expansion about the centre e (d = x - e; odd moments of an ellipse vanish):
    ``centroid = f(e) + J M grad(j) / j + 1/2 [H_u : M, H_v : M]``, with J the Jacobian of f,
    j = det J (the local area scale), H_u, H_v the Hessians of f's components and M the
    second moments. The neglected terms are 4th order in the dot size (normalised).
    Derivatives of f are central differences with step ``_FD_STEP``.
    """
    e = np.asarray(centres, float)
    M = np.asarray(moments, float)
    h = _FD_STEP
    offs = np.array([[0, 0], [h, 0], [-h, 0], [0, h], [0, -h], [h, h], [-h, -h], [h, -h], [-h, h]])
    n = len(e)
    f = _distort((e[:, None, :] + offs[None]).reshape(-1, 2), K, dist).reshape(n, 9, 2)
    f0 = f[:, 0]
    fx = (f[:, 1] - f[:, 2]) / (2 * h)
    fy = (f[:, 3] - f[:, 4]) / (2 * h)
    fxx = (f[:, 1] - 2 * f0 + f[:, 2]) / h ** 2
    fyy = (f[:, 3] - 2 * f0 + f[:, 4]) / h ** 2
    fxy = (f[:, 5] + f[:, 6] - f[:, 7] - f[:, 8]) / (4 * h * h)
    ux, vx, uy, vy = fx[:, 0], fx[:, 1], fy[:, 0], fy[:, 1]
    j = ux * vy - uy * vx
    jx = fxx[:, 0] * vy + ux * fxy[:, 1] - fxy[:, 0] * vx - uy * fxx[:, 1]
    jy = fxy[:, 0] * vy + ux * fyy[:, 1] - fyy[:, 0] * vx - uy * fxy[:, 1]
    g = np.stack([jx, jy], axis=1) / j[:, None]                 # grad(j) / j
    J = np.stack([fx, fy], axis=2)                               # (N, 2 comp, 2 var)
    area_term = np.einsum("nkv,nvw,nw->nk", J, M, g)
    curv = 0.5 * (fxx * M[:, 0, 0, None] + 2 * fxy * M[:, 0, 1, None] + fyy * M[:, 1, 1, None])
    return f0 + area_term + curv


def circle_centre_bias_px(K: np.ndarray, dist: np.ndarray | None, T_cam_board: np.ndarray,
                          centres_mm: np.ndarray, radius_mm: float) -> np.ndarray:
    """Centroid of each circle's image minus the image of its centre, (N, 2) px, in the
    distorted image.

    Subtract it from detected blob centres to get the projections of the circle centres.
    The ellipse is exact under the pinhole (``ellipse_moments_normalised``); lens distortion
    enters through a local second-order expansion about the ellipse centre
    (``distorted_centroid_px``).

    Args:
        K: 3x3 camera matrix (px); dist: OpenCV distortion coefficients (or None).
        T_cam_board: 4x4 board pose in the camera frame (mm).
        centres_mm: (N, 2|3) circle centres in the board frame (mm).
        radius_mm: printed circle radius (mm).
    """
    e, M, p = ellipse_moments_normalised(T_cam_board, centres_mm, radius_mm)
    return distorted_centroid_px(K, dist, e, M) - _distort(p, K, dist)
