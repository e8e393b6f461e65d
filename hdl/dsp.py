"""Registered products: ``a * b`` one clock later, portable or as an ECP5 MULT18X18D.

:func:`registered_product` is the one place a pipeline stage multiplies two signals. With
``primitive="fabric"`` it is ``a * b`` into a flip-flop register (Yosys maps the multiply to a
combinational MULT18X18D, so the path is register -> route -> 3.9 ns multiplier -> route ->
register: in the full ULX3S top those two routes made the WarpUnit's products and the Scanner's
threshold product the critical paths). With ``primitive="mult18x18d"`` (the board tops) the
product is a ``MULT18X18D`` instance whose own output register (``REG_OUTPUT_CLK = CLK0``) is the
stage register: no route follows the multiplier. Same value, same latency either way; the
tests simulate the instance with a behavioural model (:class:`.testbench.MULT18X18DModel`).

Operands must fit the DSP: at most 18 bits as signed values (unsigned ones at most 17). The
output register is free-running (clock enable high, no reset): the stage that uses it must
treat its product as data, qualified by a valid flag of its own.
"""

from __future__ import annotations

from amaranth.hdl import ClockSignal, Const, Instance, Signal, signed

from .checks import reject

__all__ = ["MULT_PRIMITIVES", "DSP_OPERAND_BITS", "check_mult_primitive", "registered_product",
           "product_of_register"]

#: How a product is built: ``"fabric"`` (portable, simulates) or ``"mult18x18d"`` (ECP5).
MULT_PRIMITIVES = ("fabric", "mult18x18d")
#: Widest operand (as a signed value) one MULT18X18D takes.
DSP_OPERAND_BITS = 18


def check_mult_primitive(owner, primitive: str) -> str:
    """``primitive`` if it is one of :data:`MULT_PRIMITIVES`, else ValueError naming ``owner``."""
    if primitive not in MULT_PRIMITIVES:
        raise reject(owner, ValueError(f"{type(owner).__name__} mult_primitive must be one of "
                                       f"{', '.join(MULT_PRIMITIVES)}, not {primitive!r}"))
    return primitive


def _operand_bits(v) -> int:
    return len(v) + (0 if v.shape().signed else 1)


def _mult18x18d(m, name: str, a, b, p, *, a_enable=None) -> None:
    """``p`` (``signed(36)``) <= ``a * b``, in one MULT18X18D with only its output register in
    use; the operands are extended to 18 bits and multiplied as signed values. With
    ``a_enable`` the DSP instead registers A (its input register, loaded where ``a_enable`` is
    high) and ``p`` is the combinational product of that register and ``b``."""
    a18 = Signal(signed(18), name=f"{name}_a")
    b18 = Signal(signed(18), name=f"{name}_b")
    m.d.comb += [a18.eq(a), b18.eq(b)]
    ports = {}
    for k in range(18):
        ports[f"i_A{k}"] = a18[k]
        ports[f"i_B{k}"] = b18[k]
    for k in range(36):
        ports[f"o_P{k}"] = p[k]
    # CLK1..3, CE1..3, RST1..3, C and the cascade inputs (SRIA/SRIB: no fabric route reaches
    # them) are left open: only CLK0 / CE0 / RST0 are used.
    # nextpnr times a DSP with one input registered as if neither were ("unsupported mixed
    # input register modes"), so with a_enable both A and B are registered (B is a constant).
    regs = (dict(p_REG_INPUTA_CLK="CLK0", p_REG_INPUTA_CE="CE0", p_REG_INPUTA_RST="RST0",
                 p_REG_INPUTB_CLK="CLK0", p_REG_INPUTB_CE="CE0", p_REG_INPUTB_RST="RST0",
                 p_REG_OUTPUT_CLK="NONE") if a_enable is not None else
            dict(p_REG_INPUTA_CLK="NONE", p_REG_INPUTB_CLK="NONE", p_REG_OUTPUT_CLK="CLK0",
                 p_REG_OUTPUT_CE="CE0", p_REG_OUTPUT_RST="RST0"))
    m.submodules[name] = Instance(
        "MULT18X18D", **regs,
        p_REG_INPUTC_CLK="NONE",
        p_REG_PIPELINE_CLK="NONE", p_GSR="DISABLED", p_RESETMODE="SYNC",
        p_MULT_BYPASS="DISABLED", p_SOURCEB_MODE="B_SHIFT", p_CAS_MATCH_REG="FALSE",
        p_CLK0_DIV="ENABLED", p_CLK1_DIV="ENABLED", p_CLK2_DIV="ENABLED",
        p_CLK3_DIV="ENABLED", p_HIGHSPEED_CLK="NONE",
        i_CLK0=ClockSignal(), i_CE0=1 if a_enable is None else a_enable, i_RST0=0,
        i_SIGNEDA=1, i_SIGNEDB=1, i_SOURCEA=0, i_SOURCEB=0, **ports)


def _dsp_product(m, name: str, a, b, *, a_enable=None):
    """The ``signed(36)`` output of one MULT18X18D for ``a`` and ``b`` (see
    :func:`_mult18x18d`); ValueError when an operand does not fit."""
    if max(_operand_bits(a), _operand_bits(b)) > DSP_OPERAND_BITS:
        raise ValueError(f"{name}: operands of {len(a)} and {len(b)} bits do not fit one "
                         f"MULT18X18D")
    p = Signal(signed(36), name=f"{name}_p")
    _mult18x18d(m, f"{name}_dsp", a, b, p, a_enable=a_enable)
    return p


def registered_product(m, name: str, a, b, shape, primitive: str = "fabric"):
    """A signal of ``shape`` holding ``a * b`` of the previous clock (see the module
    docstring). ``shape`` must hold the product exactly (it is extended or truncated from the
    DSP's 36 bits)."""
    r = Signal(shape, name=name, reset_less=True)
    if primitive == "mult18x18d":
        m.d.comb += r.eq(_dsp_product(m, name, a, b))
    else:
        m.d.sync += r.eq(a * b)
    return r


def product_of_register(m, name: str, a_reg, a_next, a_enable, b, shape,
                        primitive: str = "fabric"):
    """``a_reg * b`` as a combinational signal of ``shape``, where the caller's register
    ``a_reg`` is loaded with ``a_next`` exactly where ``a_enable`` is high. ``b`` is a
    constant, or a signal sampled with ``a_next`` (where ``a_enable`` is high: the product is
    of the two values loaded together). With ``primitive="mult18x18d"`` the DSP's own input
    registers hold a copy of ``a_reg`` and ``b`` (loaded with the same enable), so the
    multiplier follows a register inside the DSP, not a route from the fabric; ``"fabric"``
    multiplies ``a_reg`` itself (and a register of ``b``)."""
    r = Signal(shape, name=name)
    if primitive == "mult18x18d":
        m.d.comb += r.eq(_dsp_product(m, name, a_next, b, a_enable=a_enable))
    elif isinstance(b, Const):
        m.d.comb += r.eq(a_reg * b)
    else:
        b_reg = Signal(b.shape(), name=f"{name}_b_reg")
        with m.If(a_enable):
            m.d.sync += b_reg.eq(b)
        m.d.comb += r.eq(a_reg * b_reg)
    return r
