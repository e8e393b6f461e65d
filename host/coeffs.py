"""Per-window warp coefficients and threshold, quantised into the hardware's formats.

The host folds the window's mean angular velocity, the IMU-to-camera rotation and the
intrinsics into six numbers, so the RTL knows no trigonometry (DESIGN.md 'Warp').

Rotational flow field. With the camera frame x right, y down, z forward and ``omega`` the
camera's angular velocity in that frame (golden.warp's convention), a static point's camera
coordinates obey ``dP/dt = -omega x P``. For ``u = X/Z``, ``v = Y/Z``:
``du/dt = u v wx - (1 + u^2) wy + v wz`` and ``dv/dt = (1 + v^2) wx - u v wy - u wz``. In pixels,
with ``X = x - cx = fx u`` and ``Y = y - cy = fy v``::

    vx = a + b*Y + p*X*Y + q*X^2      a = -fx wy   b =  (fx/fy) wz   p = wx / fy
    vy = c + d*X + p*Y^2 + q*X*Y      c =  fy wx   d = -(fy/fx) wz   q = -wy / fx

(px/s; p and q shared). This field is exactly the instantaneous image motion of a rotating
pinhole camera, so its flow over ``dt`` is the exact warp ``K Exp(omega dt) K^-1``: an event at
``x`` and ``t_start + dt`` maps back to ``x(t_start) = x - integral of v``, which the WarpUnit
integrates with RK3 (golden.model.WarpUnit; tests check it against golden.warp.warp_pinhole).

Quantisation: the field is divided by ``WarpFormat.divisor`` (6 for RK3) and expressed per
microsecond, then each coefficient is rounded to nearest (ties up) at its format's fraction
bits. A value outside its format raises :class:`CoeffRangeError` naming the coefficient, the
rate and the largest rate the format holds. The threshold is ``thr_fx = round((b + a |omega|)
* 2**(T+F))`` clamped to ``[-2**(T+F), 2**(T+F)]`` (a clamp that changes no decision, see
golden.model.MeanUnit).

IMU: ``offline`` uses the window's own interval, ``causal`` the previous window's
(host.imu.ImuIntegrator); the camera-frame rate is ``camera.r_cam_imu @ omega_imu``.
"""

from __future__ import annotations

from dataclasses import replace

import math

import numpy as np

from evcollide.golden.config import COEFF_NAMES, PipelineConfig, WindowCoeffs
from evcollide.golden.params import AlgorithmParams
from evcollide.golden.types import Camera, Imu
from evcollide.host.errors import InputError

__all__ = ["CoeffRangeError", "flow_coefficients", "quantise_coeffs", "threshold_fx",
           "window_coeffs", "CoeffSource", "COEFF_WARPS"]

#: Warps the hardware implements: the pinhole rotation, or none (all coefficients zero).
COEFF_WARPS = ("pinhole", "none")

# (axis index of omega it scales, unit) per coefficient
_AXIS = {"a": 1, "b": 2, "c": 0, "d": 2, "p": 0, "q": 1}
_UNIT = {"a": "px/us", "b": "1/us", "c": "px/us", "d": "1/us", "p": "1/(px us)",
         "q": "1/(px us)"}


class CoeffRangeError(InputError, ValueError):
    """A window's rate is beyond what a coefficient's fixed-point format holds."""


def _camera_factors(camera: Camera) -> dict[str, float]:
    """Coefficient per unit rate of its axis (px/s per rad/s, etc.)."""
    if not camera.has_intrinsics:
        raise ValueError("the pinhole warp needs camera intrinsics (fx, fy, cx, cy), not None")
    fx, fy = float(camera.fx), float(camera.fy)
    return {"a": -fx, "b": fx / fy, "c": fy, "d": -fy / fx, "p": 1.0 / fy, "q": -1.0 / fx}


def flow_coefficients(omega_cam, camera: Camera) -> dict[str, float]:
    """The float flow-field coefficients (see the module docstring): ``a, c`` in px/s,
    ``b, d`` in 1/s, ``p, q`` in 1/(px s), for ``omega_cam`` (3,) rad/s, camera frame."""
    w = np.asarray(omega_cam, dtype=np.float64).reshape(3)
    f = _camera_factors(camera)
    return {n: f[n] * float(w[_AXIS[n]]) for n in COEFF_NAMES}


def _round_half_up(v: float) -> int:
    return int(math.floor(v + 0.5))


def threshold_fx(config: PipelineConfig, thr_fraction: float) -> int:
    """``round(thr_fraction * 2**(T+F))`` (ties up), clamped to ``[-2**(T+F), 2**(T+F)]``."""
    t = float(thr_fraction)
    if not math.isfinite(t):
        raise ValueError(f"threshold must be finite, not {thr_fraction!r}")
    raw = _round_half_up(t * (1 << (config.time_bits + config.frac_bits)))
    return min(max(raw, config.thr_min), config.thr_max)


def _check_principal_point(config: PipelineConfig, camera: Camera) -> None:
    fp = config.warp.coord_frac
    want = (_round_half_up(float(camera.cx) * (1 << fp)),
            _round_half_up(float(camera.cy) * (1 << fp)))
    if (config.cx_fx, config.cy_fx) != want:
        raise ValueError(f"config principal point (cx_fx, cy_fx) must match the camera's "
                         f"{want} (cx = {camera.cx}, cy = {camera.cy} at {fp} fraction bits), "
                         f"not {(config.cx_fx, config.cy_fx)}: build the config with "
                         f"PipelineConfig.from_params(params, camera)")


def quantise_coeffs(config: PipelineConfig, omega_cam, camera: Camera,
                    thr_fx: int = 0) -> WindowCoeffs:
    """The six raw coefficients of ``omega_cam`` (3,) rad/s in the camera frame, in
    ``config.warp``'s formats (field / divisor, per microsecond, rounded to nearest, ties
    up), with ``thr_fx``. Raises :class:`CoeffRangeError` when one does not fit, ValueError
    when the camera has no intrinsics or another principal point than the config."""
    w = np.asarray(omega_cam, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(w)):
        raise ValueError(f"omega_cam must be finite, not {w.tolist()!r}")
    factors = _camera_factors(camera)
    _check_principal_point(config, camera)
    wf = config.warp
    scale = 1e-6 / wf.divisor
    raws = {}
    for n in COEFF_NAMES:
        fmt = wf.format(n)
        value = factors[n] * float(w[_AXIS[n]]) * scale
        raw = _round_half_up(value * (1 << fmt.frac_bits))
        if not fmt.fits(raw):
            axis = "xyz"[_AXIS[n]]
            limit = fmt.max_value / (abs(factors[n]) * scale)
            div = f" (the field / {wf.divisor} of RK3)" if wf.divisor != 1 else ""
            raise CoeffRangeError(
                f"warp coefficient {n} = {value:.6g} {_UNIT[n]}{div} at omega_{axis} = "
                f"{w[_AXIS[n]]:.3f} rad/s (|omega| = {np.linalg.norm(w):.3f} rad/s, camera "
                f"frame) exceeds its format ({fmt.describe()}, |{n}| <= {fmt.max_value:.6g}):"
                f" the {config.name} configuration holds |omega_{axis}| up to {limit:.1f} "
                f"rad/s (raise max_rate when building the PipelineConfig)")
        raws[n] = raw
    return config.check_coeffs(WindowCoeffs(**raws, thr_fx=int(thr_fx)))


def window_coeffs(config: PipelineConfig, params: AlgorithmParams, camera: Camera, omega_cam,
                  warp: str = "pinhole") -> WindowCoeffs:
    """One window's coefficients: the warp of ``omega_cam`` (``pinhole``; ``none``: all zero)
    and ``thr_fx`` from ``params.window_threshold(|omega_cam|)`` (b + a |omega|); on a
    configuration with per-window lengths (ranks) also the window's length (its opening's
    erosion rank) from ``params``, one mode's parameters (``AlgorithmParams.for_mode``); on
    one with ``per_window_test`` its time test (``two_sided``, ``floor``, and the view clip's
    margins from :func:`evcollide.golden.reference.view_margins`, as the float reference
    computes them)."""
    w = np.asarray(omega_cam, dtype=np.float64).reshape(3)
    thr = threshold_fx(config, params.window_threshold(float(np.linalg.norm(w))))
    if warp == "pinhole":
        c = quantise_coeffs(config, w, camera, thr)
    elif warp == "none":
        c = WindowCoeffs(thr_fx=thr)
    else:
        raise ValueError(f"warp must be one of {', '.join(COEFF_WARPS)}, not {warp!r}")
    if config.variable_windows or config.per_window_rank:
        c = replace(c, window_us=int(params.window_us) if config.variable_windows else 0,
                    erode_rank=int(params.erode_rank) if config.per_window_rank else 0)
    if config.per_window_test:
        clip = (0, 0, 0, 0)
        if params.clip_view:
            from evcollide.golden.reference import view_margins
            clip = view_margins(0, int(params.window_us), w, camera, params, warp)
        if params.floor_z and float(params.floor_z) != config.floor_z:
            raise ValueError(f"the window's floor_z {params.floor_z} is not the "
                             f"configuration's {config.floor_z}")
        edge = {}
        if config.edge_ref and params.edge_ref:
            from evcollide.golden.reference import edge_slopes
            edge = {"edge_ref": 1, **edge_slopes(int(params.window_us), w, camera, params, warp)}
        c = config.check_coeffs(replace(
            c, two_sided=int(bool(params.two_sided)), floor=int(bool(params.floor_z)),
            clip_left=clip[0], clip_right=clip[1], clip_top=clip[2], clip_bottom=clip[3],
            **edge))
    return c


class CoeffSource:
    """Coefficients per window from IMU samples (or a constant rate), as a callable
    ``(k, t_start_us) -> WindowCoeffs`` for ``GoldenPipeline.run``.

    ``mode``: ``offline`` (the window's own IMU interval) or ``causal`` (the previous
    window's: what a live system knows at the window start). ``gyro``: a constant IMU-frame
    rate (3,) rad/s instead of ``imu``; neither: zero rate. ``omegas`` records the camera-frame
    rate used for each window, by index.
    """

    def __init__(self, config: PipelineConfig, params: AlgorithmParams, camera: Camera,
                 imu: Imu | None = None, mode: str = "offline", warp: str = "pinhole",
                 gyro=None):
        from evcollide.host.imu import IMU_MODES, ImuIntegrator
        if mode not in IMU_MODES:
            raise ValueError(f"mode must be one of {', '.join(IMU_MODES)}, not {mode!r}")
        if warp not in COEFF_WARPS:
            raise ValueError(f"warp must be one of {', '.join(COEFF_WARPS)}, not {warp!r}")
        if warp == "pinhole":
            _camera_factors(camera)
            _check_principal_point(config, camera)
        self.config, self.params, self.camera = config, params, camera
        self.mode, self.warp = mode, warp
        self.gyro = None if gyro is None else np.asarray(gyro, dtype=np.float64).reshape(3)
        self._integ = ImuIntegrator(imu) if imu is not None else None
        self.omegas: dict[int, np.ndarray] = {}
        self.modes: dict[int, str] = {}      # ego-motion modes: each window's, by index
        self._t_origin: int | None = None

    def omega(self, t_start_us: int, window_us: int | None = None) -> np.ndarray:
        """The camera-frame rate (3,) rad/s of the window starting at ``t_start_us``
        (``window_us`` long, default the configuration's window)."""
        if self.gyro is not None:
            w_imu = self.gyro
        elif self._integ is not None:
            w = self.config.window_us if window_us is None else int(window_us)
            w_imu = self._integ.window_means([int(t_start_us)], w, self.mode)[0]
        else:
            w_imu = np.zeros(3)
        return self.camera.r_cam_imu @ w_imu

    def moving(self, t_start_us: int) -> bool:
        """Ego-motion modes (``params.has_modes``): the window starting at ``t_start_us`` is
        rotating when the camera-frame rate over the ``motion_lookback_us`` before it reaches
        ``motion_switch_rad_s`` (as :func:`evcollide.host.adaptive.iter_profile_windows`,
        which the other engines use; the stream's first window looks at its own start)."""
        from evcollide.host.adaptive import profile_modes

        def rate(lo: int, hi: int) -> np.ndarray:
            if self.gyro is not None:
                w_imu = self.gyro
            elif self._integ is not None:
                w_imu = self._integ.window_means([lo], hi - lo, "offline")[0]
            else:
                w_imu = np.zeros(3)
            return self.camera.r_cam_imu @ w_imu
        origin = int(t_start_us) if self._t_origin is None else self._t_origin
        return profile_modes(self.params).is_moving(rate, t_start_us, origin)

    def __call__(self, k: int, t_start_us: int) -> WindowCoeffs:
        if k == 0:
            self._t_origin = int(t_start_us)
        if not self.params.has_modes:
            w = self.omega(t_start_us)
            self.omegas[int(k)] = w
            return window_coeffs(self.config, self.params, self.camera, w, self.warp)
        moving = self.moving(t_start_us)
        one = self.params.for_mode(moving)
        w = self.omega(t_start_us, one.window_us)
        self.omegas[int(k)] = w
        self.modes[int(k)] = "rotating" if moving else "still"
        return window_coeffs(self.config, one, self.camera, w, self.warp)
