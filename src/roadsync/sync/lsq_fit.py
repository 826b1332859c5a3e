"""Robust least squares of one camera against reference 3D boxes (roadsync's solver).

Like is compared with like: each matched reference box (footprint centre, heading, size,
moved by the clock offset along its velocity) is projected through the camera and its
2D bounding box is compared with the detected one, edge by edge (edges that touch the
image border are left out: they are clipped). scipy's bounded ``least_squares`` with a
soft-L1 (or Huber) loss; the parameter vector is packed and unpacked in one place only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from roadsync.geometry.boxes import (
    BIAS_NAMES,
    NO_BIAS,
    PARAMS,
    _biased,
    _boxes_and_jacobian,
    _corner_offsets,
    _jacobian,
    _project,
    _Projection,
    project_boxes,
)
from roadsync.geometry.camera import PinholeCamera

__all__ = [
    "BIAS_NAMES",
    "NAMES",
    "NO_BIAS",
    "BoxData",
    "FitSpace",
    "LsqFit",
    "box_residuals",
    "fit_camera",
    "project_boxes",
]

FloatArray = NDArray[np.float64]

NAMES = PARAMS  # the solver's parameter vector (geometry.boxes)
_WIDE = {
    "aspect": (0.5, 2.0),
    "cx": (-1e5, 1e5),
    "cy": (-1e5, 1e5),
    **dict.fromkeys(BIAS_NAMES, (-0.5, 0.5)),
    "k1": (-1e3, 1e3),
    "k2": (-1e6, 1e6),
}


@dataclass(frozen=True)
class FitSpace:
    """Which parameters are free, their bounds and priors, and the fixed image geometry.

    One entry per NAMES item (tuples of the first 8 are padded: aspect, cx, cy fixed).
    ``prior_mean`` / ``prior_sd``: a Gaussian prior (the installer's value and tolerance)
    on a free parameter, NaN for none; it enters the solve as the residual
    (x - mean) / sd, outside the robust loss (maximum a posteriori).
    """

    width: int
    height: int
    free: tuple[bool, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    prior_mean: tuple[float, ...] = ()
    prior_sd: tuple[float, ...] = ()
    # (name, name, sd): two parameters held alike, the residual (x_a - x_b) / sd
    pair_priors: tuple[tuple[str, str, float], ...] = ()

    def __post_init__(self) -> None:
        n = len(NAMES)
        pad = NAMES[len(self.free) :]
        object.__setattr__(self, "free", tuple(self.free) + (False,) * len(pad))
        lo = tuple(self.lower) + tuple(_WIDE[k][0] for k in NAMES[len(self.lower) :])
        hi = tuple(self.upper) + tuple(_WIDE[k][1] for k in NAMES[len(self.upper) :])
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        nan = (float("nan"),)
        object.__setattr__(
            self, "prior_mean", tuple(self.prior_mean) + nan * (n - len(self.prior_mean))
        )
        object.__setattr__(self, "prior_sd", tuple(self.prior_sd) + nan * (n - len(self.prior_sd)))
        if not all(len(x) == n for x in (self.free, self.lower, self.upper)):
            raise ValueError(f"FitSpace: expected {n} entries per tuple (NAMES)")

    @property
    def free_names(self) -> tuple[str, ...]:
        return tuple(k for k, f in zip(NAMES, self.free, strict=True) if f)

    def pack(
        self, cam: PinholeCamera, time_offset_s: float, bias: tuple[float, ...] = NO_BIAS
    ) -> FloatArray:
        """The free parameters of a camera, in NAMES order (the heading unwrapped to the
        turn of its window: 359 deg is -1 deg in a window of -25 .. 35)."""
        values = self.pack_all(cam, time_offset_s, bias)
        centre = 0.5 * (self.lower[4] + self.upper[4])
        if np.isfinite(centre):
            values[4] = centre + (values[4] - centre + 180.0) % 360.0 - 180.0
        return values[np.array(self.free)]

    def full(
        self,
        x: FloatArray,
        base: PinholeCamera,
        base_offset_s: float,
        base_bias: tuple[float, ...] = NO_BIAS,
    ) -> FloatArray:
        out = self.pack_all(base, base_offset_s, base_bias)
        out[np.array(self.free)] = x
        return out

    @staticmethod
    def pack_all(
        cam: PinholeCamera, time_offset_s: float, bias: tuple[float, ...] = NO_BIAS
    ) -> FloatArray:
        return np.array(
            [
                cam.focal_px,
                cam.pitch_deg,
                cam.roll_deg,
                cam.height_m,
                cam.heading_deg,
                cam.east_m,
                cam.north_m,
                time_offset_s,
                cam.aspect,
                float(cam.cx if cam.cx is not None else cam.width / 2.0),
                float(cam.cy if cam.cy is not None else cam.height / 2.0),
                *bias,
                cam.dist[0] if cam.dist else 0.0,
                cam.dist[1] if cam.dist else 0.0,
            ]
        )

    def unpack_bias(
        self, x: FloatArray, base_bias: tuple[float, ...] = NO_BIAS
    ) -> tuple[float, float, float, float]:
        """The detector box bias of a parameter vector (the base's where not free)."""
        m = np.array(self.free)
        v = np.array(base_bias, dtype=float)
        k = np.flatnonzero(m[11:15])
        v[k] = x[np.cumsum(m)[11 + k] - 1]
        return float(v[0]), float(v[1]), float(v[2]), float(v[3])

    def unpack(
        self, x: FloatArray, base: PinholeCamera, base_offset_s: float
    ) -> tuple[PinholeCamera, float]:
        v = self.full(x, base, base_offset_s)
        cam = replace(
            base,
            width=self.width,
            height=self.height,
            focal_px=float(v[0]),
            pitch_deg=float(v[1]),
            roll_deg=float(v[2]),
            height_m=float(v[3]),
            heading_deg=float(v[4]),
            east_m=float(v[5]),
            north_m=float(v[6]),
            aspect=float(v[8]),
            cx=float(v[9]),
            cy=float(v[10]),
            dist=_with_radial(base.dist, float(v[15]), float(v[16])),
        )
        return cam, float(v[7])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        m = np.array(self.free)
        return np.array(self.lower)[m], np.array(self.upper)[m]

    def priors(self) -> tuple[NDArray[np.intp], FloatArray, FloatArray]:
        """Indices into the free vector, means and sds of the parameters with a prior."""
        m = np.array(self.free)
        mean = np.array(self.prior_mean, dtype=float)[m]
        sd = np.array(self.prior_sd, dtype=float)[m]
        k = np.flatnonzero(np.isfinite(mean) & np.isfinite(sd) & (sd > 0))
        return k, mean[k], sd[k]

    def _pairs(self) -> list[tuple[int, int, float]]:
        names = self.free_names
        return [
            (names.index(a), names.index(b), sd)
            for a, b, sd in self.pair_priors
            if a in names and b in names and sd > 0
        ]

    def prior_residuals(self, x: FloatArray) -> FloatArray:
        k, mean, sd = self.priors()
        d = x[k] - mean
        heading = np.array(self.free_names)[k] == "heading_deg"
        d = np.where(heading, (d + 180.0) % 360.0 - 180.0, d)
        pairs = [(x[i] - x[j]) / s for i, j, s in self._pairs()]
        return np.concatenate([d / sd, np.asarray(pairs, dtype=float)])

    def prior_jacobian(self, n_free: int) -> FloatArray:
        """The rows of ``prior_residuals`` by the free parameters (constant)."""
        k, _, sd = self.priors()
        pairs = self._pairs()
        jac = np.zeros((len(k) + len(pairs), n_free))
        jac[np.arange(len(k)), k] = 1.0 / sd
        for row, (i, j, s) in enumerate(pairs, start=len(k)):
            jac[row, i], jac[row, j] = 1.0 / s, -1.0 / s
        return jac


def _with_radial(dist: tuple[float, ...], k1: float, k2: float) -> tuple[float, ...]:
    """``dist`` with its k1, k2 replaced (p1, p2, k3 kept); () for no lens at all."""
    rest = tuple(dist[2:5]) if len(dist) >= 4 else (0.0, 0.0, 0.0)
    out = (k1, k2, *rest)
    return out if any(out) else ()


@dataclass(frozen=True)
class BoxData:
    """Matched samples: the detected box and the reference state at camera time.

    Boxes are in ideal pixels (the lens distortion, if any, taken out); ``ground_z_m``
    is the road height under each vehicle in the camera's frame (from the reference's
    ``alt_m``), or None for the camera's road plane.
    """

    boxes_px: FloatArray  # (n, 4) x1 y1 x2 y2
    centre_en: FloatArray  # (n, 2) reference footprint centre at offset 0
    velocity_en: FloatArray  # (n, 2) m/s
    heading_deg: FloatArray  # (n,)
    size_m: FloatArray  # (n, 3) length, width, height
    edge_ok: NDArray[np.bool_]  # (n, 4) edges not clipped by the image border
    track: NDArray  # (n,) camera track id
    sigma_px: FloatArray  # (n,) expected pixel noise of each box (detector and reference)
    ground_z_m: FloatArray | None = None
    time_s: FloatArray | None = None  # (n,) site time of each box (the camera's clock)
    # (n, 2) how far the reference was moved (its solved offset per pass, see
    # roadsync.sync.reference_kind.fit_with_pass_offsets); None: as reported
    reference_shift_en: FloatArray | None = None

    def __len__(self) -> int:
        return len(self.boxes_px)


def box_residuals(
    cam: PinholeCamera, time_offset_s: float, data: BoxData, bias: tuple[float, ...] = NO_BIAS
) -> FloatArray:
    """Predicted minus detected box edges (n, 4) in pixels (through the camera's lens);
    NaN for clipped edges."""
    centre = data.centre_en - data.velocity_en * time_offset_s
    pred = _boxes_and_jacobian(
        cam, centre, data.heading_deg, data.size_m, None, data.ground_z_m, bias
    )[0]
    res = pred - data.boxes_px
    return np.where(data.edge_ok, res, np.nan)


EDGE_WEIGHTS = np.array([1.0, 0.5, 1.0, 1.0])  # the top edge depends on the box height
# the solver stops when the cost or the step changes by less than this share: far below
# what the data can tell (a cost over n residuals fluctuates by about sqrt(2 / n), 2 % for
# 5,000 edges); measured on nine cameras against scipy's default 1e-8: every parameter
# within 0.004 of its 1-sigma, 22 % fewer evaluations
FIT_TOL = 1e-6


@dataclass(frozen=True)
class LsqFit:
    camera: PinholeCamera
    time_offset_s: float
    cost: float
    rms_px: float
    nfev: int
    success: bool
    covariance: FloatArray  # over the free parameters (posterior, with the priors)
    jacobian_rank: int
    residuals_px: FloatArray  # (n, 4)
    residuals_sigma: FloatArray  # (n, 4), divided by the expected noise of each box
    free_names: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    # per free parameter with a prior: 1 - posterior / prior variance (1: the data alone
    # determined it, 0: only the prior did)
    data_share: dict[str, float] = field(default_factory=dict)
    box_bias: tuple[float, float, float, float] = NO_BIAS


def _split_loss(kind: str, n_data: int) -> Callable[[FloatArray], FloatArray]:
    """scipy's robust ``kind`` on the first ``n_data`` residuals, plain squares on the
    rest (the priors: a Gaussian prior is not an outlier to be down-weighted)."""

    def rho(z: FloatArray) -> FloatArray:
        out = np.empty((3, len(z)))
        zd = z[:n_data]
        if kind == "soft_l1":
            t = 1.0 + zd
            out[0, :n_data] = 2.0 * (np.sqrt(t) - 1.0)
            out[1, :n_data] = 1.0 / np.sqrt(t)
            out[2, :n_data] = -0.5 * t**-1.5
        elif kind == "cauchy":
            out[0, :n_data] = np.log1p(zd)
            out[1, :n_data] = 1.0 / (1.0 + zd)
            out[2, :n_data] = -1.0 / (1.0 + zd) ** 2
        elif kind == "huber":
            small = zd <= 1.0
            out[0, :n_data] = np.where(small, zd, 2.0 * np.sqrt(zd) - 1.0)
            out[1, :n_data] = np.where(small, 1.0, 1.0 / np.sqrt(np.maximum(zd, 1e-300)))
            out[2, :n_data] = np.where(small, 0.0, -0.5 * np.maximum(zd, 1e-300) ** -1.5)
        elif kind == "linear":
            out[0, :n_data], out[1, :n_data], out[2, :n_data] = zd, 1.0, 0.0
        else:
            raise ValueError(f"loss: expected soft_l1, cauchy, huber or linear, got {kind!r}")
        out[0, n_data:], out[1, n_data:], out[2, n_data:] = z[n_data:], 1.0, 0.0
        return out

    return rho


def fit_camera(
    data: BoxData,
    start: PinholeCamera,
    start_offset_s: float,
    space: FitSpace,
    *,
    loss: str = "soft_l1",
    f_scale: float = 2.0,
    max_nfev: int = 200,
    start_bias: tuple[float, ...] = NO_BIAS,
) -> LsqFit:
    """Solve for the free parameters from ``start`` (maximum a posteriori where the space
    has priors)."""
    lo, hi = space.bounds()
    x0 = np.clip(space.pack(start, start_offset_s, start_bias), lo + 1e-9, hi - 1e-9)
    # residuals in units of each box's expected noise, so that near and far boxes, short
    # and long lenses weigh alike and ``f_scale`` is in sigmas
    w = EDGE_WEIGHTS[None, :] / data.sigma_px[:, None]
    free = np.flatnonzero(space.free)
    mask = data.edge_ok
    box, edge = np.nonzero(mask)
    at_edge = edge * len(mask) + box
    # the weights at the unclipped edges, in (box, edge) order (the Jacobian's rows)
    w_at_edge = np.ascontiguousarray(w.T).reshape(-1)[at_edge]
    n_data = int(mask.sum())
    k_prior, _, sd_prior = space.priors()
    prior_jac = space.prior_jacobian(len(x0))

    last: dict[str, Any] = {}
    offsets = _corner_offsets(data.heading_deg, data.size_m)  # the same in every step

    def projected(x: FloatArray) -> _Projection:
        # the solver asks for the Jacobian at the point whose residuals it has just
        # computed: the corners are projected once for both
        key = x.tobytes()
        if last.get("key") != key:
            cam, dt = space.unpack(x, start, start_offset_s)
            centre = data.centre_en - data.velocity_en * dt
            p = _project(cam, centre, data.heading_deg, data.size_m, data.ground_z_m, offsets)
            last["key"], last["value"] = key, p
        return last["value"]

    def fun(x: FloatArray) -> FloatArray:
        pred = _biased(projected(x).boxes, None, space.unpack_bias(x, start_bias))[0]
        r = np.where(data.edge_ok, pred - data.boxes_px, np.nan) * w
        return np.concatenate([np.nan_to_num(r[mask], nan=50.0), space.prior_residuals(x)])

    def jac(x: FloatArray) -> FloatArray:
        p = projected(x)
        _, j = _biased(
            p.boxes, _jacobian(p, data.velocity_en, free), space.unpack_bias(x, start_bias)
        )
        assert j is not None
        # the free parameters' rows, weighted, at the unclipped edges in (box, edge) order
        j = j.reshape(len(j), -1)[free[:, None], at_edge] * w_at_edge
        out = np.empty((len(at_edge) + len(prior_jac), len(free)))
        out[: len(at_edge)] = j.T
        np.nan_to_num(out[: len(at_edge)], copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        out[len(at_edge) :] = prior_jac
        return out

    sol = least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lo, hi),
        loss=_split_loss(loss, n_data) if len(prior_jac) else loss,
        f_scale=f_scale,
        x_scale="jac",
        max_nfev=max_nfev,
        method="trf",
        ftol=FIT_TOL,
        xtol=FIT_TOL,
    )
    cam, dt = space.unpack(sol.x, start, start_offset_s)
    bias = space.unpack_bias(sol.x, start_bias)
    res = box_residuals(cam, dt, data, bias)
    r = res[data.edge_ok]
    jac_all = np.asarray(sol.jac)
    jac_data = jac_all[:n_data]
    rank = int(np.linalg.matrix_rank(jac_data)) if n_data else 0
    # robust scale (MAD) of the weighted residuals, covariance = s^2 (J^T J)^-1 with the
    # data's rows scaled by s and the priors' as they are
    rw = (res * w)[data.edge_ok]
    rw = rw[np.isfinite(rw)]
    s = 1.4826 * float(np.median(np.abs(rw - np.median(rw)))) if len(rw) else float("nan")
    s = s if np.isfinite(s) and s > 0 else 1.0
    info_data = jac_data.T @ jac_data / (s * s)
    info = info_data + prior_jac.T @ prior_jac
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        cov = np.full(info.shape, np.inf)
    names = space.free_names
    share = {
        names[k]: float(np.clip(1.0 - cov[k, k] * (1.0 / sd) ** 2, 0.0, 1.0))
        for k, sd in zip(k_prior, sd_prior, strict=True)
    }
    bounds = {n: (float(a), float(b)) for n, a, b in zip(names, lo, hi, strict=True)}
    return LsqFit(
        cam,
        dt,
        float(sol.cost),
        float(np.sqrt(np.mean(r * r))) if len(r) else np.nan,
        int(sol.nfev),
        bool(sol.success),
        cov,
        rank,
        res,
        res / data.sigma_px[:, None],
        names,
        bounds,
        share,
        bias,
    )
