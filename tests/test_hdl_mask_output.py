"""MaskOutput against golden.model.MaskOutput: set pixels, status record, saturation, framing."""

import numpy as np
import pytest

from evcollide.golden.config import PipelineConfig
from evcollide.golden.model import MaskOutput as GoldenOut
from evcollide.hdl.codec import decode_mask_words
from evcollide.hdl.layouts import STATUS_WORDS, MaskWordKind, layouts
from evcollide.hdl.mask_output import MaskOutput
from evcollide.hdl.testbench import Pacing, run_simulation, stream_collect, stream_send


def run_out(cfg, recs, masks, src=None, snk=None):
    dut = MaskOutput(cfg)
    lay = layouts(cfg)
    consts = [lay.window_info.const(r) for r in recs]
    bits = [int(b) for m_ in masks if m_ is not None for b in m_.ravel()]
    n_words = sum(14 - 2 + (0 if m_ is None else int(m_.sum())) for m_ in masks)

    async def info_producer(ctx):
        await stream_send(ctx, dut.i_info, consts, Pacing(0.2, 30, 7))

    async def bit_producer(ctx):
        await stream_send(ctx, dut.i_stream, bits, src)

    got = {}

    async def consumer(ctx):
        got["t"] = await stream_collect(ctx, dut.o_stream, count=n_words, pacing=snk)

    run_simulation(dut, [info_producer, bit_producer, consumer],
                   max_cycles=30 * (len(bits) + n_words) + 1000, name="mask_output")
    return got["t"]


@pytest.mark.parametrize("status_bits", [32, 8])
def test_words_match_golden(status_bits):
    cfg = PipelineConfig(width=8, height=6, status_bits=status_bits)
    rng = np.random.default_rng(status_bits)
    top = cfg.status_max
    recs, masks = [], []
    for k in range(5):
        empty = k == 2
        mask = None if empty else rng.random((6, 8)) < [0.1, 0.9, 0, 0.5, 1.0][k]
        oof = int(rng.integers(0, 3 * top if k == 4 else 50))
        sat = int(rng.integers(0, 2 * top if k == 4 else 50))
        n = 0 if empty else int(rng.integers(1, cfg.pixels * cfg.count_max))
        stored = 0 if empty else int(rng.integers(1, n + 1))
        recs.append({"window": k, "events_in": min(n + oof, top),
                     "out_of_frame": min(oof, top), "saturated": min(sat, top),
                     "overflow": 3 * k, "stalls": 7 * k, "thr_fx": 0, "n": n,
                     "stored": stored,
                     "s": int(rng.integers(0, n * 100 + 1)), "mean_fx": int(rng.integers(0, 99)),
                     "k_fx": -1 if k == 1 else int(rng.integers(0, cfg.k_max)), "bank": k % 2,
                     "empty": int(empty)})
        masks.append(mask)
    tr = run_out(cfg, recs, masks, src=Pacing(0.3, 4, 1), snk=Pacing(0.3, 8, 2))
    wins = decode_mask_words(cfg, [p.as_bits() for p in tr.payloads])
    g = GoldenOut(cfg)
    assert [w.index for w in wins] == list(range(5))
    for k, (w, r, mask) in enumerate(zip(wins, recs, masks)):
        mk = np.zeros((6, 8), bool) if mask is None else mask
        exp_px = g.set_pixels(mk)
        assert np.array_equal(w.pixels, exp_px), f"window {k}: pixels differ"
        st = g.status(k, r["events_in"], r["out_of_frame"], r["saturated"], r["stored"], r["s"],
                      r["mean_fx"], r["k_fx"], mk)
        for _, name in STATUS_WORDS:
            if name is not None:
                assert w.status[name] == getattr(st, name), \
                    f"window {k}: {name} = {w.status[name]}, golden {getattr(st, name)}"
        assert (w.status["overflow"], w.status["stalls"]) == (3 * k, 7 * k)
    kinds = [p.kind for p in tr.payloads]
    assert kinds[0] == MaskWordKind.HEADER and kinds[-1] == MaskWordKind.MASK_PIXELS


def test_dense_mask_one_word_per_clock():
    cfg = PipelineConfig(width=8, height=6)
    mask = np.ones((6, 8), bool)
    rec = {"window": 0, "n": 5, "empty": 0}
    tr = run_out(cfg, [rec], [mask])
    cyc = np.array(tr.cycles)
    kinds = [p.kind for p in tr.payloads]
    pix = cyc[[k == MaskWordKind.PIXEL for k in kinds]]
    assert len(pix) == 48 and (np.diff(pix) == 1).all(), "a dense mask must stream unbroken"
