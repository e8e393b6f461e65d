"""WarpUnit: per-event rotational warp to the window's reference time (its start, or its centre
for ``config.warp_origin_us = W // 2``), fully pipelined, one event a clock.

Golden twin: :class:`evcollide.golden.model.WarpUnit` (its docstring is the arithmetic; this
block implements exactly its spec path ``_integrate``). Per event, with ``Fp = coord_frac``,
``Fv = vel_frac``, ``Fg = g_frac`` and the coefficients of the event's window:

1. ``X0 = (x << Fp) - cx_fx``, ``Y0 = (y << Fp) - cy_fx``;
2. per integration stage ``j``, the velocity at the stage point: ``g = rshift_round(p*Y + q*X)``,
   ``vx = rshift_round(a + b*Y + g*X)``, ``vy = rshift_round(c + d*X + g*Y)`` (terms aligned by
   wiring shifts; the rounding constants are folded into the additive terms, which is the same
   integer);
3. stage points ``P = clamp(P0 - rshift_round(dt * sum w_i k_i, Fv - Fp + e), -L, L)``
   (RK2: one, RK3: two; Euler: none), small constant weights as shift-and-add;
4. ``x' = rshift_round((x << Fv) - dt * sum f_i k_i, Fv)``, likewise ``y'``; here ``dt`` is the
   warp time ``dt - warp_origin_us`` (signed when the origin is not 0);
5. in frame iff ``0 <= x' < acc_width * b`` and ``0 <= y' < acc_height * b``; out-of-frame
   events are dropped and counted; ``addr = (y' >> log2 b) * acc_width + (x' >> log2 b)``.

Every register is sized from ``config.warp_bounds()`` (the golden model's proof that the
values fit), plus one bit where a rounding constant is folded in.

Structure and timing:

- A free-running pipeline (no clock enable): an input register (``X0``, ``Y0``, the selected
  coefficients), then each velocity evaluation is 4 register stages (products; sums; ``g``
  products; velocity sums), each stage point 2 or 3 (weights, unless one weight alone: then
  ``dt * 3`` is an input field; ``dt`` multiply; subtract and round), the output 5 (weights;
  multiply; round; frame test and the address's pair sums; address); plus two stages after
  every product stage with an operand wider than a DSP (its partial products copied out of
  their DSPs into fabric registers, then merged: ``_MERGE_STAGES``) and one per stage-point
  clamp that can act. :func:`_plan` counts them (:attr:`latency`): davis240 RK3 34, RK4 (the
  default profile) 55.
- Credit flow control: the pipeline drains into an output FIFO of ``latency + 4`` entries and an
  item is taken only when pipeline plus FIFO hold fewer than that, so a stalled consumer never
  stalls the pipeline itself and throughput is one item a clock while ``o_stream`` keeps up.
- Only a small marker travels the pipeline for a window ``CLOSE``; its fields wait in a
  register (at most one ``CLOSE`` is in the pipeline, see below) and leave through a side FIFO
  together with the window's out-of-frame count (events the warp dropped plus the
  WindowClock's ``invalid``) and ``thr_fx`` (and, where the configuration has them, the
  window's ``erode_rank`` and time test fields from its coefficient set: ``record_test_names``;
  the edge reference's fields do not come here, see :class:`~.pipeline.EventPipeline`).

Coefficients (``i_coeff``, one :data:`Layouts.warp_coeffs` set per window, in window order):
two buffers. The host fills the free buffer while the other serves the running window; an item of
window k enters only once window k's set is loaded (else ``i_stream`` waits: explicit stall,
visible as ``coeff_wait``). A window's ``CLOSE`` switches new items to the other buffer, and
the old buffer is released when that ``CLOSE`` leaves the pipeline (every event of the window
is ahead of it); the next ``CLOSE`` cannot enter before, since it needs the released buffer for
the window after. Each window, empty ones included, consumes exactly one set.

Windows held (:attr:`WarpUnit.WINDOWS_HELD`): a window's set is taken into a buffer and its
CLOSE record leaves ``o_stream`` later; in between the window is in a buffer (while its CLOSE
is in the pipeline too) or, after the CLOSE left the pipeline, in the close FIFO
(:attr:`WarpUnit.CLOSE_FIFO_DEPTH` entries). So at most ``2 + CLOSE_FIFO_DEPTH`` windows are
held, and at most ``1 + CLOSE_FIFO_DEPTH`` while ``i_coeff`` is ready (a buffer is free).
"""

from __future__ import annotations

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from evcollide.golden.config import COEFF_NAMES, PipelineConfig
from evcollide.golden.model import WarpUnit as GoldenWarp

from .checks import reject
from .dsp import MULT_PRIMITIVES, check_mult_primitive, registered_product
from .layouts import ItemKind, layouts
from .streams import StreamFIFO, sat_add

__all__ = ["MULT_PRIMITIVES", "WarpUnit"]

def _shift_terms(v, c: int) -> list:
    """``v << b`` for each set bit ``b`` of ``abs(c)``, lowest first (``v`` itself for bit 0):
    the terms whose sum is ``v * abs(c)``."""
    mag = abs(c)
    return [v if b == 0 else v << b for b in range(mag.bit_length()) if mag >> b & 1]


def _const_mul(v, c: int):
    """``v * c`` for a small integer constant ``c`` as shifts and adds (no multiplier)."""
    if c == 0:
        return Const(0, 1)
    terms = _shift_terms(v, c)
    acc = terms[0]
    for term in terms[1:]:
        acc = acc + term
    return -acc if c < 0 else acc


def _sum_tree(values):
    """The sum of ``values`` as a balanced tree of two-input adders (depth ceil(log2 n))."""
    while len(values) > 1:
        values = [values[n] + values[n + 1] if n + 1 < len(values) else values[n]
                  for n in range(0, len(values), 2)]
    return values[0]


#: Widest signed operand of an ECP5 MULT18X18D, and where a wider operand is cut.
_DSP = 18
_CUT = 17
#: Stages a product with an operand wider than a DSP adds: its partial products' DSP outputs are
#: copied into fabric registers (the placer puts them between two DSPs that may sit 80 columns
#: apart, docs/board.md "Session 16"), then merged.
_MERGE_STAGES = 2
# The stage fields a reset clears; every other field is data, used only where ``valid`` is
# set, so its registers are reset-less: a reset fanned out to the warp's ~11k data flip-flops
# was a 14,851-sink net through the fabric, the full board top's congestion and critical path.
_CONTROL = ("valid", "close", "sel")


def _single_term(weights) -> tuple[int, int, int] | None:
    """``(i, mult, shift)`` when a stage point's weights have one non-zero term
    ``w_i = mult * 2**shift`` with ``mult`` in (1, 3) (RK2's, RK4's and RK3's first point);
    else None (a weighted sum needs its own stage)."""
    nz = [(i, w) for i, w in enumerate(weights) if w]
    if len(nz) != 1 or nz[0][1] <= 0:
        return None
    i, w = nz[0]
    sh = (w & -w).bit_length() - 1
    mult = w >> sh
    return (i, mult, sh) if mult in (1, 3) else None


def _operand_width(bits: int, is_signed: bool) -> int:
    """Width of a ``bits``-wide value as a signed multiplier operand."""
    return bits + (0 if is_signed else 1)


def _plan(config: PipelineConfig) -> dict:
    """The datapath's shape for ``config``: per product stage whether an operand exceeds a DSP
    (``v{j}a``: the field's coefficient products of evaluation j, ``v{j}c``: its ``g`` products,
    ``p{j}``: stage point j's ``dt`` products, ``out``: the output's), per stage point whether
    its clamp can act (``clamp{j}``: then it gets its own stage), and the ``latency`` (register
    stages from the input transfer to the output FIFO write). Widths as the elaboration makes
    them (``config.warp_bounds()``, the coefficient formats, the warp time)."""
    gw = GoldenWarp(config)
    bounds = config.warp_bounds()
    bounds_nc = config.warp_bounds(clamp=False)
    lx, ly = gw.limit
    dt_eff = _operand_width(*config.warp_dt_bits)
    coef = {n: config.warp.format(n).width for n in COEFF_NAMES}
    plan: dict = {"dt_mults": sorted({t[1] for t in map(_single_term, gw.points)
                                      if t is not None and t[1] != 1})}
    dt_ops = {1: dt_eff}
    dt_ops.update({mm: dt_eff + mm.bit_length() for mm in plan["dt_mults"]})
    n_points = len(gw.points)
    stages = 1                                   # input register
    for j in range(1, n_points + 2):
        xw = bounds["X0" if j == 1 else f"X{j}"][0]
        yw = bounds["Y0" if j == 1 else f"Y{j}"][0]
        plan[f"v{j}a"] = max(xw, yw, coef["p"], coef["q"], coef["b"], coef["d"]) > _DSP
        plan[f"v{j}c"] = max(bounds[f"g{j}"][0], xw, yw) > _DSP
        stages += 4 + _MERGE_STAGES * (plan[f"v{j}a"] + plan[f"v{j}c"])
        if j <= n_points:
            k = j + 1
            single = _single_term(gw.points[j - 1])
            if single is None:
                ops = (dt_eff, bounds[f"kx{k}"][0], bounds[f"ky{k}"][0])
            else:
                i_k, mult, sh = single
                ops = (dt_ops[mult], bounds[f"vx{i_k + 1}"][0] + sh,
                       bounds[f"vy{i_k + 1}"][0] + sh)
            plan[f"p{k}"] = max(ops) > _DSP
            plan[f"clamp{k}"] = bounds_nc[f"X{k}"][1] > lx or bounds_nc[f"Y{k}"][1] > ly
            stages += 2 + (single is None) + _MERGE_STAGES * plan[f"p{k}"] + plan[f"clamp{k}"]
    plan["out"] = max(dt_eff, bounds["kx_out"][0], bounds["ky_out"][0]) > _DSP
    stages += 5 + _MERGE_STAGES * plan["out"]
    plan["latency"] = stages
    return plan


class WarpUnit(wiring.Component):
    """The fixed-point warp (see the module docstring).

    Parameters: ``config`` (:class:`PipelineConfig`), ``t_bits`` (only to share the layouts),
    ``mult_primitive`` (:data:`MULT_PRIMITIVES`; same results and latency either way).
    Members: ``i_stream`` (``Layouts.clock_item``), ``i_coeff`` (``Layouts.warp_coeffs``),
    ``o_stream`` (``Layouts.warp_item``), ``coeff_wait`` (an item waits for its window's
    coefficients this clock).
    """

    #: Entries of the FIFO that holds the CLOSE records that left the pipeline until they leave
    #: ``o_stream`` (a CLOSE enters only while it has room and no other CLOSE is in flight).
    CLOSE_FIFO_DEPTH = 4
    #: The most windows whose coefficient set it has taken and whose CLOSE record has not left
    #: ``o_stream``: the two buffers and the close FIFO ("Windows held" in the module
    #: docstring).
    WINDOWS_HELD = 2 + CLOSE_FIFO_DEPTH

    def __init__(self, config: PipelineConfig, t_bits: int = 32, mult_primitive: str = "fabric"):
        if not isinstance(config, PipelineConfig):
            raise reject(self, TypeError(f"WarpUnit config must be a PipelineConfig, "
                                         f"not {config!r}"))
        self._mult = check_mult_primitive(self, mult_primitive)
        self._config = config
        self._lay = layouts(config, t_bits)
        self._plan = _plan(config)
        self._latency = self._plan["latency"]
        #: Filled by :meth:`elaborate`, for tests: per stage point ``j = 2, 3, ...`` the
        #: stage's ``(valid, close, PX, PY)`` signals (the point after its clamp).
        self.stage_points: list[tuple] = []
        lay = self._lay
        super().__init__({
            "i_stream": In(stream.Signature(lay.clock_item)),
            "i_coeff": In(stream.Signature(lay.warp_coeffs)),
            "o_stream": Out(stream.Signature(lay.warp_item)),
            "coeff_wait": Out(1),
        })

    @property
    def config(self) -> PipelineConfig:
        return self._config

    @property
    def latency(self) -> int:
        """Pipeline stages from input transfer to the output FIFO write."""
        return self._latency

    @property
    def fifo_depth(self) -> int:
        return self._latency + 4

    def elaborate(self, platform):
        m = Module()
        cfg, lay = self._config, self._lay
        self.stage_points = []
        gw = GoldenWarp(cfg)
        wf = cfg.warp
        fp, fv, fg, fpq = gw.fp, gw.fv, gw.fg, gw.fpq
        fsx, fsy = gw.fsx, gw.fsy
        bounds = cfg.warp_bounds()
        bounds_nc = cfg.warp_bounds(clamp=False)
        lx, ly = gw.limit

        def bits(name, extra=0, table=bounds):
            return signed(table[name][0] + extra)

        # ---- coefficient double buffer ----------------------------------------------------
        bufs = [Signal(lay.warp_coeffs, name=f"coeff_buf{n}", reset_less=True)
                for n in range(2)]
        loaded = Signal(2)
        fill = Signal()
        cur = Signal()
        ic = self.i_coeff
        m.d.comb += ic.ready.eq(~loaded.bit_select(fill, 1))
        release = Signal()
        with m.If(ic.valid & ic.ready):
            for n in range(2):
                with m.If(fill == n):
                    m.d.sync += bufs[n].eq(ic.payload)
            m.d.sync += fill.eq(~fill)
        set_mask = Mux(ic.valid & ic.ready, Mux(fill, 0b10, 0b01), 0)
        clr_mask = Mux(release, Mux(cur, 0b01, 0b10), 0)
        m.d.sync += loaded.eq((loaded | set_mask) & ~clr_mask)

        def coef(st, name):
            return Mux(st["sel"], bufs[1][name], bufs[0][name])

        def coef_fields(st):
            """The item's window's coefficients, selected by its buffer and registered one
            stage before their multiplies (no select logic in front of a DSP input)."""
            return {f"c_{n}": (coef(st, n), bufs[0][n].shape()) for n in COEFF_NAMES}

        def eff(v):
            return _operand_width(v.shape().width, v.shape().signed)

        def mul_stage(st, prods, drop=(), split=True, extra=None):
            """One register stage of products ``{name: (a, b, shape)}``. Where ``split`` and an
            operand is wider than a DSP's 18 bits, the wider operand ``w`` is cut at bit 17
            and the two partial products ``o * w[:17]`` and ``o * w[17:]`` are registered,
            then added (``(hi << 17) + lo``, exact) in one more stage; where ``o`` is wider
            too, it is cut as well and the four partial products are merged in that stage
            (two adders). Every stage holds either DSPs or adders, never a DSP followed by
            the wide carry chain that joins a product Yosys splits itself. ``extra``: more
            updates ``{name: (expr, shape)}`` of the products' stage (fabric, beside them)."""
            parts, merges, merges4 = {}, {}, {}

            def cut(v):
                return v[:_CUT], v[_CUT:].as_signed() if v.shape().signed else v[_CUT:]

            for name, (a, b, shape) in prods.items():
                if not split or (eff(a) <= _DSP and eff(b) <= _DSP):
                    parts[name] = (a, b, shape)
                    continue
                w, o = (a, b) if eff(a) >= eff(b) else (b, a)
                w_lo, w_hi = cut(w)
                if eff(o) > _DSP:
                    # Both operands wider than a DSP (hd_bin4's coordinates and coefficients):
                    # four partial products, merged as (hh << 34 | ll) + ((lh + hl) << 17).
                    o_lo, o_hi = cut(o)
                    for tag, x, y in (("ll", o_lo, w_lo), ("lh", o_lo, w_hi),
                                      ("hl", o_hi, w_lo), ("hh", o_hi, w_hi)):
                        parts[f"{name}_{tag}"] = (x, y, signed(len(x) + len(y) + 2))
                    merges4[name] = shape
                    continue
                parts[f"{name}_lo"] = (o, w_lo, signed(len(o) + _CUT + 2))
                parts[f"{name}_hi"] = (o, w_hi, signed(len(o) + len(w) - _CUT + 2))
                merges[name] = shape
            fabric, dsp = dict(extra or {}), {}
            for name, (a, b, shape) in parts.items():
                if self._mult == "mult18x18d" and eff(a) <= _DSP and eff(b) <= _DSP:
                    dsp[name] = registered_product(m, f"s{n_stage[0] + 1}_{name}", a, b, shape,
                                                   self._mult)
                else:
                    fabric[name] = (a * b, shape)
            st = stage(st, fabric, drop=drop, registered=dsp)
            if merges or merges4:
                # the partial products leave their DSPs' output registers into fabric ones:
                # no DSP output routes straight to the adder that joins it to another DSP
                st = stage(st, {})
                upd = {n: ((st[f"{n}_hi"] << _CUT) + st[f"{n}_lo"], sh)
                       for n, sh in merges.items()}
                for n, sh in merges4.items():
                    # ll < 2**34 (two 17-bit unsigned parts): joined to hh by wiring
                    ll = st[f"{n}_ll"].as_unsigned()[:2 * _CUT]
                    upd[n] = ((Cat(ll, st[f"{n}_hh"]).as_signed()
                               + ((st[f"{n}_lh"] + st[f"{n}_hl"]) << _CUT)), sh)
                st = stage(st, upd, drop=tuple(f"{n}_{h}" for n in merges for h in ("lo", "hi"))
                           + tuple(f"{n}_{h}" for n in merges4 for h in ("ll", "lh", "hl", "hh")))
            return st

        # ---- pipeline helpers ---------------------------------------------------------------
        n_stage = [0]

        def stage(prev, updates, drop=(), registered=None):
            """Register every field of ``prev`` (except ``drop``) and the ``updates``
            ``{name: (expr, shape)}`` into a new stage; ``registered`` ``{name: signal}``
            joins it as it is (a DSP's output register, already one clock behind)."""
            n_stage[0] += 1
            k = n_stage[0]
            st = dict(registered or {})
            for name, sig in prev.items():
                if name in drop or name in updates or name in st:
                    continue
                r = Signal.like(sig, name=f"s{k}_{name}", reset_less=name not in _CONTROL)
                m.d.sync += r.eq(sig)
                st[name] = r
            for name, (expr, shape) in updates.items():
                r = Signal(shape, name=f"s{k}_{name}", reset_less=name not in _CONTROL)
                m.d.sync += r.eq(expr)
                st[name] = r
            return st

        # ---- input and stage 0 ------------------------------------------------------------
        plan = self._plan
        # The warp's time: dt from the window start, less the reference's offset.
        wdt_bits, wdt_signed = cfg.warp_dt_bits
        wdt_shape = signed(wdt_bits) if wdt_signed else unsigned(wdt_bits)

        i = self.i_stream
        ev = i.payload.data.event
        wdt = ev.dt - Const(cfg.warp_origin_us, wdt_shape) if cfg.warp_origin_us else ev.dt
        is_close = i.payload.kind == ItemKind.CLOSE
        depth = self.fifo_depth
        reserved = Signal(range(depth + 1))
        hold_valid = Signal()
        hold = Signal(lay.warp_item)
        side_depth = self.CLOSE_FIFO_DEPTH
        m.submodules.out_fifo = out_fifo = StreamFIFO(data.StructLayout({
            "kind": ItemKind, "addr": unsigned(lay.addr_bits), "tau": unsigned(lay.tau_bits),
        }), depth, storage="lutram")
        m.submodules.side_fifo = side_fifo = StreamFIFO(lay.warp_item, side_depth)

        # credit = reserved < depth, kept as a flip-flop (the compare on the counter sat at the
        # head of the pipeline's longest path, through this ready into the WindowClock): the
        # next value is one of three compares of the counter, chosen by the clock's net change.
        credit = Signal(init=1)
        coeff_ok = loaded.bit_select(cur, 1)
        close_ok = ~hold_valid & (side_fifo.level < side_depth)
        m.d.comb += [
            i.ready.eq(credit & coeff_ok & (~is_close | close_ok)),
            self.coeff_wait.eq(i.valid & credit & ~coeff_ok),
        ]
        take = i.valid & i.ready
        with m.If(take & is_close):
            cl = i.payload.data.close
            m.d.sync += [
                hold_valid.eq(1),
                hold.kind.eq(ItemKind.CLOSE),
                hold.data.close.window.eq(cl.window),
                hold.data.close.events_in.eq(cl.events_in),
                hold.data.close.invalid.eq(cl.invalid),
                hold.data.close.overflow.eq(cl.overflow),
                hold.data.close.thr_fx.eq(Mux(cur, bufs[1].thr_fx, bufs[0].thr_fx)),
                cur.eq(~cur),
            ]
            if cfg.per_window_rank:
                m.d.sync += hold.data.close.erode_rank.eq(
                    Mux(cur, bufs[1].erode_rank, bufs[0].erode_rank))
            m.d.sync += [hold.data.close[n].eq(Mux(cur, bufs[1][n], bufs[0][n]))
                         for n in lay.record_test_names]

        s0 = {
            "valid": Signal(name="in_valid"), "close": Signal(name="in_close"),
            "sel": Signal(name="in_sel"),
        }
        m.d.comb += [s0["valid"].eq(take), s0["close"].eq(is_close), s0["sel"].eq(cur)]
        st = stage(s0, {
            "x": (ev.x, unsigned(lay.x_bits)),
            "y": (ev.y, unsigned(lay.y_bits)),
            "dt": (wdt, wdt_shape),
            **{f"dt{mm}": (_const_mul(wdt, mm),
                           signed(_operand_width(wdt_bits, wdt_signed) + mm.bit_length()))
               for mm in plan["dt_mults"]},
            "tau": (ev.tau, unsigned(lay.tau_bits)),
            # Signed constants make the differences signed (unsigned - unsigned would wrap).
            "X0": ((ev.x << fp) - Const(cfg.cx_fx, signed(len(ev.x) + fp + 1)), bits("X0")),
            "Y0": ((ev.y << fp) - Const(cfg.cy_fx, signed(len(ev.y) + fp + 1)), bits("Y0")),
            **coef_fields(s0),
        })
        st["PX"], st["PY"] = st["X0"], st["Y0"]

        # ---- velocity evaluation ------------------------------------------------------------
        sg = fpq + fp - fg
        hg = (1 << (sg - 1)) if sg > 0 else 0
        svx, svy = fsx - fv, fsy - fv
        kgx, kgy = fsx - fg - fp, fsy - fg - fp

        def velocity(st, j):
            X, Y = st["PX"], st["PY"]
            cq, cp, cb, cd = st["c_q"], st["c_p"], st["c_b"], st["c_d"]
            st = mul_stage(st, {
                "gq": (X, cq, signed(len(X) + len(cq))),
                "gp": (Y, cp, signed(len(Y) + len(cp))),
                "yb": (Y, cb, signed(len(Y) + len(cb))),
                "xd": (X, cd, signed(len(X) + len(cd))),
            }, split=plan[f"v{j}a"])
            a_al = st["c_a"] << (fsx - wf.a.frac_bits)
            c_al = st["c_c"] << (fsy - wf.c.frac_bits)
            st = stage(st, {
                "gs": ((st["gq"] << (fpq - wf.q.frac_bits)) + (st["gp"] << (fpq - wf.p.frac_bits))
                       + hg, bits(f"gsum{j}", 1)),
                "tx": ((st["yb"] << (fsx - wf.b.frac_bits - fp)) + a_al
                       + ((1 << (svx - 1)) if svx > 0 else 0), bits(f"sx{j}", 1)),
                "ty": ((st["xd"] << (fsy - wf.d.frac_bits - fp)) + c_al
                       + ((1 << (svy - 1)) if svy > 0 else 0), bits(f"sy{j}", 1)),
            }, drop=("gq", "gp", "yb", "xd"))
            g = Signal(bits(f"g{j}"), name=f"g{j}")
            m.d.comb += g.eq(st["gs"] >> sg)
            st = mul_stage(st, {
                "gx": (g, st["PX"], signed(len(g) + len(st["PX"]))),
                "gy": (g, st["PY"], signed(len(g) + len(st["PY"]))),
            }, drop=("gs",) + tuple(f"c_{n}" for n in COEFF_NAMES), split=plan[f"v{j}c"])
            st = stage(st, {
                f"vx{j}": ((st["tx"] + (st["gx"] << kgx)) >> svx, bits(f"vx{j}")),
                f"vy{j}": ((st["ty"] + (st["gy"] << kgy)) >> svy, bits(f"vy{j}")),
            }, drop=("tx", "ty", "gx", "gy", "PX", "PY"))
            return st

        def combine(weights, st, axis):
            terms = [_const_mul(st[f"v{axis}{i + 1}"], w) for i, w in enumerate(weights) if w]
            acc = terms[0]
            for t in terms[1:]:
                acc = acc + t
            return acc

        st = velocity(st, 1)
        for jj, (wts, e) in enumerate(zip(gw.points, gw.point_shift)):
            j = jj + 2
            s = fv - fp + e
            h = (1 << (s - 1)) if s > 0 else 0
            single = _single_term(wts)
            if single is None:
                st = stage(st, {
                    "kx": (combine(wts, st, "x"), bits(f"kx{j}")),
                    "ky": (combine(wts, st, "y"), bits(f"ky{j}")),
                })
                tdt, kx, ky = st["dt"], st["kx"], st["ky"]
            else:
                # w_i k_i with w_i = mult * 2**shift: dt * mult is an input field, the shift is
                # wiring, so no stage forms the weighted sum.
                i_k, mult, sh = single
                tdt = st["dt"] if mult == 1 else st[f"dt{mult}"]
                kx, ky = st[f"vx{i_k + 1}"] << sh, st[f"vy{i_k + 1}"] << sh
            # The clamp is built only where the golden bounds say it can act (for the default
            # formats they prove it inactive: the same integers either way), and only then
            # does it get a stage of its own. Its compares do not follow the subtraction:
            # u = P0 - r > L is r < P0 - L, and u < -L is r > P0 + L, so the products' stage
            # also registers P0 -+ L, the subtraction's stage compares r with them beside
            # the subtraction, and the next stage's select has registered conditions (a
            # davis240 build's critical path ran from u through both compares into the set /
            # reset of the next products' input registers).
            acts = {a: plan[f"clamp{j}"] and bounds_nc[f"{a.upper()}{j}"][1] > lim
                    for a, lim in (("x", lx), ("y", ly))}
            lims = {"x": lx, "y": ly}
            bounds_p0 = {}
            for a in "xy":
                if acts[a]:
                    # (with the rounding folded in: floor((m + h) / 2**s) < A is
                    # m < (A << s) - h, and > B is m >= ((B + 1) << s) - h)
                    p0 = st[f"{a.upper()}0"]
                    sh = signed(len(p0) + (not p0.shape().signed) + lims[a].bit_length() + 2
                                + s)
                    bounds_p0[f"{a}0_lo"] = (((p0 - lims[a]) << s) - h, sh)
                    bounds_p0[f"{a}0_hi"] = (((p0 + lims[a] + 1) << s) - h, sh)
            st = mul_stage(st, {
                "mx": (tdt, kx, bits(f"mx{j}")),
                "my": (tdt, ky, bits(f"my{j}")),
            }, drop=("kx", "ky"), split=plan[f"p{j}"], extra=bounds_p0)
            rx = (st["mx"] + h) >> s
            ry = (st["my"] + h) >> s
            ux = st["X0"] - rx
            uy = st["Y0"] - ry
            flags = ()
            if plan[f"clamp{j}"]:
                cmp = {}
                for a in "xy":
                    if acts[a]:
                        mm = st[f"m{a}"]
                        cmp[f"u{a}_hi"] = (mm < st[f"{a}0_lo"], 1)    # u > L
                        cmp[f"u{a}_lo"] = (mm >= st[f"{a}0_hi"], 1)   # u < -L
                flags = tuple(cmp)
                st = stage(st, {
                    "ux": (ux, bits(f"X{j}", 0, bounds_nc)),
                    "uy": (uy, bits(f"Y{j}", 0, bounds_nc)),
                    **cmp,
                }, drop=("mx", "my") + tuple(bounds_p0))
                ux, uy = st["ux"], st["uy"]
                if acts["x"]:
                    ux = Mux(st["ux_hi"], lx, Mux(st["ux_lo"], -lx, ux))
                if acts["y"]:
                    uy = Mux(st["uy_hi"], ly, Mux(st["uy_lo"], -ly, uy))
            st = stage(st, {
                "PX": (ux, bits(f"X{j}")),
                "PY": (uy, bits(f"Y{j}")),
                **coef_fields(st),
            }, drop=("ux", "uy", "mx", "my") + flags + tuple(bounds_p0))
            self.stage_points.append((st["valid"], st["close"], st["PX"], st["PY"]))
            st = velocity(st, j)

        # ---- output: x' = rshift_round((x << Fv) - dt * sum f_i k_i, Fv) ------------------
        n_k = len(gw.points) + 1
        kdrop = tuple(f"v{a}{i + 1}" for a in "xy" for i in range(n_k))
        st = stage(st, {
            "kx": (combine(gw.final, st, "x"), bits("kx_out")),
            "ky": (combine(gw.final, st, "y"), bits("ky_out")),
        }, drop=kdrop + ("X0", "Y0"))
        st = mul_stage(st, {
            "mx": (st["dt"], st["kx"], bits("mx_out")),
            "my": (st["dt"], st["ky"], bits("my_out")),
        }, drop=("kx", "ky", "dt"), split=plan["out"])
        hv = (1 << (fv - 1)) if fv > 0 else 0
        st = stage(st, {
            "xw": (((st["x"] << fv) - st["mx"] + hv) >> fv, bits("x_out")),
            "yw": (((st["y"] << fv) - st["my"] + hv) >> fv, bits("y_out")),
        }, drop=("mx", "my", "x", "y"))
        xw, yw = st["xw"], st["yw"]
        bs = cfg.binning_shift
        cb = max(1, (cfg.acc_width - 1).bit_length())
        rb = max(1, (cfg.acc_height - 1).bit_length())
        # Frame test and address in two stages. The address, the binned row times the row
        # length plus the column, is a sum of shifted copies of the row (one per set bit of
        # ``acc_width``) and the column: the first stage adds them in pairs beside the
        # compares, the second adds the pair sums as a balanced tree (davis346's 346 has five
        # set bits: six terms in one stage were a chain of adders, its critical path at 98
        # MHz). Every partial sum is taken modulo 2**addr_bits, as the address itself.
        terms = _shift_terms(yw[bs:bs + rb], cfg.acc_width) + [xw[bs:bs + cb]]
        ash = unsigned(lay.addr_bits)
        pairs = {f"a{n}": (_sum_tree(terms[n:n + 2]), ash) for n in range(0, len(terms), 2)}
        st = stage(st, {
            "inside": ((xw >= 0) & (xw < gw.w_cover) & (yw >= 0) & (yw < gw.h_cover), 1),
            **pairs,
        }, drop=("xw", "yw"))
        st = stage(st, {"addr": (_sum_tree([st[n] for n in pairs]), ash)},
                   drop=tuple(pairs))
        assert n_stage[0] == self._latency, (n_stage[0], self._latency)

        # ---- exit: output FIFO, side FIFO for closes, out-of-frame count -------------------
        oof = Signal(lay.status_bits)
        v_out = st["valid"]
        exit_close = v_out & st["close"]
        exit_event = v_out & ~st["close"]
        drop = exit_event & ~st["inside"]
        m.d.comb += [
            out_fifo.i_stream.valid.eq(exit_close | exit_event & st["inside"]),
            out_fifo.i_stream.payload.kind.eq(Mux(st["close"], ItemKind.CLOSE, ItemKind.EVENT)),
            out_fifo.i_stream.payload.addr.eq(st["addr"]),
            out_fifo.i_stream.payload.tau.eq(st["tau"]),
            side_fifo.i_stream.valid.eq(exit_close),
            side_fifo.i_stream.payload.eq(hold),
            side_fifo.i_stream.payload.data.close.out_of_frame.eq(
                sat_add(oof, hold.data.close.invalid)),
            release.eq(exit_close),
        ]
        with m.If(exit_close):
            m.d.sync += [oof.eq(0), hold_valid.eq(0)]
        with m.Elif(drop):
            m.d.sync += oof.eq(sat_add(oof, 1))

        o = self.o_stream
        head = out_fifo.o_stream.payload
        head_close = head.kind == ItemKind.CLOSE
        m.d.comb += [
            o.valid.eq(out_fifo.o_stream.valid & (~head_close | side_fifo.o_stream.valid)),
            o.payload.kind.eq(head.kind),
            out_fifo.o_stream.ready.eq(o.ready & o.valid),
            side_fifo.o_stream.ready.eq(o.ready & o.valid & head_close),
        ]
        with m.If(head_close):
            m.d.comb += o.payload.data.eq(side_fifo.o_stream.payload.data)
        with m.Else():
            m.d.comb += [
                o.payload.data.event.addr.eq(head.addr),
                o.payload.data.event.tau.eq(head.tau),
            ]
        leave = (o.valid & o.ready).as_unsigned() + drop.as_unsigned()
        m.d.sync += reserved.eq(reserved + take.as_unsigned() - leave)
        # reserved + take - leave < depth; reserved <= depth always (take needs credit).
        grow = take & (leave == 0)
        same = Mux(take, leave == 1, leave == 0)
        m.d.sync += credit.eq(Mux(grow, reserved < depth - 1, Mux(same, reserved < depth, 1)))
        return m
