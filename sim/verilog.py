"""Verilog of the designs under simulation: the top level, blocks, and the probed top level.

* :func:`export_top`: :class:`~evcollide.hdl.pipeline.EventPipeline` through
  :func:`evcollide.hdl.export.export_verilog`, the same text ``evcollide verilog`` writes (module
  ``top``); with ``probes=True`` the :class:`ProbedPipeline` wrapper instead.
* :func:`export_block`: any ``wiring.Component`` (WarpUnit, MorphologyChain, ...) the same way
  (builtin Yosys, internal attributes stripped).
* :class:`ProbedPipeline`: the EventPipeline unchanged, plus read-only observation ports on
  the Scanner's side of the scan port. The RTL has no readback of the accumulator banks, so
  the fast simulation takes the count / time-sum images and the score mask (the bits before
  morphology) from what the Scanner itself reads and decides:

  - ``probe_cell_valid`` / ``probe_cell`` (``Layouts.cell``: count, tsum) / ``probe_addr``:
    the scan port's ``data`` on the clock it returns, with its address. By the ScanPort
    contract a read's data returns :data:`~evcollide.hdl.bank.BANK_LATENCY` clocks after the
    read and the Scanner clears each cell it read one clock later (``clear``, ``clear_addr``),
    so ``clear`` / ``clear_addr`` delayed by ``BANK_LATENCY - 1`` (:data:`CLEAR_LAG` = 1) mark
    the data. One per pixel of every non-empty window, raster order; the fast harness checks
    that the addresses come in that order.
  - ``probe_bit_valid`` / ``probe_bit``: the Scanner's ``o_stream`` transfers (its score bits,
    raster order, ``pixels`` per non-empty window).

  The probes only read signals, so the pipeline behaves exactly as the exported top level
  (the cocotb tests run on the plain export; the fast path compares its masks and status to
  the golden model on every window as well).

* Bank geometry (:data:`GEOMETRIES`): ``board`` elaborates the accumulator banks as the board
  does (``PipelineConfig.memory()['ebr_lanes']``: 1024- to 16384-deep blocks, 57 blocks per
  bank at davis240, 489 at 600 x 476); ``sim`` (:func:`sim_lanes`) gives each bank one memory
  of the whole cell width and ``2**ceil(log2(pixels))`` depth (the memory itself is exactly
  ``pixels`` deep). Everything else is the same elaboration, and the Bank's contract (read
  latency, write latency, the clocks a cell is written and read) does not depend on the block
  structure; only the block decode and the lane multiplexer differ. A Verilator model
  evaluates every block's read port, output registers and write enable on every clock, so the
  board geometry costs about 5 ns per block per clock (4.7 us a clock at 600 x 476) and the
  ``sim`` one nearly nothing.
* :func:`strip_zero_memory_init`: Amaranth writes an ``initial`` block assigning every word of
  every memory, zeros included (285,600 lines per bank at 600 x 476); the fast build removes
  the all-zero ones and has Verilator set every uninitialised variable to zero
  (``--x-initial 0``), which is the same initial state in a fraction of the build time.
"""

from __future__ import annotations

import re

from amaranth.hdl import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import Out

from evcollide.golden.config import PipelineConfig
from evcollide.hdl.bank import BANK_LATENCY
from evcollide.hdl.export import export_verilog, port_map, write_component
from evcollide.hdl.layouts import layouts
from evcollide.hdl.pipeline import EventPipeline

__all__ = ["TOP_NAME", "CLEAR_LAG", "GEOMETRIES", "ProbedPipeline", "export_top",
           "export_block", "sim_lanes", "geometry_lanes", "strip_zero_memory_init"]

#: Bank geometries of a simulation build (see the module docstring).
GEOMETRIES = ("sim", "board")

#: Clocks from a scan read to the clear of that cell (the ScanPort contract, hdl.accumulator).
CLEAR_LAG = 1

#: Module name of every exported top level here (the Verilator prefix is ``Vtop`` anyway).
TOP_NAME = "top"


class ProbedPipeline(wiring.Component):
    """EventPipeline with scan probes (see the module docstring). Same parameters as
    :class:`EventPipeline`; members: the pipeline's, plus ``probe_cell_valid``, ``probe_cell``,
    ``probe_addr``, ``probe_bit_valid``, ``probe_bit`` (outputs)."""

    def __init__(self, config: PipelineConfig, **pipeline_args):
        self._top = EventPipeline(config, **pipeline_args)
        # Elaborated by hand in elaborate() (to reach its Scanner), never added as a submodule.
        self._top._MustUse__silence = True
        members = dict(self._top.signature.members)
        members.update({
            "probe_cell_valid": Out(1),
            "probe_cell": Out(self._top.layouts.cell),
            "probe_addr": Out(self._top.layouts.addr_bits),
            "probe_bit_valid": Out(1),
            "probe_bit": Out(1),
        })
        super().__init__(members)

    @property
    def pipeline(self) -> EventPipeline:
        return self._top

    def elaborate(self, platform):
        m = Module()
        top = self._top
        inner = top.elaborate(platform)
        m.submodules.pipeline = inner
        for name in ("i_stream", "i_coeff"):
            wiring.connect(m, wiring.flipped(getattr(self, name)), getattr(top, name))
        wiring.connect(m, top.o_stream, wiring.flipped(self.o_stream))
        m.d.comb += [top.score.eq(self.score), top.count_min.eq(self.count_min),
                     self.coeff_wait.eq(top.coeff_wait)]
        scanner = inner.submodules.scanner
        sp = scanner.scan
        valid, addr = sp.clear, sp.clear_addr
        for n in range(BANK_LATENCY - CLEAR_LAG):
            v = Signal(name=f"probe_clear{n}")
            a = Signal(len(sp.clear_addr), name=f"probe_clear_addr{n}")
            m.d.sync += [v.eq(valid), a.eq(addr)]
            valid, addr = v, a
        so = scanner.o_stream
        m.d.comb += [
            self.probe_cell_valid.eq(valid),
            self.probe_addr.eq(addr),
            self.probe_cell.eq(sp.data),
            self.probe_bit_valid.eq(so.valid & so.ready),
            self.probe_bit.eq(so.payload),
        ]
        return m


def sim_lanes(config: PipelineConfig) -> tuple:
    """The ``sim`` bank geometry of ``config``: one lane of the whole cell width
    (``Layouts.cell_bits``) in one block of depth ``2**ceil(log2(pixels))``."""
    depth = 1 << max(0, (int(config.pixels) - 1).bit_length())
    return ((depth, int(layouts(config).cell_bits)),)


def geometry_lanes(config: PipelineConfig, geometry: str):
    """``lanes`` argument of EventPipeline for a geometry name: ``None`` (the board default)
    for ``board``, :func:`sim_lanes` for ``sim``; ValueError for anything else."""
    if geometry == "board":
        return None
    if geometry == "sim":
        return sim_lanes(config)
    raise ValueError(f"bank geometry must be one of {', '.join(GEOMETRIES)}, "
                     f"not {geometry!r}")


# One ``initial`` block of Yosys's write_verilog whose every statement assigns a zero constant
# to a memory word (``    name[index] = <width>'h0...;``); possessive, so a block holding any
# other statement does not match and is kept whole.
_ZERO_INIT = re.compile(r"^  initial begin\n(?:    [^\n\[=]+\[\d+\] = \d+'h0+;\n)++  end\n",
                        re.M)


def strip_zero_memory_init(text: str) -> tuple[str, int]:
    """``(text without the all-zero memory initial blocks, number of blocks removed)``.

    Only blocks made entirely of zero assignments to memory words are removed; any other
    ``initial`` block (a non-zero memory image, a register's init) is kept unchanged. The
    result has the initial state of the original only where uninitialised variables start at
    zero (Verilator's ``--x-initial 0``)."""
    out, n = _ZERO_INIT.subn("", text)
    return out, n


def export_block(component, path, name: str = TOP_NAME) -> dict:
    """Write ``component`` (a ``wiring.Component``) as Verilog module ``name`` to ``path``;
    returns ``{"module", "path", "ports"}`` (:func:`evcollide.hdl.export.write_component`)."""
    return write_component(component, path, name)


def export_top(config: PipelineConfig, path, *, probes: bool = False, **pipeline_args) -> dict:
    """Write the top level of ``config`` (module :data:`TOP_NAME`) to ``path``.

    ``pipeline_args`` go to EventPipeline (``overflow``, ``input_fifo_depth``, ``lanes``,
    ``t_bits``). ``probes=False``: exactly :func:`evcollide.hdl.export.export_verilog`'s text
    (every overflow mode); ``True``: the :class:`ProbedPipeline`. Returns ``{"module",
    "path", "ports"}``.
    """
    if not probes:
        info = export_verilog(config, path, name=TOP_NAME, **pipeline_args)
        return {"module": info["module"], "path": info["path"], "ports": info["ports"]}
    dut = ProbedPipeline(config, **pipeline_args)
    info = export_block(dut, path, TOP_NAME)
    info["ports"] = port_map(dut.pipeline)[:-2] + [
        p for p in info["ports"] if p["name"].startswith("probe_")] + info["ports"][-2:]
    return info
