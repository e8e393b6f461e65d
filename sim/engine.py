"""The ``rtl`` engine: every window through the simulated RTL (``--engine rtl``).

:class:`RtlEngine` has the engine interface of :mod:`evcollide.host.engines`
(``process(win, omega_cam, *, t_origin_us, omega_seed) -> WindowOutput``). It builds the
:class:`~evcollide.golden.config.PipelineConfig` of the parameters and camera exactly as the
``golden`` engine does, quantises each window's coefficients with
:func:`evcollide.host.coeffs.window_coeffs`, and feeds the windows into one continuous fast
simulation (:class:`~evcollide.sim.session.RtlSession`): the RTL's banks ping-pong from window
to window as in hardware, and the process lives as long as the engine. Window ``k``'s
coefficient set is queued with its events and a closing tick at its end; the RTL buffers two
sets, as it requires.

Per window the output holds the RTL's own ``count`` / ``time_sum`` images and ``score_mask``
(read back through the scan probes: the cells and bits the Scanner read, see
:mod:`evcollide.sim.verilog`), the ``mask`` decoded from its output words, and in ``extra``
the status counters (``dropped_out_of_frame``, ``saturated``, ``k_fx``, ``mask_pixels``,
hardware ``overflow`` and ``stalls``) and the timing in clocks: ``cycles`` (input clocks the
window took, from the clock after the previous window's close to its own close),
``close_to_mask_cycles`` (its close to its last output word) and ``stall_cycles``.

Windows must come in order from window 0 (as :func:`evcollide.host.pipeline.run` gives them);
a window 0 again restarts the simulation with a reset.

RAW EVT 3.0 recordings take the sensor-native path instead (:meth:`RtlEngine.run_words`,
chosen by :func:`evcollide.host.pipeline.run`): the file's words go as they are through the
board's EVT 3.0 decoder and time clamp in front of the pipeline
(:class:`~evcollide.sim.evt3_session.Evt3Session`), the windows are the RTL's own (window 0
starts at the first event the clamp passes on), and the host only queues each window's
coefficient set and collects it. Such a window's ``events`` is the RTL's ``events_in`` (what
the decoder delivered into it) and ``extra`` holds, besides the fields above, the front end's
counters for the window (differences of the board's cumulative counters, read when the
window's mask left, so through the window's closing word): ``decoded_events`` (single and
vector events), ``evt3_<name>`` for every decoder counter (``words`` counts the host's closing
TIME_HIGH words after the file's end too, given in ``closing_words``), ``time_raised`` and
``out_of_sensor`` (the clamp's).
"""

from __future__ import annotations

import sys

import numpy as np

from evcollide.golden.params import AlgorithmParams
from evcollide.golden.types import Camera
from evcollide.host.errors import InputError

from .toolchain import ToolchainError

__all__ = ["RtlEngine"]


class RtlEngine:
    """The simulated RTL as an engine (see the module docstring). ``warp``: ``pinhole`` or
    ``none`` (the warps the hardware implements); ``log``: where the one-time build message
    goes (default stderr)."""

    name = "rtl"

    def __init__(self, params: AlgorithmParams, camera: Camera, warp: str, *, log=None):
        from evcollide.golden.config import PipelineConfig
        if warp not in ("pinhole", "none"):
            raise InputError.option("--warp", f"{warp} has no hardware form; the golden and "
                                    "rtl engines take pinhole or none")
        self.params = params
        self.camera = camera
        self.warp = warp
        try:
            self.config = PipelineConfig.from_params(params, camera)
        except ValueError as e:
            raise InputError(f"rtl engine: {e}") from None
        self._log = log if log is not None else (
            lambda m: print(m, file=sys.stderr, flush=True))
        self._session = None
        self._words_session = None
        self._prev_close = -1

    def coeffs(self, omega_cam: np.ndarray, params: AlgorithmParams | None = None):
        """The window's coefficient set (as :meth:`evcollide.host.engines.GoldenEngine.coeffs`)."""
        from evcollide.host.coeffs import window_coeffs
        return window_coeffs(self.config, params or self.params, self.camera, omega_cam,
                             self.warp)

    def _start(self):
        from .session import RtlSession
        if self._session is None:
            try:
                self._session = RtlSession(self.config, log=self._log)
            except ToolchainError as e:
                raise InputError(f"rtl engine: {e}".splitlines()[0]) from None
        else:
            self._session.reset()
        self._prev_close = -1

    def _extra(self, r, prev_close: int) -> dict:
        st = r.status
        return {"dropped_out_of_frame": int(st["out_of_frame"]),
                "saturated": int(st["saturated"]), "k_fx": int(st["k_fx"]),
                "mask_pixels": int(st["mask_pixels"]), "overflow": int(st["overflow"]),
                "stalls": int(st["stalls"]),
                "cycles": int(r.close_cycle - prev_close),
                "close_to_mask_cycles": int(r.done_cycle - r.close_cycle),
                "stall_cycles": int(r.stall_cycles)}

    def process(self, win, omega_cam: np.ndarray, *, t_origin_us: int = 0,
                omega_seed: np.ndarray | None = None, params: AlgorithmParams | None = None):
        from evcollide.host.pipeline import WindowOutput
        if self._session is None or win.index == 0:
            self._start()
        s = self._session
        if win.index != s.fed:
            raise InputError(f"rtl engine: windows must come in order, expected window "
                             f"{s.fed}, not {win.index}")
        try:
            s.feed(win.index, win.t_start_us, win.events, self.coeffs(omega_cam, params))
            (r,) = s.collect(win.index + 1)
        except ValueError as e:
            raise InputError(f"rtl engine: window {win.index}: {e}") from None
        except (RuntimeError, ToolchainError) as e:
            raise InputError(f"rtl engine: window {win.index}: {e}".splitlines()[0]) from None
        st = r.status
        extra = self._extra(r, self._prev_close)
        self._prev_close = r.close_cycle
        n = int(win.events.shape[0])
        return WindowOutput(
            index=win.index, t_start_us=win.t_start_us, t_end_us=win.t_end_us, events=n,
            events_in_frame=n - int(st["out_of_frame"]), count=r.count, time_sum=r.time_sum,
            score_mask=r.score_mask, mask=r.mask, extra=extra)

    def run_words(self, blocks, omega_for, *, max_windows: int | None = None,
                  keep_events: bool = False, stats=None):
        """Yield a :class:`~evcollide.host.pipeline.WindowOutput` per window of the EVT 3.0
        word stream ``blocks`` (uint16 arrays in stream order) through the RTL's decoder (see
        the module docstring). ``omega_for(t_start_us, t_end_us)``: the window's angular
        velocity (rad/s, camera frame), from which its coefficient set is quantised as in
        :meth:`process`; ``out.omega`` holds it. ``keep_events``: ``raw_events`` = the events
        the decoder delivered into the window. ``stats`` (a WindowStats): ``events``,
        ``windows``, ``t_origin_us`` and, in ``extra``, ``time_raised`` / ``out_of_sensor``
        totals. InputError for a toolchain failure or an RTL that does not finish."""
        from evcollide.host.pipeline import WindowOutput
        from .evt3_session import Evt3Session
        if self._words_session is None:
            try:
                self._words_session = Evt3Session(self.config, log=self._log)
            except ToolchainError as e:
                raise InputError(f"rtl engine: {e}".splitlines()[0]) from None
        omegas = {}
        params = self.params
        if params.has_modes:
            # ego-motion modes: each window's mode from the IMU before it (as the event path's
            # host.adaptive.iter_profile_windows), which gives its length, then its rate
            from evcollide.host.adaptive import profile_modes
            modes = profile_modes(params)
        origin = []

        def coeffs_for(k, t_start, t_end):
            one = None
            if params.has_modes:
                if not origin:
                    origin.append(int(t_start))
                one = params.for_mode(modes.is_moving(omega_for, t_start, origin[0]))
                t_end = int(t_start) + int(one.window_us)
            omegas[k] = np.asarray(omega_for(t_start, t_end), dtype=np.float64)
            return self.coeffs(omegas[k], one)

        prev_close = -1
        it = self._words_session.windows(blocks, coeffs_for, max_windows=max_windows)
        while True:
            try:
                w = next(it)
            except StopIteration:
                return
            except ValueError as e:
                raise InputError(f"rtl engine: {e}") from None
            except (RuntimeError, ToolchainError) as e:
                raise InputError(f"rtl engine: {e}".splitlines()[0]) from None
            r = w.rtl
            extra = self._extra(r, prev_close)
            prev_close = r.close_cycle
            c = w.counters
            extra["decoded_events"] = int(c["single_events"] + c["vector_events"])
            extra.update({f"evt3_{name}": int(v) for name, v in c.items()
                          if name not in ("time_raised", "out_of_sensor")})
            extra["time_raised"] = int(c["time_raised"])
            extra["out_of_sensor"] = int(c["out_of_sensor"])
            extra["closing_words"] = int(w.closing_words)
            n = int(r.status["events_in"])
            if stats is not None:
                if stats.t_origin_us is None:
                    stats.t_origin_us = int(w.t_start_us)
                stats.events += n
                stats.windows += 1
                for name in ("time_raised", "out_of_sensor"):
                    stats.extra[name] = int(stats.extra.get(name, 0)) + extra[name]
            yield WindowOutput(
                index=w.index, t_start_us=w.t_start_us, t_end_us=w.t_end_us, events=n,
                events_in_frame=n - int(r.status["out_of_frame"]), count=r.count,
                time_sum=r.time_sum, score_mask=r.score_mask, mask=r.mask,
                omega=omegas.pop(w.index), extra=extra,
                raw_events=w.delivered if keep_events else None)

    def close(self) -> None:
        """End the simulation processes (also done when the engine is collected)."""
        for name in ("_session", "_words_session"):
            s = getattr(self, name, None)
            if s is not None:
                s.close()
                setattr(self, name, None)

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
