"""ULX3S (LFE5U-85F) board top: PLL, sensor word input on the GPIO header, USB UART, LEDs.

:class:`ULX3SBoardTop` wraps :class:`~evcollide.hdl.board.core.BoardCore`:

* ``sync`` (the pipeline clock): an ECP5 ``EHXPLLL`` from the on-board 25 MHz oscillator
  (``clk25``, ball G2): VCO = 25 MHz * CLKFB_DIV 4 * CLKOP_DIV 6 = 600 MHz (inside the
  400..800 MHz range), CLKOP = 600 / 6 = 100 MHz, feedback from CLKOP. nextpnr derives its
  :data:`PLL_HZ` constraint from the 25 MHz input's. Reset held (asynchronously asserted,
  synchronously released) until the PLL locks.
* ``word``: the sensor's word clock, on GP0 (ball B11, a primary clock input PCLKT0_0),
  constrained to :data:`WORD_CLOCK_HZ` (50 MHz); its reset is released a few word clocks after
  the PLL locks (ResetSynchronizer in the word domain).
* the EVT 3.0 word: ``data[15:0]`` on GP1..GP8 / GN1..GN8, ``valid`` on GN0, sampled on the
  word clock's rising edge (registered in BoardCore); see :data:`SENSOR_PINS`, the wiring
  table in constraints/ulx3s_sensor.csv and docs/board.md.
* the host link: the FT231X USB UART (``uart`` resource: FPGA rx M1, tx L4) at
  ``baud`` (default 3 Mbaud, the FT231X's maximum; divisor ``round(100 MHz / baud)`` = 33).
* LEDs 0..7: BoardCore's status LEDs.
"""

from __future__ import annotations

from amaranth.build import Attrs, Clock, Pins, Resource, Subsignal
from amaranth.hdl import ClockDomain, ClockSignal, Elaboratable, Instance, Module, Signal
from amaranth.lib import io
from amaranth.lib.cdc import ResetSynchronizer

from evcollide.golden.config import PipelineConfig

from ..uart import divisor_for
from .core import BoardCore

__all__ = ["PLL_HZ", "WORD_CLOCK_HZ", "SENSOR_PINS", "sensor_resource", "ULX3SBoardTop",
           "pll_params", "wiring_table", "WIRING_COLUMNS"]

#: The pipeline clock the PLL makes from the 25 MHz oscillator.
PLL_HZ = 100e6
#: The word clock constraint of the sensor input (the largest word rate the board promises).
WORD_CLOCK_HZ = 50e6

#: Sensor signal -> ULX3S GPIO connector pin (J1 header names GPn = "n+", GNn = "n-").
SENSOR_PINS = {
    "clk": "0+",
    "valid": "0-",
    **{f"data{k}": f"{1 + k // 2}{'+' if k % 2 == 0 else '-'}" for k in range(16)},
}


#: Columns of the wiring table (constraints/ulx3s_sensor.csv).
WIRING_COLUMNS = ("signal", "direction", "header_pin", "ball", "bank", "io_type", "note")

# LFE5U-85F CABGA381 I/O banks of the balls used (Lattice pinout), for the wiring table
_BANK = {**{b: "0" for b in "A6 A7 A8 A9 A10 A11 B6 B8 B9 B10 B11 C6 C7 C8 C10 C11".split()},
         **{b: "7" for b in "A4 A5".split()}}


def wiring_table() -> list[dict]:
    """One row per sensor signal: the GPIO header pin (ULX3S silkscreen GPn / GNn), the FPGA
    ball (amaranth-boards' connector map), its bank and I/O standard."""
    from amaranth_boards.ulx3s import ULX3S_85F_Platform
    conn = {}
    for c in ULX3S_85F_Platform.connectors:
        if c.name == "gpio" and c.number == 0:
            conn = dict(c.mapping)
    notes = {"clk": "word clock, rising edge; PCLKT0_0 (primary clock input), <= 50 MHz",
             "valid": "word valid, sampled on the word clock's rising edge"}
    rows = []
    for sig, pin in SENSOR_PINS.items():
        ball = conn[pin]
        label = ("GP" if pin.endswith("+") else "GN") + pin[:-1]
        rows.append({"signal": sig, "direction": "in", "header_pin": label, "ball": ball,
                     "bank": _BANK.get(ball, "?"), "io_type": "LVCMOS33",
                     "note": notes.get(sig, f"EVT 3.0 word bit {sig[4:]}" if
                                       sig.startswith("data") else "")})
    return rows


def sensor_resource() -> Resource:
    """The ``evt3_sensor`` resource on connector ``gpio 0`` (LVCMOS33 inputs)."""
    data = " ".join(SENSOR_PINS[f"data{k}"] for k in range(16))
    return Resource(
        "evt3_sensor", 0,
        Subsignal("clk", Pins(SENSOR_PINS["clk"], dir="i", conn=("gpio", 0)),
                  Clock(WORD_CLOCK_HZ)),
        Subsignal("valid", Pins(SENSOR_PINS["valid"], dir="i", conn=("gpio", 0))),
        Subsignal("data", Pins(data, dir="i", conn=("gpio", 0))),
        Attrs(IO_TYPE="LVCMOS33"),
    )


def pll_params(clk_in_hz: float = 25e6, clk_out_hz: float = PLL_HZ) -> dict:
    """EHXPLLL parameters for ``clk_out = clk_in * CLKFB_DIV / CLKI_DIV`` with the VCO
    (``clk_out * CLKOP_DIV``) in 400..800 MHz, nearest 600 MHz; ValueError when no integer
    setting is exact."""
    for clki in range(1, 129):
        for fb in range(1, 81):
            if abs(clk_in_hz * fb / clki - clk_out_hz) > 1e-3:
                continue
            ops = [op for op in range(1, 129) if 400e6 <= clk_out_hz * op <= 800e6]
            if ops:
                # the VCO nearest the middle of its range
                op = min(ops, key=lambda d: abs(clk_out_hz * d - 600e6))
                return {"CLKI_DIV": clki, "CLKFB_DIV": fb, "CLKOP_DIV": op,
                        "CLKOP_CPHASE": op - 1, "VCO_HZ": clk_out_hz * op}
    raise ValueError(f"no EHXPLLL setting makes {clk_out_hz} Hz from {clk_in_hz} Hz exactly")


class ULX3SBoardTop(Elaboratable):
    """The bitstream's top level (see the module docstring).

    Parameters: ``config``; ``baud`` (default 3 Mbaud); ``core_kwargs`` passed to BoardCore
    (``word_fifo_depth``, ``lanes``, ...).
    """

    def __init__(self, config: PipelineConfig, *, baud: int = 3_000_000, **core_kwargs):
        if not isinstance(config, PipelineConfig):
            raise TypeError(f"ULX3SBoardTop config must be a PipelineConfig, not {config!r}")
        self.config = config
        self.baud = int(baud)
        self.pll = pll_params()
        self.divisor = divisor_for(PLL_HZ, self.baud)
        # The banks as DP16KD instances with their output registers (hdl/bank.py): the
        # EBR's clock-to-output drops from 5.8 ns to about 1 ns at the same latency.
        core_kwargs.setdefault("bank_primitive", "dp16kd")
        # Every product as a MULT18X18D using one of its own registers (hdl/dsp.py): no
        # fabric route between a register and a multiplier on both sides.
        core_kwargs.setdefault("mult_primitive", "mult18x18d")
        self.core = BoardCore(config, divisor=self.divisor, **core_kwargs)

    def elaborate(self, platform):
        m = Module()
        m.submodules.clk25 = clk25 = io.Buffer("i", platform.request("clk25", 0, dir="-"))
        # The PLL drives the domain's clock net itself. Its constraint is the one nextpnr derives
        # from the 25 MHz input constraint through the PLL ratio ("Derived frequency constraint
        # of 100.0 MHz for net clk"): an explicit FREQUENCY NET would name a net that synthesis
        # renames.
        m.domains.sync = cd_sync = ClockDomain("sync")
        pll_clk = cd_sync.clk
        locked = Signal()
        p = self.pll
        m.submodules.pll = Instance(
            "EHXPLLL",
            a_FREQUENCY_PIN_CLKI="25", a_FREQUENCY_PIN_CLKOP=f"{PLL_HZ / 1e6:g}",
            a_ICP_CURRENT="12", a_LPF_RESISTOR="8", a_MFG_ENABLE_FILTEROPAMP="1",
            a_MFG_GMCREF_SEL="2",
            p_PLLRST_ENA="DISABLED", p_INTFB_WAKE="DISABLED", p_STDBY_ENABLE="DISABLED",
            p_DPHASE_SOURCE="DISABLED", p_OUTDIVIDER_MUXA="DIVA", p_OUTDIVIDER_MUXB="DIVB",
            p_OUTDIVIDER_MUXC="DIVC", p_OUTDIVIDER_MUXD="DIVD",
            p_CLKI_DIV=p["CLKI_DIV"], p_CLKFB_DIV=p["CLKFB_DIV"],
            p_CLKOP_ENABLE="ENABLED", p_CLKOP_DIV=p["CLKOP_DIV"],
            p_CLKOP_CPHASE=p["CLKOP_CPHASE"], p_CLKOP_FPHASE=0, p_FEEDBK_PATH="CLKOP",
            i_RST=0, i_STDBY=0, i_CLKI=clk25.i, i_CLKFB=pll_clk, o_CLKOP=pll_clk,
            i_PHASESEL0=0, i_PHASESEL1=0, i_PHASEDIR=1, i_PHASESTEP=1, i_PHASELOADREG=1,
            i_PLLWAKESYNC=0, i_ENCLKOP=0, o_LOCK=locked,
        )
        m.submodules.rst_sync = ResetSynchronizer(~locked, domain="sync")

        platform.add_resources([sensor_resource()])
        sensor = platform.request("evt3_sensor", 0, dir="-")
        m.submodules.word_clk = word_clk = io.Buffer("i", sensor.clk)
        m.submodules.word_valid = word_valid = io.Buffer("i", sensor.valid)
        m.submodules.word_data = word_data = io.Buffer("i", sensor.data)
        m.domains.word = ClockDomain("word")
        m.d.comb += ClockSignal("word").eq(word_clk.i)
        m.submodules.rst_word = ResetSynchronizer(~locked, domain="word")

        uart = platform.request("uart", 0, dir="-")
        m.submodules.uart_rx = uart_rx = io.Buffer("i", uart.rx)
        m.submodules.uart_tx = uart_tx = io.Buffer("o", uart.tx)
        m.submodules.core = core = self.core
        m.d.comb += [core.word_data.eq(word_data.i), core.word_valid.eq(word_valid.i),
                     core.uart_rx.eq(uart_rx.i), uart_tx.o.eq(core.uart_tx)]
        for n in range(8):
            m.submodules[f"led{n}"] = led = io.Buffer("o", platform.request("led", n, dir="-"))
            m.d.comb += led.o.eq(core.leds[n])
        return m
