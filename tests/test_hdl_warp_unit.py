"""WarpUnit against golden.model.WarpUnit, bit-exact: orders 1-3, binning, extremes, stalls."""

import numpy as np
import pytest

from evcollide.golden.config import COEFF_NAMES, PipelineConfig, WarpFormat, WindowCoeffs
from evcollide.golden.model import WarpUnit as GoldenWarp
from evcollide.golden.model import WindowClock as GoldenClock
from evcollide.golden.model import rshift_round
from evcollide.golden.types import Camera
from evcollide.host.coeffs import quantise_coeffs
from evcollide.hdl.layouts import ItemKind, layouts
from evcollide.hdl.testbench import (MULT18X18DModel, Pacing, run_simulation, stream_collect,
                                     stream_send)
from evcollide.hdl.warp_unit import WarpUnit, _plan


def make_config(width=16, height=12, binning=1, order=3, window_us=10_000):
    return PipelineConfig(width=width, height=height, binning=binning, window_us=window_us,
                          warp=WarpFormat.design(width, height, window_us, order=order))


def camera(cfg):
    """A pinhole camera of the configuration's frame, centred where its warp is."""
    return Camera(cfg.width, cfg.height, fx=0.9 * cfg.width, fy=0.9 * cfg.width,
                  cx=cfg.cx_fx / (1 << cfg.warp.coord_frac),
                  cy=cfg.cy_fx / (1 << cfg.warp.coord_frac))


def realistic_coeffs(cfg, rng, rate=30.0):
    cam = camera(cfg)
    w = rng.uniform(-rate, rate, 3)
    thr = int(rng.integers(cfg.thr_min, cfg.thr_max + 1))
    return quantise_coeffs(cfg, w, cam, thr)


def extreme_coeffs(cfg, rng):
    raws = {}
    for n in COEFF_NAMES:
        f = cfg.warp.format(n)
        raws[n] = int(rng.choice([f.raw_min, f.raw_max, rng.integers(f.raw_min, f.raw_max + 1),
                                  0]))
    return WindowCoeffs(**raws, thr_fx=cfg.thr_max)


def make_windows(cfg, rng, n_win, n_ev, kinds):
    wins = []
    for k in range(n_win):
        n = int(n_ev if k % 3 != 2 else 0)  # every third window empty
        x = rng.integers(0, cfg.width, n)
        y = rng.integers(0, cfg.height, n)
        dt = np.sort(rng.integers(0, cfg.window_us, n))
        if n > 4:  # corners at the end of the window: the largest intermediates
            x[:4] = [0, cfg.width - 1, 0, cfg.width - 1]
            y[:4] = [0, 0, cfg.height - 1, cfg.height - 1]
            dt[-4:] = cfg.window_us - 1
        kind = kinds[k % len(kinds)]
        c = realistic_coeffs(cfg, rng) if kind == "real" else (
            extreme_coeffs(cfg, rng) if kind == "extreme" else WindowCoeffs())
        wins.append((c, x, y, dt, int(rng.integers(0, 3)), int(rng.integers(0, 5))))
    return wins


def run_warp(cfg, wins, src=None, snk=None, csrc=None, mult_primitive="fabric", monitors=()):
    """Simulate the WarpUnit on ``wins``; ``monitors``: functions ``f(dut)`` returning
    background processes (they see the elaborated unit)."""
    dut = WarpUnit(cfg, mult_primitive=mult_primitive)
    lay = layouts(cfg)
    clock = GoldenClock(cfg)
    items, coeffs = [], []
    for k, (c, x, y, dt, invalid, overflow) in enumerate(wins):
        tau = clock.tau(dt)
        for j in range(len(x)):
            items.append(lay.clock_item.const({"kind": ItemKind.EVENT, "data": {"event": {
                "x": int(x[j]), "y": int(y[j]), "dt": int(dt[j]), "tau": int(tau[j])}}}))
        items.append(lay.clock_item.const({"kind": ItemKind.CLOSE, "data": {"close": {
            "window": k, "events_in": len(x) + invalid, "invalid": invalid,
            "overflow": overflow}}}))
        coeffs.append(lay.warp_coeffs.const({**{n: getattr(c, n) for n in COEFF_NAMES},
                                             "thr_fx": c.thr_fx}))

    async def producer(ctx):
        await stream_send(ctx, dut.i_stream, items, src)

    async def coeff_producer(ctx):
        await stream_send(ctx, dut.i_coeff, coeffs, csrc)

    got = {}
    closes = [0]

    def until(p):
        closes[0] += p.kind == ItemKind.CLOSE
        return closes[0] == len(wins)

    async def consumer(ctx):
        got["t"] = await stream_collect(ctx, dut.o_stream, until=until, pacing=snk)

    run_simulation(dut, [producer, coeff_producer, consumer],
                   max_cycles=30 * len(items) + 3000, name="warp_unit",
                   background=[f(dut) for f in monitors])
    return got["t"], dut


def expected(cfg, wins):
    gw = GoldenWarp(cfg)
    clock = GoldenClock(cfg)
    out = []
    for k, (c, x, y, dt, invalid, overflow) in enumerate(wins):
        r = gw.warp(x, y, dt, c)
        tau = clock.tau(dt)[r.in_frame]
        out += [("event", (int(a), int(t))) for a, t in zip(r.addr, tau)]
        out.append(("close", (k, len(x) + invalid, r.out_of_frame + invalid, overflow,
                              c.thr_fx)))
    return out


def decode(tr):
    out = []
    for p in tr.payloads:
        if p.kind == ItemKind.EVENT:
            out.append(("event", (int(p.data.event.addr), int(p.data.event.tau))))
        else:
            c = p.data.close
            out.append(("close", (int(c.window), int(c.events_in), int(c.out_of_frame),
                                  int(c.overflow), int(c.thr_fx))))
    return out


def check(cfg, wins, got):
    exp = expected(cfg, wins)
    g = decode(got)
    for i, (a, b) in enumerate(zip(g, exp)):
        assert a == b, f"output {i}: {a}, golden {b}"
    assert len(g) == len(exp), f"{len(g)} outputs, golden {len(exp)}"
    return exp


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_orders_realistic_and_extreme(order):
    cfg = make_config(order=order)
    rng = np.random.default_rng(order)
    wins = make_windows(cfg, rng, 6, 60, ["real", "extreme", "real", "zero"])
    got, _ = run_warp(cfg, wins)
    exp = check(cfg, wins, got)
    n_out = sum(1 for e in exp if e[0] == "close" and e[1][2] > 0)
    assert n_out >= 1, "some window must drop out-of-frame events"


@pytest.mark.parametrize("width,height,binning", [(16, 12, 2), (17, 13, 2), (20, 12, 4)])
def test_binning_and_remainder_dropped(width, height, binning):
    cfg = make_config(width, height, binning)
    rng = np.random.default_rng(width + binning)
    wins = make_windows(cfg, rng, 4, 50, ["zero", "real", "real"])
    got, _ = run_warp(cfg, wins)
    check(cfg, wins, got)


def test_idles_backpressure_and_late_coefficients():
    cfg = make_config()
    rng = np.random.default_rng(9)
    wins = make_windows(cfg, rng, 7, 40, ["real", "extreme"])
    got, _ = run_warp(cfg, wins, src=Pacing(0.3, 3, 1), snk=Pacing(0.4, 6, 2),
                      csrc=Pacing(0.2, 60, 3))
    check(cfg, wins, got)


def test_sink_paused_longer_than_the_pipeline_fills_the_credit():
    # A full-rate source against a sink paused for up to 120 clocks at a time: the pipeline
    # plus output FIFO fill to their credit (latency + 4 items) and nothing is lost.
    cfg = make_config()
    rng = np.random.default_rng(11)
    wins = make_windows(cfg, rng, 5, 150, ["real", "extreme"])
    got, dut = run_warp(cfg, wins, snk=Pacing(0.05, 120, 5))
    check(cfg, wins, got)


def test_window_entirely_out_of_frame():
    cfg = make_config()
    rng = np.random.default_rng(4)
    f = cfg.warp.format("a")
    # a = c = max: every event moves far left/up by the end of the window, dt large.
    c = WindowCoeffs(a=f.raw_max, c=f.raw_max, thr_fx=5)
    x = rng.integers(0, cfg.width, 30)
    y = rng.integers(0, cfg.height, 30)
    dt = np.full(30, cfg.window_us - 1)
    wins = [(c, x, y, dt, 0, 0), (WindowCoeffs(), x, y, dt, 0, 0)]
    got, _ = run_warp(cfg, wins)
    exp = check(cfg, wins, got)
    assert exp[0] == ("close", (0, 30, 30, 0, 5)), exp[0]


def test_throughput_one_event_per_clock():
    cfg = make_config()
    rng = np.random.default_rng(2)
    wins = make_windows(cfg, rng, 2, 300, ["real", "zero"])
    wins[1] = (wins[1][0],) + wins[0][1:]  # second window: same events, identity warp
    got, dut = run_warp(cfg, wins)
    check(cfg, wins, got)
    # Second window (identity): every event leaves, one a clock, with no gap.
    cyc = np.array(got.cycles)
    kinds = [p.kind for p in got.payloads]
    first_close = kinds.index(ItemKind.CLOSE)
    span = cyc[first_close + 1:-1]
    assert len(span) == 300 and (np.diff(span) == 1).all(), \
        f"gaps up to {np.diff(span).max()} clocks in the second window"
    # 1 + 3 * 4 + (2 + 3) + 5 = 23 stages (the first stage point needs no weighted-sum stage:
    # dt * 3 is an input field), plus the second stage point's clamp and the merges of the
    # dt products wider than a DSP (hdl.warp_unit._plan: two stages each, the partial
    # products copied out of their DSPs, then merged).
    plan = _plan(cfg)
    assert dut.latency == plan["latency"] == 23 + plan["clamp3"] + 2 * sum(
        plan[k] for k in ("p2", "p3", "out")), plan


@pytest.mark.parametrize("order", [2, 3, 4])
def test_stage_point_clamp(order):
    # A long window lets extreme rates carry stage points beyond twice the frame: the clamp
    # of golden.model.WarpUnit step 3 is exercised (checked on the golden trace).
    cfg = make_config(order=order, window_us=400_000)
    rng = np.random.default_rng(20 + order)
    wins = make_windows(cfg, rng, 3, 60, ["extreme"])
    gw = GoldenWarp(cfg)
    lx, ly = gw.limit
    clamped = 0
    for c, x, y, dt, *_ in wins:
        if len(x):
            tr = gw.warp(x, y, dt, c, trace=True).trace
            clamped += int((np.abs(tr["X2"]) == lx).sum() + (np.abs(tr["Y2"]) == ly).sum())
    assert clamped > 0, "the test must drive some stage point into the clamp"
    got, _ = run_warp(cfg, wins)
    check(cfg, wins, got)


def boundary_events(cfg, coeffs, margin=(-1, 0, 1, 2)):
    """Events whose unclamped stage points (``P0 - rshift_round(m, s)``, from the golden
    trace) land exactly on ``+-(L + d)`` for every ``d`` in ``margin``, per stage point and
    axis: ``(x, y, dt)`` arrays, sorted by dt, and the set of ``(j, axis, value)`` reached."""
    gw = GoldenWarp(cfg)
    lims = dict(zip("XY", gw.limit))
    dt = np.arange(cfg.window_us)
    picks, reached = set(), set()
    for x0, y0 in ((0, 0), (cfg.width - 1, cfg.height - 1), (0, cfg.height - 1),
                   (cfg.width - 1, 0)):
        tr = gw.warp(np.full(dt.size, x0), np.full(dt.size, y0), dt, coeffs, trace=True).trace
        for j, e in enumerate(gw.point_shift):
            s = gw.fv - gw.fp + e
            for a, lim in lims.items():
                m = tr[f"m{a.lower()}{j + 2}"]
                unclamped = tr[f"{a}0"] - rshift_round(m, s)
                for v in [sg * (lim + d) for d in margin for sg in (1, -1)]:
                    hit = np.flatnonzero(unclamped == v)
                    if hit.size and (j + 2, a, v) not in reached:
                        reached.add((j + 2, a, v))
                        picks.add((int(dt[hit[0]]), x0, y0))
    t, x, y = (np.array(c) for c in zip(*sorted(picks)))
    return x, y, t, reached


def run_warp_probed(cfg, wins, **kw):
    """:func:`run_warp`, recording every event's stage points as the RTL holds them after
    the clamp: ``{j: [(PX, PY), ...]}`` in event order."""
    seen = {}

    def probe(dut):
        async def process(ctx):
            while True:
                await ctx.tick()
                for j, (v, c, px, py) in enumerate(dut.stage_points):
                    if ctx.get(v) and not ctx.get(c):
                        seen.setdefault(j + 2, []).append((ctx.get(px), ctx.get(py)))
        return process

    got, dut = run_warp(cfg, wins, monitors=[probe], **kw)
    return got, dut, seen


@pytest.mark.parametrize("order", [2, 3, 4])
def test_stage_points_at_the_clamp_limit(order):
    # The output address hides a one-unit change of a stage point, so this test reads the
    # stage points themselves (WarpUnit.stage_points) and compares them with the golden
    # trace, on events whose unclamped points land exactly on L - 1, L, L + 1 and L + 2 (and
    # their negatives) for every stage point and axis: a clamp compare off by one fails it.
    cfg = make_config(order=order, window_us=400_000)
    gw = GoldenWarp(cfg)
    cam = camera(cfg)
    wins, reached = [], set()
    for sign in (1, -1):
        c = quantise_coeffs(cfg, sign * np.array([6.0, -7.0, 3.0]), cam, cfg.thr_max)
        x, y, dt, r = boundary_events(cfg, c)
        reached |= r
        wins.append((c, x, y, dt, 0, 0))
    lx, ly = gw.limit
    want = {(j + 2, a, sg * (lim + d)) for j in range(len(gw.points))
            for a, lim in (("X", lx), ("Y", ly)) for d in (0, 1) for sg in (1, -1)}
    assert want <= reached, f"not reached: {sorted(want - reached)}"
    got, dut, seen = run_warp_probed(cfg, wins, src=Pacing(0.3, 3, 1), snk=Pacing(0.4, 6, 2))
    check(cfg, wins, got)
    traces = [gw.warp(x, y, dt, c, trace=True).trace for c, x, y, dt, *_ in wins]
    for j in range(2, 2 + len(gw.points)):
        exp = [(int(a), int(b)) for tr in traces for a, b in zip(tr[f"X{j}"], tr[f"Y{j}"])]
        rtl = seen.get(j, [])
        bad = [i for i, (a, b) in enumerate(zip(rtl, exp)) if a != b]
        assert len(rtl) == len(exp) and not bad, \
            f"stage point {j}: {len(rtl)} events, golden {len(exp)}; first differences " \
            f"(RTL, golden): {[(rtl[i], exp[i]) for i in bad[:4]]}"


@pytest.mark.parametrize("order", [3, 4])
def test_centre_reference_signed_warp_time(order):
    # warp_origin_us = W // 2: the warp time dt - W/2 is signed; both ends of the window are
    # driven at the corners (the largest |dt|), with stalls on both sides.
    w = 10_000
    cfg = PipelineConfig(width=16, height=12, window_us=w, warp_origin_us=w // 2,
                         warp=WarpFormat.design(16, 12, w // 2 + 1, order=order))
    assert cfg.warp_dt_bits == ((w // 2).bit_length() + 1, True)
    rng = np.random.default_rng(40 + order)
    wins = make_windows(cfg, rng, 6, 60, ["real", "extreme", "real", "zero"])
    for c, x, y, dt, *_ in wins:
        if len(x) > 8:
            x[4:8] = [0, cfg.width - 1, 0, cfg.width - 1]
            y[4:8] = [0, 0, cfg.height - 1, cfg.height - 1]
            dt[:8] = 0
    got, _ = run_warp(cfg, wins, src=Pacing(0.3, 3, 1), snk=Pacing(0.4, 6, 2))
    check(cfg, wins, got)
    # The golden twin really warps to the centre: an event at dt = W/2 stays where it is.
    gw = GoldenWarp(cfg)
    c = wins[0][0]
    r = gw.warp(np.array([3, 9]), np.array([2, 7]), np.array([w // 2, w // 2]), c)
    assert r.x.tolist() == [3, 9] and r.y.tolist() == [2, 7], (r.x, r.y)


@pytest.mark.parametrize("order,centre", [(3, False), (4, True)])
def test_mult18x18d_products_equal_golden(monkeypatch, order, centre):
    # The board's warp (every product that fits 18 x 18 a MULT18X18D instance with its output
    # register, hdl/warp_unit.py) with a behavioural model of the primitive: same results and
    # latency as the fabric products, with stalls on both sides.
    import evcollide.hdl.dsp as dsp
    made = []
    monkeypatch.setattr(dsp, "Instance", lambda *a, **k: made.append(a) or MULT18X18DModel(*a, **k))
    w = 10_000
    cfg = PipelineConfig(width=16, height=12, window_us=w,
                         warp_origin_us=w // 2 if centre else 0,
                         warp=WarpFormat.design(16, 12, w // 2 + 1 if centre else w,
                                                order=order))
    rng = np.random.default_rng(70 + order)
    wins = make_windows(cfg, rng, 6, 60, ["real", "extreme", "real", "zero"])
    got, dut = run_warp(cfg, wins, src=Pacing(0.3, 3, 1), snk=Pacing(0.4, 6, 2),
                        mult_primitive="mult18x18d")
    check(cfg, wins, got)
    assert dut.latency == _plan(cfg)["latency"]
    assert len(made) >= 8, f"{len(made)} MULT18X18D instances"


@pytest.mark.parametrize("mult_primitive", ["fabric", "mult18x18d"])
def test_products_with_both_operands_wider_than_a_dsp(monkeypatch, mult_primitive):
    # hd_bin4 (1280 x 720 read at 4x binning): coordinates and coefficients both exceed 18
    # bits, so some products are cut on both sides into four partials (hdl/warp_unit.py
    # mul_stage); bit-exact against the golden twin, with stalls.
    import evcollide.hdl.dsp as dsp
    import evcollide.hdl.warp_unit as wu
    from evcollide.golden.params import profile
    from evcollide.host.build import board_config
    monkeypatch.setattr(dsp, "Instance", MULT18X18DModel)
    named = []
    real = wu.registered_product
    monkeypatch.setattr(wu, "registered_product",
                        lambda m, name, *a: named.append(name) or real(m, name, *a))
    cfg = board_config("hd_bin4", profile("default"))
    rng = np.random.default_rng(90)
    wins = make_windows(cfg, rng, 3, 40, ["real", "extreme", "real"])
    for c, x, y, dt, *_ in wins:
        if len(x) > 8:
            x[4:8] = [0, cfg.width - 1, 0, cfg.width - 1]
            y[4:8] = [0, 0, cfg.height - 1, cfg.height - 1]
    got, dut = run_warp(cfg, wins, src=Pacing(0.3, 3, 1), snk=Pacing(0.4, 6, 2),
                        mult_primitive=mult_primitive)
    check(cfg, wins, got)
    if mult_primitive == "mult18x18d":
        quads = sorted(n for n in named if n.endswith("_hh"))
        assert quads, "no product was cut on both sides"
        assert all(n[:-2] + t in named for n in quads for t in ("ll", "lh", "hl")), named


def test_mult18x18d_instances():
    # davis240 at the default profile's warp: how many products are DSP instances.
    from amaranth.hdl import Fragment
    from evcollide.golden.params import profile
    from evcollide.host.build import board_config
    cfg = board_config("davis240", profile("default"))
    frag = Fragment.get(WarpUnit(cfg, mult_primitive="mult18x18d"), None)
    n = sum(getattr(sub, "type", None) == "MULT18X18D" for sub, _, _ in frag.subfragments)
    assert n > 0, "no MULT18X18D instance"
    frag = Fragment.get(WarpUnit(cfg), None)
    assert not any(getattr(sub, "type", None) == "MULT18X18D" for sub, _, _ in
                   frag.subfragments), "fabric products must not instantiate"
    with pytest.raises(ValueError, match="mult_primitive must be one of fabric, mult18x18d"):
        WarpUnit(cfg, mult_primitive="dsp")
