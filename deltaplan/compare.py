"""Measured point cloud vs planned path: best-fit rigid transform and deviations (pure numpy and
scipy; thesis 4.3 asks for such an evaluation of the executed trajectory).

The measured points (a laser tracker's, in its own frame) have no correspondence with the
planned samples: other count, other timing, maybe shuffled.  So the transform is found from
geometry alone:

1. **Coarse**: centroids and principal axes of both clouds.  The rotation maps the measured
   principal frame onto the planned one; each eigenvector's sign is ambiguous, so the four
   proper sign combinations (det +1) are tried, and, when two principal variances are close
   (a nearly round cloud), also rotations about the distinct axis in 30 degree steps.
2. **ICP** from each start: every measured point's closest point on the planned polyline
   (nearest sample from a :class:`scipy.spatial.cKDTree`, then the projection onto the two
   polyline pieces at that sample), a Kabsch / SVD step for the rigid transform of those
   pairs, repeated until the RMS changes less than ``tol`` (relative) or ``max_iter``.
3. The start with the lowest final RMS wins.

Deviation of a measured point = its distance to the planned polyline after the transform.
Reported: max, RMS, mean, the 95th percentile, per segment max (when the planned file has a
``segment`` column; a point belongs to the segment of its closest sample) and the transform
``x_planned = R @ x_measured + t``.

Limits: a rigid transform only (no scale: give the measured units with ``scale``); the clouds
must cover the same path (a measurement of half the path biases the centroid start; ICP then
may or may not recover); a path with a symmetry (a circle, a straight line) has several equally
good transforms, and the one found is one of them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

#: a measured cloud this many times wider than the planned path looks like other units
UNIT_RATIO = 100.0
#: ... or this many times wider than the robot's work zone (nothing the robot does spans it)
ZONE_RATIO = 100.0


def extent(points: np.ndarray) -> float:
    """The diagonal of the axis-aligned bounding box of ``points`` (N, 3) [their unit]."""
    pts = np.asarray(points, dtype=float)
    return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) if len(pts) else 0.0


def unit_warning(measured: np.ndarray, planned: np.ndarray, zone_diameter: float) -> str | None:
    """One line when the measured cloud (M, 3), as it will be aligned (after ``--scale``), spans
    more than :data:`UNIT_RATIO` times the planned path (N, 3) [m] or :data:`ZONE_RATIO` times
    the robot's work zone (its sphere's diameter [m]): a rigid transform has no scale, so a
    cloud in millimetres (~1000 times the metres) aligns to nothing.  None when it looks like
    metres.  The rule does not look at where the cloud is (a tracker's origin may be far from
    the robot's), only at its size."""
    m, p = extent(measured), extent(planned)
    ratio = m / p if p > 0 else math.inf
    if ratio <= UNIT_RATIO and m <= ZONE_RATIO * zone_diameter:
        return None
    return (f"the measured points span {m:.6g} (after --scale), {ratio:.0f} times the planned "
            f"path's {p:.4g} m and {m / zone_diameter:.0f} times the robot's work zone "
            f"({zone_diameter:g} m): millimetres? give --scale 0.001")


@dataclass(frozen=True)
class Alignment:
    """``x_planned = rotation @ x_measured + translation``; ``residuals`` (M,) distances of the
    transformed measured points to the planned polyline [m]; ``closest`` (M,) index of the
    nearest planned sample of each; ``iterations`` of the winning ICP run, ``converged`` whether
    it met the tolerance, ``starts`` the number of coarse starts tried."""

    rotation: np.ndarray
    translation: np.ndarray
    residuals: np.ndarray
    closest: np.ndarray
    iterations: int
    converged: bool
    starts: int
    rms_history: list[float] = field(default_factory=list)

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.residuals ** 2))) if self.residuals.size else float("nan")

    def apply(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def rotation_angle(self) -> float:
        """Angle of the rotation [rad]."""
        c = (np.trace(self.rotation) - 1.0) / 2.0
        return float(math.acos(min(1.0, max(-1.0, c))))


def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transform (R, t) minimising ``sum |R source_i + t - target_i|^2`` (proper rotation,
    det R = +1)."""
    a = np.asarray(source, dtype=float)
    b = np.asarray(target, dtype=float)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    u, _s, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cb - r @ ca


def _principal(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid, principal axes (columns, by decreasing variance) and the variances."""
    c = points.mean(axis=0)
    cov = np.cov((points - c).T) if len(points) > 1 else np.zeros((3, 3))
    w, v = np.linalg.eigh(cov)
    order = np.argsort(w)[::-1]
    return c, v[:, order], w[order]


def _rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def coarse_starts(measured: np.ndarray, planned: np.ndarray,
                  round_tol: float = 0.1) -> list[tuple[np.ndarray, np.ndarray]]:
    """Candidate (R, t): centroids matched, principal axes matched with every proper sign
    choice; extra turns about the distinct axis when two variances are within ``round_tol``
    (relative) of each other."""
    cm, vm, wm = _principal(measured)
    cp, vp, wp = _principal(planned)
    starts = []
    for s1 in (1.0, -1.0):
        for s2 in (1.0, -1.0):
            s = np.diag([s1, s2, 1.0])
            r = vp @ s @ vm.T
            if np.linalg.det(r) < 0:
                s[2, 2] = -1.0
                r = vp @ s @ vm.T
            starts.append(r)
    extra = []
    w = np.maximum(wp, 1e-300)
    for i, j, k in ((0, 1, 2), (1, 2, 0)):
        if abs(w[i] - w[j]) <= round_tol * w[i]:
            axis = vp[:, k]
            for r in starts:
                for step in range(1, 12):
                    extra.append(_rot_about(axis, step * math.pi / 6) @ r)
    return [(r, cp - r @ cm) for r in starts + extra]


class PolylineNearest:
    """Closest points on a polyline (N, 3): the nearest vertex from a k-d tree, then the
    projection onto the pieces before and after it."""

    def __init__(self, path: np.ndarray) -> None:
        self.path = np.asarray(path, dtype=float)
        self.tree = cKDTree(self.path)

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(closest points (M, 3), distances (M,), nearest vertex index (M,))."""
        p = self.path
        _d, idx = self.tree.query(points)
        idx = np.asarray(idx, dtype=np.int64)
        best = p[idx].copy()
        best_d = np.linalg.norm(points - best, axis=1)
        n = len(p)
        if n < 2:
            return best, best_d, idx
        for a_idx in (idx - 1, idx):
            ok = (a_idx >= 0) & (a_idx + 1 < n)
            a = p[np.clip(a_idx, 0, n - 2)]
            b = p[np.clip(a_idx + 1, 1, n - 1)]
            ab = b - a
            den = np.einsum("ij,ij->i", ab, ab)
            with np.errstate(invalid="ignore", divide="ignore"):
                u = np.where(den > 0, np.einsum("ij,ij->i", points - a, ab) / den, 0.0)
            u = np.clip(u, 0.0, 1.0)
            c = a + u[:, None] * ab
            d = np.linalg.norm(points - c, axis=1)
            better = ok & (d < best_d)
            best[better] = c[better]
            best_d[better] = d[better]
        return best, best_d, idx


def icp(measured: np.ndarray, nearest: PolylineNearest, r0: np.ndarray, t0: np.ndarray, *,
        max_iter: int = 200, tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray, int, bool, list[float]]:
    """Iterative closest point from (r0, t0): returns R, t, iterations, converged, RMS history."""
    r, t = r0, t0
    history: list[float] = []
    prev = float("inf")
    for it in range(1, max_iter + 1):
        moved = measured @ r.T + t
        closest, d, _ = nearest.query(moved)
        rms = float(np.sqrt(np.mean(d * d)))
        history.append(rms)
        if rms == 0.0 or (math.isfinite(prev) and abs(prev - rms) <= tol * prev):
            return r, t, it, True, history
        prev = rms
        r, t = kabsch(measured, closest)
    return r, t, max_iter, False, history


def align(planned: np.ndarray, measured: np.ndarray, *, max_iter: int = 300,
          tol: float = 1e-9, screen_iter: int = 25, screen_points: int = 400) -> Alignment:
    """Best-fit rigid transform of ``measured`` (M, 3) onto the polyline ``planned`` (N, 3)."""
    planned = np.asarray(planned, dtype=float)
    measured = np.asarray(measured, dtype=float)
    if planned.ndim != 2 or planned.shape[1] != 3 or len(planned) < 2:
        raise ValueError(f"planned path: need (N >= 2, 3) points, got {planned.shape}")
    if measured.ndim != 2 or measured.shape[1] != 3 or len(measured) < 3:
        raise ValueError(f"measured points: need (M >= 3, 3) points, got {measured.shape}")
    nearest = PolylineNearest(planned)
    starts = coarse_starts(measured, planned)
    # A few iterations from every start, on a fixed subsample (k-d tree queries far from the
    # path are slow), pick the basin; only the best one is refined with every point.
    if len(measured) > screen_points:
        pick = np.random.default_rng(0).choice(len(measured), screen_points, replace=False)
        screen = measured[np.sort(pick)]
    else:
        screen = measured
    trials = []
    for r0, t0 in starts:
        r, t, _it, _conv, hist = icp(screen, nearest, r0, t0, max_iter=screen_iter, tol=tol)
        trials.append((hist[-1], r, t))
    _rms, r, t = min(trials, key=lambda x: x[0])
    r, t, it, conv, hist = icp(measured, nearest, r, t, max_iter=max_iter, tol=tol)
    _c, d, idx = nearest.query(measured @ r.T + t)
    return Alignment(rotation=r, translation=t, residuals=d, closest=idx, iterations=it,
                     converged=conv, starts=len(starts), rms_history=hist)


def deviation_report(alignment: Alignment, planned_segment: np.ndarray | None = None,
                     segment_names: dict[int, str] | None = None) -> dict:
    """Plain dict (JSON) of the deviations [m] and the transform."""
    d = alignment.residuals
    out: dict = {
        "points": int(d.size),
        "max": float(d.max()), "rms": alignment.rms, "mean": float(d.mean()),
        "p95": float(np.percentile(d, 95)),
        "worst_point": int(np.argmax(d)),
        "transform": {
            "convention": "x_planned = R @ x_measured + t",
            "R": alignment.rotation.tolist(), "t": alignment.translation.tolist(),
            "rotation_angle_deg": math.degrees(alignment.rotation_angle()),
        },
        "icp": {"iterations": alignment.iterations, "converged": alignment.converged,
                "starts": alignment.starts, "initial_rms": alignment.rms_history[0],
                "final_rms": alignment.rms_history[-1]},
    }
    if planned_segment is not None:
        seg = np.asarray(planned_segment)[alignment.closest].astype(np.int64)
        per = []
        for s in np.unique(seg):
            sel = d[seg == s]
            item: dict[str, Any] = {"segment": int(s), "points": int(sel.size), "max": float(sel.max()),
                    "rms": float(np.sqrt(np.mean(sel ** 2)))}
            if segment_names and int(s) in segment_names:
                item["name"] = segment_names[int(s)]
            per.append(item)
        out["segments"] = per
    return out
