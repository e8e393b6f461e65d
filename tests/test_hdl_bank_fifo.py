"""DP16KDFIFO (hdl/bank.py), the board's transmit FIFO on DP16KD blocks with their output
register, simulated through the behavioural model of the primitive: order, capacity, level,
one word a clock, and the same behaviour as the SyncFIFOBuffered it replaces at its ports."""

from __future__ import annotations

import numpy as np
import pytest
from amaranth.lib.fifo import SyncFIFOBuffered

from evcollide.hdl.bank import DP16KDFIFO
from evcollide.hdl.testbench import DP16KDModel, run_simulation


def drive(fifo, words, w_prob, r_prob, seed, cycles):
    """Random writes and reads; returns (words read, per-clock (level, w_rdy) samples)."""
    rng = np.random.default_rng(seed)
    out, samples = [], []
    limit = cycles + 4 * len(words) + 100

    async def bench(ctx):
        k = c = 0
        while c < cycles:
            w_on = rng.random() < w_prob
            r_on = rng.random() < r_prob
            ctx.set(fifo.w_en, int(w_on and k < len(words)))
            if k < len(words):
                ctx.set(fifo.w_data, int(words[k]))
            ctx.set(fifo.r_en, int(r_on))
            _, _, w_rdy, r_rdy, r_data, level = await ctx.tick().sample(
                fifo.w_rdy, fifo.r_rdy, fifo.r_data, fifo.level)
            samples.append((level, w_rdy))
            if w_on and k < len(words) and w_rdy:
                k += 1
            if r_on and r_rdy:
                out.append(r_data)
            c += 1
        ctx.set(fifo.w_en, 0)
        ctx.set(fifo.r_en, 1)
        for _ in range(4 * len(words) + 20):
            _, _, r_rdy, r_data = await ctx.tick().sample(fifo.r_rdy, fifo.r_data)
            if r_rdy:
                out.append(r_data)

    run_simulation(fifo, [bench], max_cycles=limit, name="fifo")
    return out, samples


@pytest.fixture
def model(monkeypatch):
    import evcollide.hdl.bank as bank
    monkeypatch.setattr(bank, "Instance", DP16KDModel)


@pytest.mark.parametrize("width,depth", [(8, 4096), (8, 16), (9, 2048), (18, 32)])
@pytest.mark.parametrize("w_prob,r_prob", [(0.9, 0.3), (0.3, 0.9), (0.7, 0.7), (1.0, 1.0)])
def test_order_under_random_pacing(model, width, depth, w_prob, r_prob):
    rng = np.random.default_rng(depth + width)
    words = rng.integers(0, 1 << width, 3 * depth if depth < 100 else 300)
    out, samples = drive(DP16KDFIFO(width, depth), words, w_prob, r_prob, seed=depth,
                         cycles=int(3 * len(words) / min(w_prob, r_prob)))
    assert out == words.tolist()
    assert max(lv for lv, _ in samples) <= depth + DP16KDFIFO.QUEUE


def test_capacity_level_and_rate(model):
    depth, q = 16, DP16KDFIFO.QUEUE
    words = list(range(40))
    # Writes only: the FIFO fills to depth + QUEUE (the queue takes what the block reads out),
    # then refuses; level counts every word held.
    out, samples = drive(DP16KDFIFO(8, depth), words, 1.0, 0.0, seed=0, cycles=60)
    levels = [lv for lv, _ in samples]
    assert max(levels) == depth + q and not samples[-1][1], samples[-5:]
    assert out == words[:depth + q], "the drain returns the words held, in order"
    # Both sides every clock: one word a clock through, after the start.
    fifo = DP16KDFIFO(8, depth)
    got = []

    async def bench(ctx):
        ctx.set(fifo.w_en, 1)
        ctx.set(fifo.r_en, 1)
        for c in range(200):
            ctx.set(fifo.w_data, c % 256)
            _, _, r_rdy, r_data = await ctx.tick().sample(fifo.r_rdy, fifo.r_data)
            got.append(r_data if r_rdy else None)

    run_simulation(fifo, [bench], max_cycles=300, name="fifo_rate")
    first = next(i for i, v in enumerate(got) if v is not None)
    assert first == 5, f"first word out on clock {first}"
    assert None not in got[first:], "a gap in the flow"
    assert got[first:first + 10] == list(range(10))


def test_reads_like_sync_fifo_buffered(model):
    # The same random pacing on both: the same words in the same order (the DP16KD FIFO
    # may hold up to QUEUE more words and deliver a few clocks later).
    words = np.random.default_rng(3).integers(0, 256, 500)
    a, _ = drive(DP16KDFIFO(8, 64), words, 0.6, 0.5, seed=9, cycles=1200)
    b, _ = drive(SyncFIFOBuffered(width=8, depth=64), words, 0.6, 0.5, seed=9, cycles=1200)
    assert a == b == words.tolist()


def test_rejects_bad_sizes():
    with pytest.raises(ValueError, match="power of two"):
        DP16KDFIFO(8, 3000)
    with pytest.raises(ValueError, match="width"):
        DP16KDFIFO(40, 1024)
