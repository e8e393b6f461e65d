"""Verilog export of the EventPipeline, with a description of its ports.

:func:`export_verilog` elaborates :class:`EventPipeline` for a :class:`PipelineConfig` (or a preset
name: ``davis240``, ``davis346``, ``hd_bin4``, ``hd``) and writes it through
``amaranth.back.verilog`` (Amaranth's builtin Yosys unless ``AMARANTH_USE_YOSYS`` says
otherwise). The module is named ``evcollide_<config.name>`` unless ``name`` is given; one clock
``clk`` (rising edge) and a synchronous active-high ``rst``.

Ports (``__`` joins a stream member's path; widths per configuration, see :func:`port_map`):

============================ ===== ================================================================
port                         dir   meaning
============================ ===== ================================================================
``i_stream__payload``        in    ``Layouts.event_in``: kind (0 event, 1 tick), x, y, p, t
``i_stream__valid``          in    payload valid
``i_stream__ready``          out   taken on a clock with valid & ready (absent in ``drop`` mode:
                                   the input is always ready)
``i_coeff__payload``         in    ``Layouts.coeffs``: a, b, c, d, p, q, thr_fx (signed)
``i_coeff__valid/__ready``   in/out one set per window, in window order
``o_stream__payload``        out   ``Layouts.mask_word``: kind (4 bits), data (``word_bits``)
``o_stream__valid/__ready``  out/in one word per transfer
``score``                    in    ScoreMode (0 time, 1 count, 2 time_and_count, 3 time_or_count)
``count_min``                in    count test minimum (C bits)
``coeff_wait``               out   an item waits for its window's coefficients
``clk``, ``rst``             in    clock, synchronous reset
============================ ===== ================================================================

Command: ``python -m evcollide.hdl.export <preset> <out.v>`` writes the file and prints the
port map.
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

from amaranth.back import verilog
from amaranth.hdl import Const, Shape, Value
from amaranth.lib import data, wiring

from evcollide.golden.config import PRESETS, PipelineConfig

from .checks import reject
from .pipeline import EventPipeline

__all__ = ["resolve_config", "port_map", "component_ports", "write_component",
           "export_verilog"]


def resolve_config(config_or_preset) -> PipelineConfig:
    """A PipelineConfig, or the preset of that name; ValueError otherwise."""
    if isinstance(config_or_preset, PipelineConfig):
        return config_or_preset
    if isinstance(config_or_preset, str):
        if config_or_preset not in PRESETS:
            raise ValueError(f"preset must be one of {', '.join(PRESETS)}, "
                             f"not {config_or_preset!r}")
        return PipelineConfig.preset(config_or_preset)
    raise ValueError(f"config must be a PipelineConfig or a preset name, "
                     f"not {config_or_preset!r}")


def _fields(shape, base: int = 0, prefix: str = "") -> list[tuple[str, int, int]]:
    """``(field path, lsb, width)`` of every leaf of a (nested) struct layout."""
    if isinstance(shape, data.StructLayout):
        out = []
        for name, f in shape:
            out += _fields(f.shape, base + f.offset, f"{prefix}{name}.")
        return out
    if isinstance(shape, data.UnionLayout):
        out = []
        for name, f in shape:
            out += _fields(f.shape, base, f"{prefix}{name}.")
        return out
    return [(prefix[:-1], base, Shape.cast(shape).width)]


def port_map(pipeline, **pipeline_args) -> list[dict]:
    """Every port of ``pipeline`` (an :class:`EventPipeline`, or a config / preset name with
    ``pipeline_args`` to build one), as :func:`component_ports` lists them."""
    if not isinstance(pipeline, EventPipeline):
        pipeline = EventPipeline(resolve_config(pipeline), **pipeline_args)
        reject(pipeline, None)  # only its signature is read: never elaborated, on purpose
    return component_ports(pipeline)


def component_ports(component) -> list[dict]:
    """Every port of a ``wiring.Component``: ``name``, ``dir`` (``in``/``out``), ``width`` and,
    for struct payloads, ``fields`` as ``(path, lsb, width)``; plus ``clk`` and ``rst``."""
    out = []
    for path, member, value in component.signature.flatten(component):
        if isinstance(value, Const):
            continue  # a constant member (an always-ready stream's ready) is not a port
        shape = member.shape
        entry = {"name": "__".join(map(str, path)),
                 "dir": "in" if member.flow == wiring.In else "out",
                 "width": Shape.cast(shape).width}
        if isinstance(shape, data.Layout):
            entry["fields"] = _fields(shape)
        out.append(entry)
    out.append({"name": "clk", "dir": "in", "width": 1})
    out.append({"name": "rst", "dir": "in", "width": 1})
    return out


@contextlib.contextmanager
def _builtin_yosys():
    old = os.environ.get("AMARANTH_USE_YOSYS")
    if old is None:
        os.environ["AMARANTH_USE_YOSYS"] = "builtin"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("AMARANTH_USE_YOSYS", None)


def write_component(component, path, name: str) -> dict:
    """Write ``component`` (a ``wiring.Component``) as Verilog module ``name`` to ``path``;
    returns ``{"module", "path", "ports": component_ports(component)}``.

    The ports are given explicitly, in signature order, without the constant members: with
    ``overflow="drop"`` the pipeline's input stream's ``ready`` is the constant 1, and letting
    verilog.convert collect a Component's ports itself fails on it (TypeError: not a Signal).
    ``clk`` and ``rst`` are added by the conversion (the sync domain)."""
    signals = [Value.cast(value) for _, _, value in component.signature.flatten(component)
               if not isinstance(value, Const)]
    with _builtin_yosys():
        text = verilog.convert(component, name=name, ports=signals, strip_internal_attrs=True)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return {"module": name, "path": str(p), "ports": component_ports(component)}


def export_verilog(config_or_preset, path, *, name: str | None = None, **pipeline_args) -> dict:
    """Write the EventPipeline of ``config_or_preset`` to ``path`` as Verilog.

    ``pipeline_args`` go to :class:`EventPipeline` (``overflow``: ``stall`` or ``drop``, where
    the module has no ``i_stream__ready`` port; ``input_fifo_depth``, ``lanes``,
    ``t_bits``). Returns ``{"module": name, "path": str, "ports": port_map(...),
    "config": the PipelineConfig}``.
    """
    cfg = resolve_config(config_or_preset)
    module = name or f"evcollide_{cfg.name}"
    info = write_component(EventPipeline(cfg, **pipeline_args), path, module)
    info["config"] = cfg
    return info


def _main(argv=None) -> int:  # pragma: no cover - command line
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m evcollide.hdl.export <preset> <out.v>", file=sys.stderr)
        return 2
    info = export_verilog(argv[0], argv[1])
    print(f"module {info['module']} -> {info['path']}")
    for port in info["ports"]:
        print(f"  {port['dir']:3} {port['width']:4}  {port['name']}")
        for fname, lsb, w in port.get("fields", ()):
            print(f"              [{lsb + w - 1}:{lsb}] {fname}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_main())
