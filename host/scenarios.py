"""Scene presets: one per kind of sequence of the dissertation (section 4.1.2.2), and the demo.

* ``static``: static camera, no moving objects (false positives, noise resilience).
* ``dynamic_camera``: rotating camera, no moving objects (ego-motion compensation).
* ``dynamic_object_1`` .. ``dynamic_object_4``: static camera, one to three objects of
  different speeds, sizes and paths; ``dynamic_object_2`` bounces off the image borders and
  ``dynamic_object_4`` has one object bouncing off a wall line.
* ``dynamic_1`` .. ``dynamic_3``: rotating camera (about 110, 220 and 370 deg/s peak) and
  one to three textured objects of 15-27 px at 400-800 px/s (balls, a drone, a package, a
  bird at 1.5-4 m and 5-10 m/s; docs/synthetic.md).

Outside ``all`` (:data:`EXTRA_PRESETS`): ``dynamic_slow_1`` .. ``dynamic_slow_3``, the same
rotations with the first study's untextured objects at 50-220 px/s (the algorithm's limit).

Every preset is a DAVIS240-like 240 x 180 camera (fx = fy = 200) in front of a textured
background, with sensor noise (0.1 Hz a pixel), three hot pixels and a gyro with noise and bias.
``PRESETS[name](**overrides)`` returns the :class:`~evcollide.host.synth.SceneConfig`; the
overrides are the preset parameters (``seed``, ``duration_s``, ``rotation_dps``, ``n_objects``,
``speed_pxps``, ``size_px``, ``noise_hz``, ``hot_pixels``) or any ``SceneConfig`` field.
``make_scene(name, **overrides)`` returns the :class:`SyntheticRecording`.

``python -m evcollide.host.scenarios [NAME ...]`` generates the presets and prints their event
counts and generation speed.
"""

from __future__ import annotations

__all__ = ["PRESETS", "EXTRA_PRESETS", "PRESET_PARAMETERS", "preset", "make_scene",
           "demo_scene", "parse_override", "Preset"]

import math
from dataclasses import fields
from typing import Callable

import numpy as np

from evcollide.host.errors import InputError
from evcollide.host.synth import ObjectSpec, SceneConfig, SyntheticRecording

#: The preset parameters, their types and meaning (any SceneConfig field is accepted as well).
PRESET_PARAMETERS: dict[str, tuple[type, str]] = {
    "seed": (int, "random seed of texture, sensor, noise, IMU and added objects"),
    "duration_s": (float, "length of the scene in seconds"),
    "rotation_dps": (tuple, "peak camera rotation rate in deg/s: one number (the preset's axis "
                            "mix scaled so that its largest axis has this amplitude) or x,y,z"),
    "n_objects": (int, "number of moving objects (the preset's first ones, then seeded "
                       "random ones)"),
    "speed_pxps": (float, "speed of the first object in px/s (the others keep their ratio)"),
    "size_px": (float, "size of the first object in px (the others keep their ratio)"),
    "noise_hz": (float, "background-activity noise rate in Hz per pixel"),
    "hot_pixels": (int, "number of hot pixels"),
}

_ROT_MODERATE = ((60.0, 90.0, 30.0), (1.1, 1.4, 0.8))
_ROT_MEDIUM = ((120.0, 180.0, 60.0), (1.7, 2.1, 1.2))
_ROT_FAST = ((200.0, 300.0, 100.0), (2.3, 2.9, 1.7))
#: Phase of the new rotating presets: each axis starts at its peak rate (a cosine), so the
#: attitude swings symmetrically about the start (a sine starting at rest drifts the view by
#: twice the swing amplitude to one side and takes the objects out of view for long spells).
_PHASE_PEAK = (math.pi / 2, math.pi / 2, math.pi / 2)
_ROT_SHAPE = (2.0 / 3.0, 1.0, 1.0 / 3.0)     # axis mix for presets that do not rotate
_FREQ_DEFAULT = (1.3, 1.7, 0.9)


def _disc(d, start, vel, li, **kw) -> ObjectSpec:
    return ObjectSpec("disc", (d, d), start, vel, log_intensity=li, **kw)


def _rect(w, h, start, vel, li, **kw) -> ObjectSpec:
    return ObjectSpec("rect", (w, h), start, vel, log_intensity=li, **kw)


# Objects: (shape, size, start, velocity, brightness, extras); positions in the reference
# image plane of 240 x 180, so every object stays in view for most of a one-second scene.
_OBJECTS: dict[str, tuple[ObjectSpec, ...]] = {
    "static": (),
    "dynamic_camera": (),
    "dynamic_object_1": (
        _disc(30, (30, 80), (120, 15), 1.2),),
    "dynamic_object_2": (
        _disc(24, (50, 40), (90, 160), 1.1, bounce="frame"),),
    "dynamic_object_3": (
        _disc(16, (225, 50), (-220, 40), -1.2, depth_m=1.5),
        _rect(40, 30, (60, 125), (35, -10), 0.9, texture_contrast=0.4, depth_m=3.0)),
    "dynamic_object_4": (
        _disc(26, (30, 60), (90, 0), 1.0, wobble_amp_px=(0, 30), wobble_hz=1.0),
        _rect(24, 18, (210, 160), (-70, -60), -1.1, depth_m=2.5),
        _disc(18, (100, 120), (150, 30), 1.3, bounce=(-math.inf, -math.inf, 170.0, math.inf),
              depth_m=1.5)),
    # Rotating camera: objects that threaten a UAV, seen at 240 x 180 with f = 200 px (image
    # speed = f v / Z, size = f D / Z; docs/synthetic.md "Rotating presets"), textured.
    "dynamic_1": (
        # a football (0.22 m) thrown at 5 m/s, 2 m away: 22 px, 500 px/s; bounces off walls
        _disc(22, (40, 70), (400, 300), 1.0, texture_contrast=0.6, bounce="frame"),),
    "dynamic_2": (
        # a ball (0.2 m) at 6 m/s, 1.5 m away: 27 px, 800 px/s, dark, bouncing
        _disc(27, (120, 120), (640, -480), -1.0, texture_contrast=0.5, bounce="frame",
              depth_m=1.5),
        # a small drone (0.4 x 0.27 m) crossing at 6 m/s, 3 m away: 27 x 18 px, 400 px/s
        _rect(27, 18, (200, 50), (-370, 150), 0.9, texture_contrast=0.4, bounce="frame",
              depth_m=3.0)),
    "dynamic_3": (
        # a ball (0.22 m) at 8 m/s, 2 m away: 22 px, 800 px/s
        _disc(22, (30, 50), (760, 250), 1.1, texture_contrast=0.6, bounce="frame",
              depth_m=2.0),
        # a thrown package (0.3 m) at 5 m/s, 2.5 m away: 24 px, 400 px/s, tumbling path
        _rect(24, 24, (160, 110), (-380, 120), 0.9, texture_contrast=0.5, wobble_amp_px=(20, 25),
              wobble_hz=3.0, bounce="frame", depth_m=2.5),
        # a bird (0.3 m) at 10 m/s, 4 m away: 15 px, 500 px/s, dark
        _disc(15, (120, 30), (-300, 400), -1.2, texture_contrast=0.4, bounce="frame",
              depth_m=4.0)),
}

#: Presets outside ``all``: the rotating scenes of the first study, kept as the algorithm's
#: measured limit (docs/evaluation.md): untextured objects of 16-32 px at 50-220 px/s under
#: the same rotations (0.25-2.2 m/s at 1.2-3 m).
_EXTRA_OBJECTS: dict[str, tuple[ObjectSpec, ...]] = {
    "dynamic_slow_1": (
        _disc(32, (40, 70), (120, 0), 1.2),),
    "dynamic_slow_2": (
        _disc(24, (120, 120), (140, -110), -1.2, bounce="frame", depth_m=1.5),
        _rect(36, 24, (190, 50), (-60, 25), 1.0, texture_contrast=0.4, depth_m=3.0)),
    "dynamic_slow_3": (
        _disc(28, (30, 50), (200, 60), 1.2, depth_m=2.0),
        _rect(30, 30, (160, 110), (-50, 0), 1.0, texture_contrast=0.4, wobble_amp_px=(20, 25),
              wobble_hz=1.5, depth_m=3.0),
        _disc(18, (120, 30), (-90, 150), -1.3, bounce="frame", depth_m=1.2)),
}

_ROTATION: dict[str, tuple | None] = {
    "static": None, "dynamic_camera": _ROT_MEDIUM,
    "dynamic_object_1": None, "dynamic_object_2": None, "dynamic_object_3": None,
    "dynamic_object_4": None,
    "dynamic_1": _ROT_MODERATE + (_PHASE_PEAK,), "dynamic_2": _ROT_MEDIUM + (_PHASE_PEAK,),
    "dynamic_3": _ROT_FAST + (_PHASE_PEAK,),
    "dynamic_slow_1": _ROT_MODERATE, "dynamic_slow_2": _ROT_MEDIUM, "dynamic_slow_3": _ROT_FAST,
}

_DESCRIPTION = {
    "static": "static camera, no moving objects",
    "dynamic_camera": "rotating camera (about 220 deg/s peak), no moving objects",
    "dynamic_object_1": "static camera, one bright disc (30 px) crossing at 120 px/s",
    "dynamic_object_2": "static camera, one ball (24 px) bouncing off the image borders",
    "dynamic_object_3": "static camera, a fast small dark disc and a slow large textured box",
    "dynamic_object_4": "static camera, three objects: curved path, diagonal, bouncing off a "
                        "wall line at x = 170",
    "dynamic_1": "rotating camera (about 110 deg/s peak), a textured ball thrown at 500 px/s",
    "dynamic_2": "rotating camera (about 220 deg/s peak), a ball at 800 px/s and a drone at "
                 "400 px/s, textured",
    "dynamic_3": "rotating camera (about 370 deg/s peak), a ball, a package and a bird at "
                 "400-800 px/s, textured",
    "dynamic_slow_1": "(outside all) rotating camera (about 110 deg/s peak), one untextured "
                      "disc at 120 px/s",
    "dynamic_slow_2": "(outside all) rotating camera (about 220 deg/s peak), an untextured "
                      "bouncing ball and a textured box at 60-180 px/s",
    "dynamic_slow_3": "(outside all) rotating camera (about 370 deg/s peak), three objects at "
                      "50-210 px/s",
}


def _random_object(rng: np.random.Generator, size: float, speed: float) -> ObjectSpec:
    """A seeded extra object: 15..40 px (scaled by size/30), 40..250 px/s (scaled by
    speed/120), bright or dark, one in three bouncing off the frame."""
    s = float(rng.uniform(15, 40)) * size / 30.0
    v = float(rng.uniform(40, 250)) * speed / 120.0
    ang = float(rng.uniform(0, 2 * math.pi))
    shape = "disc" if rng.random() < 0.6 else "rect"
    w, h = (s, s) if shape == "disc" else (s, s * float(rng.uniform(0.6, 1.0)))
    return ObjectSpec(
        shape, (w, h), (float(rng.uniform(30, 210)), float(rng.uniform(30, 150))),
        (v * math.cos(ang), v * math.sin(ang)),
        log_intensity=float(rng.choice([-1.0, 1.0]) * rng.uniform(0.8, 1.4)),
        texture_contrast=0.4 if rng.random() < 0.3 else 0.0,
        bounce="frame" if rng.random() < 1 / 3 else None,
        depth_m=float(rng.uniform(1.0, 5.0)))


def _number(name: str, value, kind: type, minimum: float, strict: bool = False):
    try:
        if kind is int:
            if isinstance(value, bool) or float(value) != int(float(value)):
                raise ValueError
            v = int(float(value))
        else:
            v = float(value)
    except (TypeError, ValueError):
        raise InputError.option(name, f"must be {'an integer' if kind is int else 'a number'}, "
                                      f"not {value!r}") from None
    if not math.isfinite(v) or v < minimum or (strict and v <= minimum):
        raise InputError.option(name, f"must be {'>' if strict else '>='} {minimum:g}, "
                                      f"not {value!r}")
    return v


class Preset:
    """A named scene recipe: ``preset(**overrides) -> SceneConfig``."""

    def __init__(self, name: str, description: str, rotation, objects, duration_s: float = 1.0):
        self.name = name
        self.description = description
        self._rotation = rotation
        self._objects = tuple(objects)
        self.duration_s = duration_s

    def __repr__(self) -> str:
        return f"Preset({self.name!r}: {self.description})"

    def __call__(self, **overrides) -> SceneConfig:
        scene_fields = {f.name for f in fields(SceneConfig)} - {"objects", "name"}
        for key in overrides:
            if key not in PRESET_PARAMETERS and key not in scene_fields:
                raise InputError.option(
                    key, f"preset {self.name} has no parameter {key!r}; parameters: "
                         f"{', '.join(PRESET_PARAMETERS)} or a SceneConfig field")
        o = dict(overrides)
        seed = _number("seed", o.pop("seed", 0), int, 0)
        duration = _number("duration_s", o.pop("duration_s", self.duration_s), float, 0, True)
        noise = _number("noise_hz", o.pop("noise_hz", 0.1), float, 0)
        hot = _number("hot_pixels", o.pop("hot_pixels", 3), int, 0)
        amp, freq, *phase = self._rotation if self._rotation else ((0.0, 0.0, 0.0),
                                                                   _FREQ_DEFAULT)
        phase = phase[0] if phase else (0.0, 0.0, 0.0)
        if "rotation_dps" in o:
            amp = self._rotation_amplitude(o.pop("rotation_dps"), amp)
        objects = list(self._objects)
        speed = size = None
        if "speed_pxps" in o:
            speed = _number("speed_pxps", o.pop("speed_pxps"), float, 0)
        if "size_px" in o:
            size = _number("size_px", o.pop("size_px"), float, 0, True)
        if "n_objects" in o:
            n = _number("n_objects", o.pop("n_objects"), int, 0)
            if n > 20:
                raise InputError.option("n_objects", f"must be <= 20, not {n}")
            rng = np.random.default_rng([seed, 99])
            while len(objects) < n:
                objects.append(_random_object(rng, size or 30.0, speed or 120.0))
            objects = objects[:n]
        if objects and (speed is not None or size is not None):
            objects = self._scaled(objects, speed, size)
        config = SceneConfig(
            name=self.name, seed=seed, duration_s=duration, omega_amp_dps=amp,
            omega_freq_hz=freq, omega_phase_rad=phase, objects=tuple(objects),
            noise_rate_hz=noise, hot_pixels=hot)
        return config.replace(**o) if o else config

    @staticmethod
    def _rotation_amplitude(value, amp) -> tuple[float, float, float]:
        if isinstance(value, str):
            value = [v for v in value.split(",") if v.strip()]
        if np.ndim(value) == 0:
            peak = _number("rotation_dps", value, float, 0)
            shape = np.asarray(amp if max(amp) > 0 else _ROT_SHAPE, dtype=np.float64)
            return tuple(float(v) for v in shape / shape.max() * peak)
        vals = list(value)
        if len(vals) != 3:
            raise InputError.option("rotation_dps", f"must be one number or three (x,y,z), "
                                                    f"not {value!r}")
        return tuple(_number("rotation_dps", v, float, 0) for v in vals)

    @staticmethod
    def _scaled(objects, speed, size) -> list[ObjectSpec]:
        first = objects[0]
        v0 = math.hypot(*first.velocity_pxps)
        k_speed = 1.0 if speed is None else (speed / v0 if v0 > 0 else 0.0)
        k_size = 1.0 if size is None else size / max(first.size_px)
        out = []
        for o in objects:
            kw = {f.name: getattr(o, f.name) for f in fields(ObjectSpec)}
            kw["velocity_pxps"] = tuple(v * k_speed for v in o.velocity_pxps)
            kw["wobble_hz"] = o.wobble_hz * k_speed
            kw["size_px"] = tuple(s * k_size for s in o.size_px)
            out.append(ObjectSpec(**kw))
        return out


#: The nine presets of ``all`` (one per kind of sequence of the dissertation).
PRESETS: dict[str, Callable[..., SceneConfig]] = {
    name: Preset(name, _DESCRIPTION[name], _ROTATION[name], _OBJECTS[name])
    for name in _OBJECTS
}
#: Named presets outside ``all`` (the algorithm's limits, reported separately).
EXTRA_PRESETS: dict[str, Callable[..., SceneConfig]] = {
    name: Preset(name, _DESCRIPTION[name], _ROTATION[name], _EXTRA_OBJECTS[name])
    for name in _EXTRA_OBJECTS
}


def preset(name: str) -> Callable[..., SceneConfig]:
    """The preset ``name`` from :data:`PRESETS` or :data:`EXTRA_PRESETS` (InputError naming
    ``--preset`` otherwise)."""
    if name in PRESETS:
        return PRESETS[name]
    if name in EXTRA_PRESETS:
        return EXTRA_PRESETS[name]
    raise InputError.option("--preset", f"unknown preset {name!r}; presets: "
                                        f"{', '.join([*PRESETS, *EXTRA_PRESETS])}")


def make_scene(name: str, **overrides) -> SyntheticRecording:
    """The recording of preset ``name`` (from :data:`PRESETS` or :data:`EXTRA_PRESETS`) with
    ``overrides`` (see :data:`PRESET_PARAMETERS`)."""
    return SyntheticRecording(preset(name)(**overrides))


def demo_scene(seed: int = 0) -> SyntheticRecording:
    """The scene of ``evcollide demo``: 0.3 s, a rotating camera (about 120 deg/s peak on the
    y axis) and two objects: a bright disc crossing left to right and a dark box bouncing off
    the bottom border."""
    config = SceneConfig(
        name="demo", seed=_number("seed", seed, int, 0), duration_s=0.3,
        omega_amp_dps=(80.0, 120.0, 40.0), omega_freq_hz=(1.3, 1.7, 0.9),
        omega_phase_rad=(0.0, 0.5, 1.0),
        objects=(_disc(30, (50, 70), (180, 20), 1.2, depth_m=2.0),
                 _rect(28, 22, (170, 120), (-80, 160), -1.1, bounce="frame", depth_m=3.0)))
    return SyntheticRecording(config)


def parse_override(text: str, option: str = "--set") -> tuple[str, object]:
    """``"key=value"`` from the command line to ``(key, value)``: integers for integer
    parameters, ``rotation_dps`` as one number or ``x,y,z``, numbers otherwise."""
    key, sep, value = str(text).partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not key or not value:
        raise InputError.option(option, f"expected key=value, not {text!r}")
    types = {k: t for k, (t, _) in PRESET_PARAMETERS.items()}
    defaults = {f.name: f.default for f in fields(SceneConfig)}
    if key not in types and (key not in defaults or key in ("objects", "name")):
        raise InputError.option(option, f"unknown parameter {key!r}; parameters: "
                                        f"{', '.join(PRESET_PARAMETERS)} or a SceneConfig field")
    kind = types.get(key)
    if kind is None:
        d = defaults[key]
        kind = tuple if isinstance(d, tuple) else int if isinstance(d, int) else float
    try:
        if kind is tuple:
            parts = [float(v) for v in value.split(",")]
            return key, parts[0] if len(parts) == 1 and key == "rotation_dps" else tuple(parts)
        if kind is int:
            return key, int(value)
        return key, float(value)
    except ValueError:
        raise InputError.option(option, f"{key}: cannot read {value!r} as "
                                        f"{'an integer' if kind is int else 'numbers'}") from None


def _benchmark(names: list[str], duration_s: float | None) -> None:
    import time

    print(f"{'preset':18s} {'sim s':>6s} {'events':>9s} {'Mev/s':>6s} {'objects':>8s} "
          f"{'noise':>7s} {'gen s':>6s} {'s/sim s':>8s} {'ev/s gen':>10s}")
    for name in names:
        kw = {} if duration_s is None else {"duration_s": duration_s}
        if name == "demo":
            rec = demo_scene()
            if duration_s is not None:
                rec = SyntheticRecording(rec.config.replace(duration_s=duration_s))
        else:
            rec = make_scene(name, **kw)
        t = time.perf_counter()
        n = n_obj = n_noise = 0
        for chunk, lab in rec.labelled_chunks():
            n += len(lab)
            n_obj += int((lab >= 0).sum())
            n_noise += int((lab == -2).sum())
        dt = time.perf_counter() - t
        sim = rec.config.duration_s
        print(f"{name:18s} {sim:6.2f} {n:9d} {n / sim / 1e6:6.2f} {n_obj:8d} {n_noise:7d} "
              f"{dt:6.2f} {dt / sim:8.2f} {n / dt:10.0f}")


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="Generate scene presets and report their speed.")
    ap.add_argument("names", nargs="*", default=list(PRESETS) + list(EXTRA_PRESETS) + ["demo"],
                    help="presets, or demo (default: all of them)")
    ap.add_argument("--duration", type=float, default=None, help="override duration_s")
    args = ap.parse_args()
    _benchmark(args.names, args.duration)
