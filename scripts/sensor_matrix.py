"""Static-camera recordings of sensors we do not have, in the files those cameras write.

Issue 3 asks the default profile to find every moving object in >= 90 % of windows, with a
detection away from every moving object in <= 5 %, on real static-camera recordings,
including ones we do not hold. We hold one (the DVXplorer person). This script makes the
others a user would bring, as far as a simulator can: per sensor (frame, focal length in
pixels, file format), static-camera scenes at the scale that sensor sees them (a person
walking at 4 m, a slow one at 6 m, a ball thrown at 3 m, two people crossing, the walker with
1 Hz, 2 Hz and 3 Hz per pixel of background activity, a person far away at 12 m, a faint one
(clothes of low contrast against the background), the walker with an uncalibrated gyro
reading 2 deg/s at rest, the walker beside a lamp flickering at 100 Hz, and the walker in a
room whose lamps flicker at 120 Hz with the light of a sine), rendered by
``evcollide.host.synth`` and written with faery
(AEDAT4, EVT 2.0, EVT 3.0; DAVIS240 as ``t_us x y p`` text) without their exact truth, the
gyro beside them as ``t_us gx gy gz`` text. Each file then goes through what a user runs,
``evcollide evaluate --recording FILE --imu FILE.imu.txt --profile default,dissertation``:
the reader of its format, the event truth (``host/realtruth.py``) and the metrics; the event
truth is also scored against the scene's exact boxes (``event_truth_vs_exact``).
Variants: ``walk_3hz`` also with ``--no-support-auto``, ``walk_bias`` with ``--gyro-bias
none``, ``far`` with ``--no-binning-auto``, ``walk_lit`` with ``--flicker-filter none``, every
scene with ``--support 2`` (``--support2``).

    python scripts/sensor_matrix.py [--sensor NAME ...] [--scene NAME ...] [--duration 1]
        [--seed 7] [--out DIR] [--json OUT] [--support2] [--noise-hz Z] [--also 'ARGS' ...]

docs/evaluation.md, "Sensors we do not have".
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evcollide.golden.types import Imu
from evcollide.host.convert import format_event_lines, format_imu_lines
from evcollide.host.synth import ObjectSpec, SceneConfig, SyntheticRecording


@dataclass(frozen=True)
class Sensor:
    name: str
    width: int
    height: int
    focal_px: float      # a common lens for that sensor
    suffix: str          # file type faery writes (.aedat4, .raw) or .txt
    version: str | None  # EVT version of a .raw file
    hot_pixels: int


#: Sensors and lenses a user is likely to bring (focal lengths: DVS128 with 4.5 mm, 40 um
#: pixels (the sensor of the DvsGesture dataset; not in the default set); DAVIS240/346 with 4.5 mm,
#: 18.5 / 18.5 um pixels; DVXplorer 640 x 480 with 4.5 mm, 9 um; Prophesee Gen3 (VGA,
#: 15 um) with 8 mm; Gen4 / IMX636 (1280 x 720, 4.86 um) with 4 mm).
SENSORS = {
    "dvs128": Sensor("dvs128", 128, 128, 112.0, ".txt", None, 2),
    "davis240": Sensor("davis240", 240, 180, 243.0, ".txt", None, 3),
    "davis346": Sensor("davis346", 346, 260, 243.0, ".aedat4", None, 6),
    "dvxplorer": Sensor("dvxplorer", 640, 480, 500.0, ".aedat4", None, 20),
    "gen3": Sensor("gen3", 640, 480, 533.0, ".raw", "evt2", 20),
    "gen4": Sensor("gen4", 1280, 720, 823.0, ".raw", "evt3", 60),
}


def _person(f, depth_m, speed_mps, x_frac, y_frac, direction, sensor, li=0.9):
    """A person (0.5 x 1.7 m, textured clothes) at ``depth_m`` walking sideways."""
    w, h = f * 0.5 / depth_m, f * 1.7 / depth_m
    h = min(h, 0.9 * sensor.height)
    return ObjectSpec("rect", (w, h), (x_frac * sensor.width, y_frac * sensor.height),
                      (direction * f * speed_mps / depth_m, 0.0), log_intensity=li,
                      texture_contrast=0.5, depth_m=depth_m)


def scene_objects(scene: str, s: Sensor) -> tuple[tuple[ObjectSpec, ...], float]:
    """The scene's objects at sensor ``s``'s scale, and its noise rate per pixel (Hz)."""
    f = s.focal_px
    if scene in ("walk", "walk_noisy", "walk_2hz", "walk_3hz", "walk_bias", "walk_flicker",
                 "walk_lit"):
        objs = (_person(f, 4.0, 1.4, 0.25, 0.5, 1.0, s),)
    elif scene == "far":
        objs = (_person(f, 12.0, 1.0, 0.3, 0.5, 1.0, s),)
    elif scene == "faint":
        objs = (_person(f, 4.0, 1.4, 0.25, 0.5, 1.0, s, li=0.35),)
    elif scene == "slow":
        objs = (_person(f, 6.0, 0.5, 0.35, 0.5, 1.0, s, li=-0.8),)
    elif scene == "ball":
        d = f * 0.22 / 3.0
        objs = (ObjectSpec("disc", (d, d), (0.2 * s.width, 0.3 * s.height),
                           (f * 6.0 / 3.0 * 0.8, f * 6.0 / 3.0 * 0.6), log_intensity=1.1,
                           texture_contrast=0.5, bounce="frame", depth_m=3.0),)
    elif scene == "two":
        objs = (_person(f, 3.5, 1.2, 0.15, 0.5, 1.0, s),
                _person(f, 7.0, 1.0, 0.85, 0.55, -1.0, s, li=-0.9))
    else:
        raise ValueError(scene)
    noise = {"walk_noisy": 1.0, "walk_2hz": 2.0, "walk_3hz": 3.0}.get(scene, 0.1)
    return objs, noise


SCENES = ("walk", "slow", "ball", "two", "walk_noisy", "far", "faint", "walk_2hz", "walk_3hz",
          "walk_bias", "walk_flicker", "walk_lit")

#: The gyro's zero-rate offset (rad/s, IMU frame): the synthetic default (0.6 deg/s), and an
#: uncalibrated MEMS gyro's 2 deg/s for ``walk_bias``.
BIAS = {"walk_bias": (0.01, 0.035, -0.01)}


class _WithLight(SyntheticRecording):
    """The scene with events of mains light added (label -2: not a moving object; the exact
    truth has no box for them, the event truth drops or ignores them)."""

    def light_events(self, t0: int, t1: int) -> list[np.ndarray]:
        raise NotImplementedError

    def labelled_chunks(self, chunk_events=1 << 18):
        parts, labs = [], []
        for c, lab in super().labelled_chunks(chunk_events):
            parts.append(c.events)
            labs.append(lab)
        ev = np.concatenate(parts)
        light = self.light_events(int(ev["t"][0]), int(ev["t"][-1]))
        all_ev = np.concatenate([ev, *light])
        all_lab = np.concatenate([*labs, np.full(all_ev.shape[0] - ev.shape[0], -2,
                                                 dtype=labs[0].dtype)])
        order = np.argsort(all_ev["t"], kind="stable")
        all_ev, all_lab = all_ev[order], all_lab[order]
        from evcollide.host.readers.base import EventChunk
        for k in range(0, all_ev.shape[0], int(chunk_events)):
            yield (EventChunk(all_ev[k:k + chunk_events],
                              np.arange(k, min(k + chunk_events, all_ev.shape[0]),
                                        dtype=np.int64)), all_lab[k:k + chunk_events])


class WithLamp(_WithLight):
    """The scene with a lamp flickering at 100 Hz in view (50 Hz mains): a square of 0.2 m at
    3 m, up and to the right of the walker, every pixel firing two ON events as the light
    rises and two OFF as it falls (0.3 ms of jitter)."""

    def light_events(self, t0, t1):
        from evcollide.golden.types import make_events
        c = self.config
        size = max(4, int(round(c.fx * 0.2 / 3.0)))
        r0, c0 = int(0.15 * c.height), int(0.8 * c.width) - size
        ys, xs = np.mgrid[r0:r0 + size, c0:c0 + size]
        rng = np.random.default_rng([c.seed, 99])
        lamp = []
        for k in range((t1 - t0) // 10_000):
            for phase, pol in ((0, 1), (5_000, 0)):
                for _ in range(2):
                    t = t0 + k * 10_000 + phase + rng.integers(0, 300, xs.size)
                    lamp.append(make_events(t, xs.ravel(), ys.ravel(), pol))
        return lamp


class WithLitRoom(_WithLight):
    """The scene lit by lamps on 60 Hz mains whose light follows a sine at 120 Hz: the bright
    surfaces (a sixth of the frame, in patches) flicker (also where the walker passes in front:
    no occlusion), the walker's clothes do not. Each lit
    pixel fires one ON event per period at its own phase in the rising half (drawn with the
    density of a sine's level crossings, proportional to its slope) and one OFF half a period
    later, 0.15 ms of jitter, and misses a period in ten: events spread over the period, so a
    lock of phases (``host.flicker.flicker_lock``) over many pixels is low."""

    period_us = 1e6 / 120

    def light_events(self, t0, t1):
        from evcollide.golden.types import make_events
        c = self.config
        rng = np.random.default_rng([c.seed, 120])
        # patches: a smooth random field over the frame, its top sixth lit
        gy, gx = max(2, c.height // 16), max(2, c.width // 16)
        coarse = rng.standard_normal((gy, gx))
        field = coarse[np.minimum(np.arange(c.height) * gy // c.height, gy - 1)][
            :, np.minimum(np.arange(c.width) * gx // c.width, gx - 1)]
        field = field + 0.4 * rng.standard_normal(field.shape)
        ys, xs = np.nonzero(field >= np.quantile(field, 5 / 6))
        # ON phase: the slope density of a sine over its rising half, arcsin of a uniform level
        phase = (np.arcsin(rng.uniform(-1, 1, xs.size)) / np.pi) * (self.period_us / 2)
        out = []
        for k in range(int((t1 - t0) // self.period_us)):
            base = t0 + k * self.period_us
            for off, pol in ((0.0, 1), (self.period_us / 2, 0)):
                fire = rng.random(xs.size) >= 0.1
                t = base + self.period_us / 4 + off + phase + rng.normal(0, 150, xs.size)
                t = np.clip(np.round(t), t0, t1).astype(np.int64)[fire]
                out.append(make_events(t, xs[fire], ys[fire], pol))
        return out


def make(sensor: Sensor, scene: str, seed: int, duration_s: float,
         noise_hz: float | None = None) -> SyntheticRecording:
    """The scene at the sensor's scale; ``noise_hz`` overrides its background activity."""
    objs, noise = scene_objects(scene, sensor)
    if noise_hz is not None:
        noise = float(noise_hz)
    fast = max(math.hypot(*o.velocity_pxps) for o in objs)
    cfg = SceneConfig(name=f"{sensor.name}_{scene}", seed=seed, duration_s=duration_s,
                      width=sensor.width, height=sensor.height, fx=sensor.focal_px,
                      fy=sensor.focal_px, objects=objs, noise_rate_hz=noise,
                      hot_pixels=sensor.hot_pixels,
                      gyro_bias_rad_s=BIAS.get(scene, (0.008, -0.005, 0.003)),
                      # one rendered frame per 0.5 px of the fastest object, at most 4 kHz
                      max_step_px=max(0.5, fast / 4000.0))
    cls = {"walk_flicker": WithLamp, "walk_lit": WithLitRoom}.get(scene, SyntheticRecording)
    return cls(cfg)


def write(rec: SyntheticRecording, sensor: Sensor, path: Path) -> int:
    """The events in the sensor's format at ``path``, the gyro as ``t_us gx gy gz`` text
    beside it (``.imu.txt``, on the events' clock: a RAW file's time starts at 0)."""
    ev = rec.events()
    imu = rec.imu()
    t0 = int(ev["t"][0]) if sensor.suffix == ".raw" and len(ev) else 0
    imu_path = path.with_suffix(".imu.txt")
    imu_path.write_bytes(format_imu_lines(Imu(imu.t_us - t0, imu.gyro)))
    if sensor.suffix == ".txt":
        path.write_bytes(format_event_lines(ev))
        return len(ev)
    import faery
    arr = np.zeros(len(ev), dtype=faery.EVENTS_DTYPE)
    arr["t"], arr["x"], arr["y"], arr["on"] = ev["t"], ev["x"], ev["y"], ev["p"] > 0
    stream = faery.events_stream_from_array(arr, dimensions=(sensor.width, sensor.height))
    kw = {"version": sensor.version} if sensor.version else {}
    stream.to_file(str(path), **kw)
    return len(ev)


def evaluate(path: Path, sensor: Sensor, out_json: Path, extra=()) -> dict:
    from evcollide.host.cli import main
    argv = ["evaluate", "--recording", str(path), "--profile", "default,dissertation",
            "--quiet", "--json", str(out_json), "--imu", str(path.with_suffix(".imu.txt")),
            *extra]
    if sensor.suffix == ".txt":
        argv += ["--format", "dissertation", "--frame", f"{sensor.width}x{sensor.height}"]
    rc = main(argv)
    if rc != 0:
        raise SystemExit(f"{path}: evaluate returned {rc}")
    return json.loads(out_json.read_text())


def event_truth_check(rec: SyntheticRecording, window_us: int) -> dict:
    """The event truth (what ``evaluate --recording`` scores against) against the scene's
    exact boxes, at this sensor's scale."""
    from evcollide.host.realtruth import against_exact
    s = against_exact(rec, window_us).summary()
    return {k: s[k] for k in ("windows", "detection_area", "each_object", "precision",
                              "recall")}


def _figures(r: dict) -> dict:
    return {k: r[k] for k in ("windows", "windows_with_objects", "found", "false_alarm_rate",
                              "precision", "recall", "support", "binning") if k in r}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sensor", action="append", choices=list(SENSORS))
    ap.add_argument("--scene", action="append", choices=list(SCENES))
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", type=Path, default=Path("build/sensor_matrix"))
    ap.add_argument("--json", type=Path)
    ap.add_argument("--support2", action="store_true",
                    help="also run the default with --support 2")
    ap.add_argument("--noise-hz", type=float, default=None,
                    help="background activity of every scene (Hz per pixel) instead of its own")
    ap.add_argument("--also", action="append", default=[], metavar="ARGS",
                    help="also run the default with these evaluate options (e.g. "
                         "'--binning 2'); repeatable")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for sname in a.sensor or [s for s in SENSORS if s != "dvs128"]:
        s = SENSORS[sname]
        for scene in a.scene or list(SCENES):
            t0 = time.perf_counter()
            rec = make(s, scene, a.seed, a.duration, a.noise_hz)
            tag = "" if a.noise_hz is None else f"_{a.noise_hz:g}hz"
            path = a.out / f"{s.name}_{scene}{tag}{s.suffix}"
            n = write(rec, s, path)
            t1 = time.perf_counter()
            doc = evaluate(path, s, a.out / f"{s.name}_{scene}.json")
            t2 = time.perf_counter()
            row = {"sensor": s.name, "scene": scene, "file": str(path), "events": n,
                   "render_s": round(t1 - t0, 1), "evaluate_s": round(t2 - t1, 1)}
            for run in doc["runs"]:
                row[run["profile"]] = _figures(run["recordings"][str(path)])
                row.setdefault("notes", []).extend(run["notes"])
            variants = {"walk_3hz": [("default_k1", ("--no-support-auto",))],
                        "walk_bias": [("default_raw_gyro", ("--gyro-bias", "none"))],
                        "far": [("default_bin1", ("--no-binning-auto",))],
                        "walk_lit": [("default_no_flicker_filter", ("--flicker-filter", "none"))]}
            todo = variants.get(scene, []) + ([("default_support2", ("--support", "2"))]
                                              if a.support2 else [])
            todo += [(f"default {extra}", tuple(extra.split())) for extra in a.also]
            for i, (key, extra) in enumerate(todo):
                d = evaluate(path, s, a.out / f"{s.name}_{scene}{tag}_v{i}.json",
                             ("--profile", "default", *extra))
                row[key] = _figures(d["runs"][0]["recordings"][str(path)])
            w_us = int(doc["runs"][0]["params"]["window_us"])
            row["event_truth_vs_exact"] = event_truth_check(rec, w_us)
            rows.append(row)
            d, p = row["default"], row["dissertation"]
            print(f"{s.name:9s} {scene:10s} {n:9d} ev  default: {d['windows']:3d} w, found "
                  f"{100 * d['found']:6.1f} %, FA {100 * d['false_alarm_rate']:5.1f} %   "
                  f"dissertation: found {100 * p['found']:6.1f} %, FA "
                  f"{100 * p['false_alarm_rate']:5.1f} %   event truth: area "
                  f"{100 * row['event_truth_vs_exact']['detection_area']:5.1f} %   "
                  + (f"support 2: found {100 * row['default_support2']['found']:5.1f} %, FA "
                     f"{100 * row['default_support2']['false_alarm_rate']:5.1f} %   "
                     if a.support2 else "")
                  + "".join(f"{extra}: found {100 * row['default ' + extra]['found']:5.1f} %, "
                            f"FA {100 * row['default ' + extra]['false_alarm_rate']:5.1f} %   "
                            for extra in a.also) +
                  f"({row['render_s']} + "
                  f"{row['evaluate_s']} s)", flush=True)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
