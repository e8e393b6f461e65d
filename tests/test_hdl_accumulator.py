"""Accumulator against golden.model.Accumulator: forwarding at every distance, saturation,
bank swaps, empty windows, stalls while the scan of the previous window is not done."""

import numpy as np
import pytest

from evcollide.golden.config import PipelineConfig
from evcollide.golden.model import Accumulator as GoldenAcc
from evcollide.hdl.accumulator import Accumulator
from evcollide.hdl.bank import BANK_LATENCY
from evcollide.hdl.layouts import ItemKind, layouts
from evcollide.hdl.testbench import DP16KDModel, Pacing, run_simulation, stream_send

CFG = PipelineConfig(width=16, height=12)


def window_events(rng, kind, n):
    P, T = CFG.pixels, CFG.time_bits
    tau = np.sort(rng.integers(0, 1 << T, n))
    if kind == "few":        # a handful of pixels: repeats at every distance 1..8
        addr = rng.choice([3, 4, 100, CFG.pixels - 1], n)
    elif kind == "hot":      # one pixel, back to back: saturation after 2**C - 1 events
        n = max(n, 2 * CFG.count_max)
        tau = np.sort(rng.integers(0, 1 << T, n))
        addr = np.full(n, 57)
        addr[::7] = 58
    elif kind == "empty":
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    else:
        addr = rng.integers(0, P, n)
    return addr.astype(np.int64), tau.astype(np.int64)


def run_acc(wins, lanes=None, src=None, scan_delay=0, info_pacing=None, bank_primitive="memory",
            cfg=CFG):
    """Feed windows of (addr, tau); a testbench scanner reads and clears each closed bank."""
    dut = Accumulator(cfg, lanes=lanes, poison_collisions=True, bank_primitive=bank_primitive)
    lay = layouts(cfg)
    items = []
    for k, (addr, tau) in enumerate(wins):
        for a, t in zip(addr, tau):
            items.append(lay.warp_item.const({"kind": ItemKind.EVENT,
                                              "data": {"event": {"addr": int(a), "tau": int(t)}}}))
        items.append(lay.warp_item.const({"kind": ItemKind.CLOSE, "data": {"close": {
            "window": k, "events_in": len(addr) + 3, "invalid": 0, "overflow": k % 2,
            "out_of_frame": 3, "thr_fx": -k}}}))

    async def producer(ctx):
        await stream_send(ctx, dut.i_stream, items, src)

    results = []

    async def scanner(ctx):
        sp, o = dut.scan, dut.o_info
        pacing = info_pacing or Pacing.none()
        P = cfg.pixels
        while len(results) < len(wins):
            for _ in range(pacing.pause()):
                await ctx.tick()
            ctx.set(o.ready, 1)
            info, = await ctx.tick().sample(o.payload).until(o.valid)
            ctx.set(o.ready, 0)
            count = np.zeros(P, np.int64)
            tsum = np.zeros(P, np.int64)
            if not info.empty:
                for _ in range(scan_delay):
                    await ctx.tick()
                ctx.set(sp.bank, int(info.bank))
                ctx.set(sp.clear_bank, int(info.bank))
                for n in range(P + BANK_LATENCY):
                    # Read n, clear n - 1 (one clock behind, as the Scanner does).
                    ctx.set(sp.addr, n if n < P else 0)
                    ctx.set(sp.clear, int(1 <= n <= P))
                    ctx.set(sp.clear_addr, max(0, n - 1))
                    ctx.set(sp.done, int(n == P))
                    _, _, d = await ctx.tick().sample(sp.data)
                    if n >= BANK_LATENCY:
                        count[n - BANK_LATENCY] = int(d.count)
                        tsum[n - BANK_LATENCY] = int(d.tsum)
                ctx.set(sp.clear, 0)
                ctx.set(sp.done, 0)
            results.append((info, count, tsum))

    n_items = len(items)
    run_simulation(dut, [producer, scanner], max_cycles=(n_items + len(wins) *
                   (cfg.pixels + scan_delay + 40)) * 4, name="accumulator")
    return results


def check(wins, results, cfg=CFG):
    g = GoldenAcc(cfg)
    bank = 0
    for k, ((addr, tau), (info, count, tsum)) in enumerate(zip(wins, results)):
        r = g.accumulate(bank, addr, tau)
        n, s = g.totals(bank)
        gc, gt = g.images(bank)
        assert int(info.window) == k, f"window {k}: info.window {int(info.window)}"
        assert int(info.n) == n, f"window {k}: N {int(info.n)}, golden {n}"
        assert int(info.s) == s, f"window {k}: S {int(info.s)}, golden {s}"
        assert int(info.stored) == g.stored(bank), \
            f"window {k}: stored {int(info.stored)}, golden {g.stored(bank)}"
        assert int(info.saturated) == r.saturated, \
            f"window {k}: saturated {int(info.saturated)}, golden {r.saturated}"
        assert bool(info.empty) == (n == 0), f"window {k}: empty flag {int(info.empty)}"
        assert int(info.bank) == bank, f"window {k}: bank {int(info.bank)}, expected {bank}"
        assert (int(info.events_in), int(info.out_of_frame), int(info.thr_fx),
                int(info.overflow)) == (len(addr) + 3, 3, -k, k % 2), f"window {k}: fields"
        if n:
            for name, got, exp in (("count", count, gc.ravel()), ("tsum", tsum, gt.ravel())):
                bad = np.flatnonzero(got != exp)
                assert bad.size == 0, (f"window {k}: {name}[{bad[0]}] = {got[bad[0]]}, golden "
                                       f"{exp[bad[0]]} ({bad.size} pixels differ)")
            g.clear(bank)
            bank ^= 1
    return g


@pytest.mark.parametrize("lanes", [None, ((32, 18), (64, 18)), ((16, 10), (64, 8), (128, 16))])
def test_forwarding_saturation_and_swaps(lanes):
    rng = np.random.default_rng(1)
    kinds = ["few", "hot", "empty", "random", "few", "empty", "empty", "hot"]
    wins = [window_events(rng, kd, 80) for kd in kinds]
    results = run_acc(wins, lanes=lanes)
    check(wins, results)
    sats = [int(i.saturated) for i, _, _ in results]
    assert max(sats) > 0, f"no window saturated: {sats}"


def test_totals_stop_when_full():
    """A tiny frame (8 pixels, C = 2: n_bits 5) and windows of 20, 31, 32 and 90 events: the
    totals N and S stop at 31 events, the RTL's as the golden model's, saturated events
    counted in them until then, the stored count and the pixels unaffected; the next window
    starts from zero."""
    cfg = PipelineConfig(width=4, height=2, count_bits=2, time_bits=4, window_us=1000)
    assert cfg.n_bits == 5
    rng = np.random.default_rng(5)
    wins = [(rng.integers(0, 8, n).astype(np.int64),
             np.sort(rng.integers(0, 16, n)).astype(np.int64)) for n in (20, 31, 32, 90)]
    results = run_acc(wins, cfg=cfg)
    check(wins, results, cfg=cfg)
    assert [int(i.n) for i, _, _ in results] == [20, 31, 31, 31]
    assert int(results[3][0].saturated) > 0 and int(results[3][0].stored) <= 24


def test_random_input_idles_every_distance():
    # Idle gaps of 0..6 clocks between repeats of one pixel: every forwarding path and the
    # bank read itself (distance >= 7) give the same result.
    rng = np.random.default_rng(2)
    wins = [window_events(rng, "few", 150) for _ in range(3)]
    results = run_acc(wins, lanes=((32, 20), (64, 16)), src=Pacing(0.5, 6, 3))
    check(wins, results)


def test_stall_when_scan_not_done_is_counted():
    rng = np.random.default_rng(3)
    wins = [window_events(rng, "random", 20) for _ in range(4)]
    results = run_acc(wins, scan_delay=100, info_pacing=Pacing(0.3, 20, 4))
    check(wins, results)
    stalls = [int(i.stalls) for i, _, _ in results]
    # Window 1 closes 20 events after window 0 while window 0's scan waits 100 clocks.
    assert stalls[1] > 100, f"stalls per window {stalls}"
    assert stalls[0] == 0, f"stalls per window {stalls}"


@pytest.mark.parametrize("lanes", [((1024, 18), (4096, 4), (16384, 1)), ((32, 18), (64, 18)),
                                   ((8, 18), (16, 18)), None])
def test_dp16kd_banks_equal_golden(monkeypatch, lanes):
    # ((8, 18), (16, 18)): 24 and 12 blocks, so the read multiplexer tree has three and two
    # groups (hdl/bank.py, GROUP = 8), the last one partial
    # The board's banks (DP16KD instances, hdl/bank.py) with a behavioural model of the
    # primitive: same results and timing as the portable Memory banks.
    import evcollide.hdl.bank as bank_mod
    monkeypatch.setattr(bank_mod, "Instance", DP16KDModel)
    rng = np.random.default_rng(4)
    kinds = ["few", "hot", "empty", "random", "few"]
    wins = [window_events(rng, kd, 60) for kd in kinds]
    check(wins, run_acc(wins, lanes=lanes, bank_primitive="dp16kd"))


def test_dp16kd_instances():
    from amaranth.hdl import Fragment
    from evcollide.hdl.bank import Bank
    lanes = ((1024, 18), (4096, 4), (16384, 1))
    bank = Bank(43200, 23, lanes, primitive="dp16kd")
    frag = Fragment.get(bank, None)
    insts = [sub for sub, _, _ in frag.subfragments if getattr(sub, "type", None) == "DP16KD"]
    assert len(insts) == 43 + 11 + 3, f"{len(insts)} DP16KD instances"
    widths = sorted({i.parameters["DATA_WIDTH_B"] for i in insts})
    assert widths == [1, 4, 18], f"widths {widths}"
    assert all(i.parameters["REGMODE_B"] == "OUTREG" for i in insts), "REGMODE_B not OUTREG"
    with pytest.raises(ValueError, match="DP16KD blocks must be at most 16384 deep"):
        Bank(100, 23, ((32768, 1), (1024, 22)), primitive="dp16kd")
    # a lane wider than its mode: DP16KD side by side (512 x 36: two x18 blocks)
    wide = Bank(512, 23, ((512, 36),), primitive="dp16kd")
    frag = Fragment.get(wide, None)
    n = sum(getattr(sub, "type", None) == "DP16KD" for sub, _, _ in frag.subfragments)
    assert n == 2, f"{n} DP16KD for a 512 x 23 lane"
    with pytest.raises(ValueError, match="primitive must be one of memory, dp16kd"):
        Bank(100, 20, ((64, 20),), primitive="lutram")
