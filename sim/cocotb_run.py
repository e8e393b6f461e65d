"""Build and run the cocotb testbenches from pytest (``cocotb_tools.runner``, Verilator).

:func:`run_cocotb` is what a pytest case calls: it exports the design (:mod:`.verilog`), builds
it with Verilator in its own folder ``build_root()/cocotb/<case>`` (so ``pytest -n auto`` runs
cases in parallel), runs the named cocotb test module with the bench options in the
environment (``EVCOLLIDE_TB``: JSON, read back by :func:`evcollide.sim.tb_pipeline
.bench_config`) and returns a :class:`CocotbResult` with every test's outcome parsed from the
results XML.

A build is reused when the folder holds a finished build of the same Verilog, flags and
toolchain (a stamp written only after success); otherwise the folder is emptied first, since a
failed build leaves a folder that later builds would trip over. Waves: ``EVCOLLIDE_WAVES=1``
builds with ``--trace`` in ``<case>-waves/`` and writes ``dump.vcd`` there (VCD: FST would
need liblz4-dev).
"""

from __future__ import annotations

import fcntl
import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from .toolchain import (ToolchainError, activate, build_root, content_hash, fresh_dir,
                        waves_requested)

__all__ = ["CocotbResult", "run_cocotb", "BUILD_ARGS", "COCOTB_CASES"]

#: Verilator options of the cocotb builds (speed of the model; the C++ is compiled -O1 via
#: MAKEFLAGS to keep the build short, the VPI access costs more than the model anyway).
BUILD_ARGS = ("-O3", "--x-assign", "fast", "--x-initial", "fast", "-Wno-fatal", "-Wno-lint",
              "-Wno-style", "-Wno-UNOPTFLAT")


@dataclass
class CocotbResult:
    """Outcome of one cocotb run: ``tests`` maps a test name to ``None`` (passed), ``"skip"``
    or the failure text; ``log`` is the path of the simulation log; ``built`` whether this
    run compiled the design (False: reused)."""

    tests: dict = field(default_factory=dict)
    log: Path | None = None
    built: bool = False
    build_dir: Path | None = None

    @property
    def failed(self) -> dict:
        return {k: v for k, v in self.tests.items() if v not in (None, "skip")}

    def summary(self) -> str:
        lines = [f"{len(self.tests)} cocotb tests, {len(self.failed)} failed (log {self.log})"]
        for name, text in self.failed.items():
            lines.append(f"FAILED {name}:\n{text}")
        return "\n".join(lines)


def _results(xml_path: Path) -> dict:
    out = {}
    root = ET.parse(xml_path).getroot()
    for tc in root.iter("testcase"):
        name = tc.get("name")
        fail = tc.find("failure")
        err = tc.find("error")
        if tc.find("skipped") is not None:
            out[name] = "skip"
        elif fail is not None or err is not None:
            node = fail if fail is not None else err
            out[name] = ((node.get("message") or "") + "\n" + (node.text or "")).strip()
        else:
            out[name] = None
    return out


def run_cocotb(case: str, export, test_module: str, *, bench: dict | None = None,
               test_filter: str | None = None, seed: int = 1) -> CocotbResult:
    """Build (or reuse) and run one case.

    ``export(path) -> dict``: writes the design's Verilog (module ``top``) to ``path`` and
    returns :func:`.verilog.export_top`'s info; ``test_module``: the cocotb module (e.g.
    ``"evcollide.sim.tb_pipeline"``); ``bench``: options for the tests (JSON in
    ``EVCOLLIDE_TB``); ``test_filter``: a regular expression selecting tests by name.
    Raises ToolchainError when the build fails.
    """
    activate()
    waves = waves_requested()
    d = build_root() / "cocotb" / (case + ("-waves" if waves else ""))
    d.mkdir(parents=True, exist_ok=True)
    # One run of a case at a time (pytest-xdist workers, ``evcollide bench``): the build and
    # the results live in the case's folder.
    with open(d.parent / f"{d.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return _run_locked(d, runner_args=(case, export, test_module, bench, test_filter,
                                           seed, waves))


def _run_locked(d: Path, runner_args) -> CocotbResult:
    case, export, test_module, bench, test_filter, seed, waves = runner_args
    from cocotb_tools.runner import get_runner
    stage = d / "export"
    stage.mkdir(exist_ok=True)
    info = export(stage / "top.v")
    text = (stage / "top.v").read_text()
    args = list(BUILD_ARGS)
    key = content_hash(text, " ".join(args), str(waves), _versions())
    bdir = d / "sim_build"
    stamp = bdir / "evcollide.stamp"
    res = CocotbResult(build_dir=bdir)
    runner = get_runner("verilator")
    if not (stamp.exists() and stamp.read_text() == key):
        fresh_dir(bdir)
        src = bdir / "top.v"
        src.write_text(text)
        log = bdir / "build.log"
        try:
            runner.build(sources=[src], hdl_toplevel=info["module"], build_dir=bdir,
                         always=True, waves=waves, build_args=args, log_file=log)
        except (SystemExit, Exception) as e:  # the runner raises SystemExit on make errors
            tail = log.read_text()[-3000:] if log.exists() else ""
            raise ToolchainError(f"cocotb build of {case} failed ({e!r}):\n{tail}") from None
        stamp.write_text(key)
        res.built = True
    env = {"EVCOLLIDE_TB": json.dumps(bench or {}), "COCOTB_REDUCED_LOG_FMT": "1"}
    log = d / "sim.log"
    results = d / "results.xml"
    if results.exists():
        results.unlink()
    try:
        runner.test(test_module=test_module, hdl_toplevel=info["module"], build_dir=bdir,
                    hdl_toplevel_lang="verilog",
                    test_dir=d, extra_env=env, waves=waves, test_filter=test_filter,
                    seed=seed, results_xml=str(results), log_file=log)
    except (SystemExit, Exception) as e:
        if not results.exists():
            tail = log.read_text()[-3000:] if log.exists() else ""
            raise ToolchainError(f"cocotb run of {case} crashed ({e!r}):\n{tail}") from None
    res.tests = _results(results)
    res.log = log
    return res


_VERSIONS: list[str] = []


def _versions() -> str:
    if not _VERSIONS:
        import cocotb
        from .fastsim import _verilator_version
        _VERSIONS.append(f"cocotb {cocotb.__version__}; {_verilator_version()}; "
                         f"{os.environ.get('CXX', 'c++')}")
    return _VERSIONS[0]


def _top(config: dict, small_blocks: bool = False):
    """Export of the top level of ``config``; ``small_blocks``: bank blocks of 64 cells (8 bits
    of the cell) and 128 cells (the rest), so a small frame spans several blocks of two lanes
    and the block multiplexers are exercised."""
    def export(path):
        from evcollide.hdl.layouts import layouts

        from .stimulus import spec_config
        from .verilog import export_top
        cfg = spec_config(config)
        args = {}
        if small_blocks:
            args["lanes"] = ((64, 8), (128, layouts(cfg).cell_bits - 8))
        return export_top(cfg, path, **args)
    return export


def _warp(config: dict):
    def export(path):
        from evcollide.golden.config import PipelineConfig
        from evcollide.hdl.warp_unit import WarpUnit

        from .verilog import export_block
        return export_block(WarpUnit(PipelineConfig(**config)), path)
    return export


#: The cocotb cases of the test suite: name -> (export, test module, bench options, test
#: filter). Few builds (each costs 30-60 s of Verilator and C++), many stimulus cases each.
#: ``recordings`` / ``scene`` options of davis240 are filled in by the pytest case.
_SMALL = {"width": 16, "height": 12, "window_us": 2000}
_BINNED = {"width": 32, "height": 24, "binning": 2, "window_us": 4000,
           "morphology": "close_open", "support": 1, "time_bits": 9, "count_bits": 3}
_WARP = {"width": 31, "height": 23, "binning": 2, "window_us": 2000}
_D240 = {"preset": "davis240", "morphology": "close_open", "support": 1}
#: The default profile's hardware at davis240's frame, as `evcollide build` elaborates it.
_D240_DEFAULT = {"profile": "default", "frame": [240, 180]}
#: The modes profile's hardware on a small frame: per-window lengths (800 to 2000 us),
#: per-window ranks of the opening's rank erosion, after the support filter, and per-window
#: time tests (sides, significance floor, view clip; CoeffPlan draws them).
_MODES = {"width": 16, "height": 12, "window_us": 2000, "window_min_us": 800,
          "morphology": "open", "erode_rank": 8, "per_window_rank": True, "support": 1,
          "per_window_test": True, "floor_z": 1.0}
#: The same with the edge reference (session 18): each set also draws its displacement
#: lines (strips that leave, tilted along their borders, or none).
_EDGE = {**_MODES, "edge_ref": True}
COCOTB_CASES = {
    # ego-motion modes: each window's length, erosion rank and time test from its set
    "top_16x12_modes": (_top(_MODES), "evcollide.sim.tb_pipeline", {"config": _MODES},
                        r".*test_random.*"),
    # the same with the edge reference's lines in every set
    "top_16x12_edge": (_top(_EDGE), "evcollide.sim.tb_pipeline", {"config": _EDGE},
                       r".*test_random.*"),
    # every stimulus, every pacing, on a 16 x 12 frame (one 4x4 opening)
    "top_16x12_open": (_top(_SMALL), "evcollide.sim.tb_pipeline",
                       {"config": _SMALL, "scene_windows": 8, "scene_pixels": False},
                       r"^(?!.*test_recordings).*$"),
    # binned 2x2, the `still` profile's chain (support filter, closing, opening), other widths
    # (T = 9, C = 3: saturation at 7),
    # bank blocks of 64 and 128 cells in two lanes (block multiplexers)
    "top_32x24_bin2_close_open": (_top(_BINNED, small_blocks=True),
                                  "evcollide.sim.tb_pipeline",
                                  {"config": _BINNED, "scene_windows": 3},
                                  r"^(?!.*test_recordings).*$"),
    # the davis240 preset at full frame with the `still` profile's chain: a synthetic scene and
    # windows of real recordings
    "top_davis240": (_top(_D240), "evcollide.sim.tb_pipeline",
                     {"config": _D240, "scene": "dynamic_3", "scene_windows": 2,
                      "recording_windows": 1},
                     r"(test_scene/idle=(none/backpressure=none|random/backpressure=random)"
                     r"|test_recordings/idle=cycle/backpressure=random)$"),
    # the default profile at davis240's full frame (RK4 warp from the window start, per-window
    # lengths and ranks, support filter, rank-erosion opening): a scene under rotation with the
    # sets its gyro gives (20 ms rotating windows) and windows of real recordings in the still
    # mode (50 ms)
    "top_davis240_default": (_top(_D240_DEFAULT), "evcollide.sim.tb_pipeline",
                             {"config": _D240_DEFAULT, "profile": "default",
                              "scene": "dynamic_3", "scene_us": 40_000,
                              "scene_modes": ["rotating"], "recording_windows": 1},
                             r"(test_scene/idle=(none/backpressure=none|random/backpressure"
                             r"=random)|test_recordings/idle=cycle/backpressure=random)$"),
    # the WarpUnit alone: coefficients over their whole formats, binned frame with remainder
    "warp_31x23_bin2": (_warp(_WARP), "evcollide.sim.tb_warp", {"config": _WARP}, None),
}
