"""Engines: one window of events in, images and a mask out.

* ``float``: the float reference of the published algorithm (evcollide.golden.reference).
* ``golden``: the bit-exact fixed-point model of the hardware (evcollide.golden.model).
* ``rtl``: the RTL itself, simulated (evcollide.sim).
"""

from __future__ import annotations

import numpy as np

from evcollide.golden.params import AlgorithmParams
from evcollide.golden.types import Camera
from evcollide.host.windows import Window

__all__ = ["FloatEngine", "GoldenEngine", "RtlEngine"]


class FloatEngine:
    name = "float"

    def __init__(self, params: AlgorithmParams, camera: Camera, warp: str):
        self.params = params
        self.camera = camera
        self.warp = warp

    def process(self, win: Window, omega_cam: np.ndarray, *, t_origin_us: int = 0,
                omega_seed: np.ndarray | None = None, omega_slope: np.ndarray | None = None,
                params: AlgorithmParams | None = None):
        """One window with ``params`` (default the engine's: one mode's parameters)."""
        from evcollide.golden.reference import process_window
        from evcollide.host.pipeline import WindowOutput
        im = process_window(win.events, win.t_start_us, omega_cam, self.camera,
                            params or self.params,
                            warp=self.warp, t_origin_us=t_origin_us, omega_seed=omega_seed,
                            omega_slope=omega_slope)
        return WindowOutput(
            index=win.index, t_start_us=win.t_start_us, t_end_us=win.t_end_us,
            events=int(im.events), events_in_frame=int(im.events_in_frame), count=im.count,
            time_sum=im.time_sum, score_mask=im.score_mask, mask=im.mask,
            extra={"dropped_out_of_frame": int(im.dropped_out_of_frame),
                   "threshold": float(im.threshold)})


class GoldenEngine:
    """The bit-exact fixed-point model: integer ``count`` and ``time_sum`` (tau units), the
    per-window coefficients quantised by the host from the window's angular velocity."""

    name = "golden"

    def __init__(self, params: AlgorithmParams, camera: Camera, warp: str,
                 window_min_us: int | None = None):
        from evcollide.golden.config import PipelineConfig
        from evcollide.golden.model import GoldenPipeline
        from evcollide.host.errors import InputError
        if warp not in ("pinhole", "none"):
            raise InputError.option("--warp", f"{warp} has no hardware form; the golden and "
                                    "rtl engines take pinhole or none")
        self.params = params
        self.camera = camera
        self.warp = warp
        try:
            fx = {} if window_min_us is None else {"window_min_us": window_min_us}
            self.config = PipelineConfig.from_params(params, camera, **fx)
        except ValueError as e:
            raise InputError(f"golden engine: {e}") from None
        self.pipeline = GoldenPipeline(self.config)

    def coeffs(self, omega_cam: np.ndarray, params: AlgorithmParams | None = None):
        """The window's coefficient set; ``params`` (default the engine's; with ego-motion
        modes the window's mode, ``AlgorithmParams.for_mode``) gives its threshold and, on a
        configuration with per-window lengths and ranks, its length and erosion rank."""
        from evcollide.host.coeffs import window_coeffs
        return window_coeffs(self.config, params or self.params, self.camera, omega_cam,
                             self.warp)

    def process(self, win: Window, omega_cam: np.ndarray, *, t_origin_us: int = 0,
                omega_seed: np.ndarray | None = None, params: AlgorithmParams | None = None):
        """One window, with ``params``' threshold (and length and rank: :meth:`coeffs`)."""
        from evcollide.host.pipeline import WindowOutput
        g = self.pipeline.process_window(win.events, win.index, win.t_start_us,
                                         self.coeffs(omega_cam, params))
        st = g.status
        return WindowOutput(
            index=win.index, t_start_us=win.t_start_us, t_end_us=win.t_end_us,
            events=int(win.events.shape[0]),
            events_in_frame=int(win.events.shape[0]) - int(st.out_of_frame),
            count=g.count, time_sum=g.time_sum, score_mask=g.score_mask, mask=g.mask,
            extra={"dropped_out_of_frame": int(st.out_of_frame), "saturated": int(st.saturated),
                   "k_fx": int(st.k_fx), "mask_pixels": int(st.mask_pixels)})


class RtlEngine:
    """The RTL itself, simulated: :class:`evcollide.sim.engine.RtlEngine` (the exported
    Verilog in a Verilator C++ testbench, one continuous simulation of the recording; the
    first use builds it, about a minute, then it is cached). Same integer outputs as the
    golden engine, plus the RTL's timing in ``extra``."""

    name = "rtl"

    def __init__(self, params: AlgorithmParams, camera: Camera, warp: str):
        from evcollide.sim.engine import RtlEngine as SimRtlEngine
        self._impl = SimRtlEngine(params, camera, warp)
        self.params, self.camera, self.warp = params, camera, warp
        self.config = self._impl.config

    def coeffs(self, omega_cam: np.ndarray):
        return self._impl.coeffs(omega_cam)

    def process(self, win: Window, omega_cam: np.ndarray, *, t_origin_us: int = 0,
                omega_seed: np.ndarray | None = None, params: AlgorithmParams | None = None):
        return self._impl.process(win, omega_cam, t_origin_us=t_origin_us,
                                  omega_seed=omega_seed, params=params)

    def run_words(self, blocks, omega_for, *, max_windows: int | None = None,
                  keep_events: bool = False, stats=None):
        """RAW EVT 3.0 words through the RTL's own decoder:
        :meth:`evcollide.sim.engine.RtlEngine.run_words`."""
        return self._impl.run_words(blocks, omega_for, max_windows=max_windows,
                                    keep_events=keep_events, stats=stats)

    def close(self) -> None:
        self._impl.close()
