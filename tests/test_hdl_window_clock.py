"""WindowClock against golden.model.WindowClock: closes, dt, tau, empty windows, ticks, wrap."""

import numpy as np
import pytest

from evcollide.golden.config import PipelineConfig
from evcollide.golden.model import WindowClock as GoldenClock
from evcollide.hdl.layouts import InputKind, ItemKind, layouts
from evcollide.hdl.testbench import Pacing, run_simulation, stream_collect, stream_send
from evcollide.hdl.window_clock import WindowClock

# Not powers of two, so that invalid coordinates (x >= width, y >= height) are representable.
CFG = PipelineConfig(width=18, height=12, window_us=1000)


def make_stream(rng, n_events, t0, gaps=True, bad=0):
    """Sorted events (some bursts of equal t, long gaps with empty windows) and ticks."""
    W = CFG.window_us
    steps = rng.integers(0, 40, n_events)
    steps[rng.random(n_events) < 0.2] = 0          # equal timestamps
    if gaps:
        steps[rng.integers(1, n_events, 3)] = rng.integers(2 * W, 5 * W, 3)  # empty windows
    t = t0 + np.cumsum(steps)
    x = rng.integers(0, CFG.width, n_events)
    y = rng.integers(0, CFG.height, n_events)
    if bad:
        idx = rng.choice(n_events, bad, replace=False)
        x[idx[: bad // 2]] = CFG.width + np.arange(bad // 2) % 2   # just out, and beyond
        y[idx[bad // 2:]] = CFG.height
    return t.astype(np.int64), x, y


def expected_items(t, x, y, t_end_tick):
    """(kind, fields) the WindowClock must emit, from the golden WindowClock."""
    g = GoldenClock(CFG)
    t0, bounds = g.windows(t)
    n_win = int((t_end_tick - t0) // CFG.window_us)   # windows closed by the final tick
    out = []
    for k in range(n_win):
        lo, hi = (int(bounds[k]), int(bounds[k + 1])) if k + 1 < len(bounds) else (0, 0)
        ts = t[lo:hi]
        dt = g.dt(ts, g.window_start(k, t0))
        tau = g.tau(dt)
        ok = (x[lo:hi] < CFG.width) & (y[lo:hi] < CFG.height)
        for j in np.flatnonzero(ok):
            out.append(("event", (int(x[lo + j]), int(y[lo + j]), int(dt[j]), int(tau[j]))))
        out.append(("close", (k, hi - lo, int((~ok).sum()))))
    return out


def run_clock(items, src=None, snk=None, n_out=None, overflow_cycles=()):
    dut = WindowClock(CFG)
    lay = layouts(CFG)
    payloads = [lay.event_in.const(it) for it in items]

    async def producer(ctx):
        await stream_send(ctx, dut.i_stream, payloads, src)

    async def pulser(ctx):
        for c in range(max(overflow_cycles, default=0) + 1):
            ctx.set(dut.i_overflow, int(c in overflow_cycles))
            await ctx.tick()
        ctx.set(dut.i_overflow, 0)

    got = {}

    async def consumer(ctx):
        got["t"] = await stream_collect(ctx, dut.o_stream, count=n_out, pacing=snk)

    run_simulation(dut, [producer, consumer, pulser], max_cycles=20 * len(items) + 2000,
                   name="window_clock")
    out = []
    for p in got["t"].payloads:
        if p.kind == ItemKind.EVENT:
            e = p.data.event
            out.append(("event", (int(e.x), int(e.y), int(e.dt), int(e.tau))))
        else:
            c = p.data.close
            out.append(("close", (int(c.window), int(c.events_in), int(c.invalid)),
                        int(c.overflow)))
    return out


def build_items(t, x, y, rng, t_end_tick, wrap_bits=32, ticks=True):
    items = [{"kind": InputKind.TICK, "x": 0, "y": 0, "p": 0, "t": int(t[0]) - 5}]  # ignored
    for j in range(len(t)):
        if ticks and j and rng.random() < 0.1 and t[j] > t[j - 1]:
            tt = int(rng.integers(t[j - 1], t[j]))  # strictly before the next event
            items.append({"kind": InputKind.TICK, "x": 0, "y": 0, "p": 0,
                          "t": tt % (1 << wrap_bits)})
        items.append({"kind": InputKind.EVENT, "x": int(x[j]), "y": int(y[j]),
                      "p": int(j % 2), "t": int(t[j]) % (1 << wrap_bits)})
    items.append({"kind": InputKind.TICK, "x": 0, "y": 0, "p": 0,
                  "t": int(t_end_tick) % (1 << wrap_bits)})
    return items


def compare(got, exp):
    assert len(got) == len(exp), f"{len(got)} items out, golden {len(exp)}"
    for i, (g, e) in enumerate(zip(got, exp)):
        assert g[:2] == e, f"item {i}: {g[:2]}, golden {e}"


@pytest.mark.parametrize("seed,src,snk", [
    (1, None, None),
    (2, Pacing(0.3, 3, 5), Pacing(0.3, 4, 6)),
    (3, Pacing(0.1, 1, 7), Pacing(0.5, 2, 8)),
])
def test_events_closes_and_empty_windows(seed, src, snk):
    rng = np.random.default_rng(seed)
    t, x, y = make_stream(rng, 300, t0=123_456, bad=6)
    g = GoldenClock(CFG)
    k_last = int(g.window_index(t[-1:], int(t[0]))[0])
    t_end = int(t[0]) + (k_last + 1) * CFG.window_us
    exp = expected_items(t, x, y, t_end)
    got = run_clock(build_items(t, x, y, rng, t_end), src, snk, n_out=len(exp))
    compare(got, exp)
    n_close = sum(1 for g_ in got if g_[0] == "close")
    assert n_close == k_last + 1 and n_close >= 4, f"{n_close} closes"


def test_timestamp_wrap_and_window_edges():
    # Windows straddle 2**32; events exactly at t_start + W belong to the next window, and
    # one lies exactly at the start of the window that wraps (t_start > t_end as registers).
    W = CFG.window_us
    t0 = (1 << 32) - 2500
    t = np.array([t0, t0 + 1, t0 + W - 1, t0 + W, t0 + W, t0 + 2 * W, t0 + 2 * W + 7,
                  t0 + 5 * W - 1, t0 + 5 * W], dtype=np.int64)
    x = np.arange(len(t)) % CFG.width
    y = np.arange(len(t)) % CFG.height
    t_end = t0 + 6 * W
    exp = expected_items(t, x, y, t_end)
    rng = np.random.default_rng(0)
    got = run_clock(build_items(t, x, y, rng, t_end, ticks=False), n_out=len(exp))
    compare(got, exp)
    # The tau of dt = W - 1 is the largest, below 2**T.
    taus = [g_[1][3] for g_ in got if g_[0] == "event"]
    assert max(taus) == CFG.tau_max < 1 << CFG.time_bits
    # A window ending exactly at 2**32 (its end register wraps to 0) and one starting at 0.
    t0 = (1 << 32) - W
    t = np.array([t0, t0 + W - 1, t0 + W, t0 + 2 * W - 1, t0 + 2 * W], dtype=np.int64)
    x, y = np.arange(len(t)) % CFG.width, np.arange(len(t)) % CFG.height
    exp = expected_items(t, x, y, t0 + 3 * W)
    got = run_clock(build_items(t, x, y, rng, t0 + 3 * W, ticks=False), n_out=len(exp))
    compare(got, exp)


def test_tick_closes_without_event_and_overflow_counted():
    W = CFG.window_us
    items = [{"kind": InputKind.EVENT, "x": 1, "y": 2, "p": 0, "t": 50},
             {"kind": InputKind.TICK, "x": 0, "y": 0, "p": 0, "t": 50 + 3 * W + 1}]
    got = run_clock(items, n_out=4, overflow_cycles=(0, 1))
    assert got[0][:2] == ("event", (1, 2, 0, 0))
    assert [g_[1][0] for g_ in got[1:]] == [0, 1, 2], got
    # A pulse on the close's own clock counts into the next window: the total is exact.
    assert sum(g_[2] for g_ in got[1:]) == 2, f"overflow per window {[g_[2] for g_ in got[1:]]}"
    assert got[1][2] >= 1, f"window 0 overflow {got[1][2]}"
    assert got[2][1][1] == 0 and got[3][1][1] == 0  # empty windows
