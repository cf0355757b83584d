"""Accuracy of a track against a reference: horizontal error, NEES and the 3-sigma fraction.

The reference is interpolated linearly to the track's epochs (the simulator's truth at
>= 100 Hz and RTK at 10 Hz both sample the route far finer than its curvature); epochs
outside its span are left out. Consistency: with the 2x2 horizontal covariance P_k the
squared Mahalanobis distance d2_k = e_k^T P_k^-1 e_k is chi-square with 2 dof for a
consistent estimator, CDF 1 - exp(-d2/2); the "3-sigma ellipse" is d2 = 9, holding
1 - exp(-4.5) = 0.9889 of the epochs, and the mean NEES is 2 (Bar-Shalom, Li & Kirubarajan,
*Estimation with Applications to Tracking and Navigation*, 2001, section 5.4.2).
"""

from __future__ import annotations

import numpy as np

THRESHOLD_M = 0.5         # the +-0.5 m requirement (spec section 1)
CHI2_2DOF_3SIGMA = 9.0    # d2 of the 3-sigma contour; P(chi2_2 <= 9) = 1 - e^-4.5 = 0.9889


def horizontal_error_m(t_s: np.ndarray, en_m: np.ndarray, ref_t_s: np.ndarray,
                       ref_en_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal error vectors of a track against a reference.

    t_s : shape (n,); en_m : shape (n, >=2), east and north first
    ref_t_s : shape (r,), increasing; ref_en_m : shape (r, >=2)
    Returns ``(inside (n,) bool, e_m (m, 2))``: which epochs lie inside the reference's time
    span, and track minus reference (E, N) at those epochs.
    """
    t_s, ref_t_s = np.asarray(t_s, dtype=float), np.asarray(ref_t_s, dtype=float)
    if len(ref_t_s) == 0:
        raise ValueError("ref_t_s: the reference is empty")
    inside = (t_s >= ref_t_s[0]) & (t_s <= ref_t_s[-1])
    rows = as_rows(inside)
    t, en_m = t_s[rows], np.asarray(en_m)[rows]
    e_m = np.empty((len(t), 2))
    for i in range(2):  # a column at a time: a day's track is a million epochs
        e_m[:, i] = en_m[:, i] - np.interp(t, ref_t_s, ref_en_m[:, i])
    return inside, e_m


def as_rows(mask: np.ndarray) -> slice | np.ndarray:
    """``mask`` as a slice when its True rows are one run (the epochs of a sorted track
    inside a reference's span), so indexing with it takes views, not copies; else ``mask``."""
    idx = np.flatnonzero(mask)
    if len(idx) and idx[-1] - idx[0] + 1 == len(idx):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return mask


def nees_2d(e_m: np.ndarray, cov_m2: np.ndarray, min_det_m4: float = 0.0) -> np.ndarray:
    """d2 = e^T P^-1 e per epoch, shape (m,), NaN where P is not positive definite.

    e_m : shape (m, 2); cov_m2 : shape (m, >=2, >=2) (its upper-left 2x2 block is used)
    min_det_m4 : determinants at or below it count as singular (an exact, zero-covariance
        track); 0 keeps every positive definite block.
    """
    p = np.asarray(cov_m2)[:, :2, :2]
    det = p[:, 0, 0] * p[:, 1, 1] - p[:, 0, 1] * p[:, 1, 0]
    ok = np.isfinite(det) & (det > min_det_m4) & (p[:, 0, 0] > 0)
    # the 2x2 inverse written out, over every epoch (no copies of the covariances), NaN
    # then where P is singular
    with np.errstate(divide="ignore", invalid="ignore"):
        d2 = (p[:, 1, 1] * e_m[:, 0] ** 2 - (p[:, 0, 1] + p[:, 1, 0]) * e_m[:, 0] * e_m[:, 1]
              + p[:, 0, 0] * e_m[:, 1] ** 2) / det
    d2[~ok] = np.nan
    return d2


def inside_3sigma_fraction(d2: np.ndarray) -> float | None:
    """Fraction of the finite d2 inside the 3-sigma ellipse (expected 0.989); None if none."""
    d2 = np.asarray(d2)[np.isfinite(d2)]
    return float(np.mean(d2 <= CHI2_2DOF_3SIGMA)) if len(d2) else None


def mean_nees(d2: np.ndarray) -> float | None:
    """Mean of the finite d2 (expected 2, the dof); None if none."""
    d2 = np.asarray(d2)[np.isfinite(d2)]
    return float(np.mean(d2)) if len(d2) else None
