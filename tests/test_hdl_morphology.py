"""Erode4x4 / RankErode4x4 / Dilate4x4 against their golden twins, bit-exact, several frames
back to back.

Every test runs both forms of the line buffer: combinational (rows up to
``REGISTERED_FROM`` columns) and registered read address and write (wider rows: the board's
form, every width), by setting the threshold above and below the test widths."""

import numpy as np
import pytest

from evcollide.golden.morphology import dilate4x4, erode4x4, rank_erode4x4
from evcollide.hdl.morphology import Dilate4x4, Erode4x4, RankErode4x4, _Morph4x4
from evcollide.hdl.testbench import Pacing, run_simulation, stream_collect, stream_send


def _rank(k):
    return (lambda w, h: RankErode4x4(w, h, k)), (lambda m: rank_erode4x4(m, k))


BLOCKS = {"erode": (Erode4x4, erode4x4), "dilate": (Dilate4x4, dilate4x4),
          "rank12": _rank(12), "rank1": _rank(1), "rank15": _rank(15), "rank5": _rank(5)}
KINDS = ["erode", "dilate", "rank12"]


@pytest.fixture(params=["combinational", "registered"], autouse=True)
def line_buffer_form(request, monkeypatch):
    monkeypatch.setattr(_Morph4x4, "REGISTERED_FROM",
                        1 if request.param == "registered" else 1 << 30)
    return request.param


def run_frames(kind, frames, width, height, src=None, snk=None, gap=0):
    """Stream ``frames`` through the block; returns the output frames and transfer cycles."""
    block, _ = BLOCKS[kind]
    dut = block(width, height)
    bits = [int(b) for f in frames for b in f.ravel()]
    out_count = len(bits)

    async def producer(ctx):
        for k, f in enumerate(frames):
            await stream_send(ctx, dut.i_stream, [int(b) for b in f.ravel()], src)
            if gap:
                await ctx.tick().repeat(gap)

    got = {}

    async def consumer(ctx):
        got["t"] = await stream_collect(ctx, dut.o_stream, count=out_count, pacing=snk)

    cycles = run_simulation(dut, [producer, consumer], max_cycles=20 * out_count + 1000,
                            name=f"morph_{kind}")
    flat = np.array(got["t"].payloads, dtype=bool)
    return flat.reshape(len(frames), height, width), got["t"].cycles, cycles


def check_equal(kind, frames, outs):
    _, twin = BLOCKS[kind]
    for k, (f, o) in enumerate(zip(frames, outs)):
        exp = twin(f)
        if not np.array_equal(exp, o):
            r, c = np.argwhere(exp != o)[0]
            raise AssertionError(f"{kind} frame {k}: pixel (row {r}, col {c}) is {int(o[r, c])}, "
                                 f"golden {int(exp[r, c])}; {int((exp != o).sum())} differ")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("width,height", [(2, 2), (3, 2), (2, 5), (5, 4), (16, 12)])
def test_random_frames_full_rate(kind, width, height):
    rng = np.random.default_rng(width * 100 + height)
    frames = [rng.random((height, width)) < d for d in (0.5, 0.85, 0.15, 1.0, 0.0)]
    outs, _, _ = run_frames(kind, frames, width, height)
    check_equal(kind, frames, outs)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", [1, 2])
def test_idles_and_backpressure(kind, seed):
    width, height = 7, 6
    rng = np.random.default_rng(seed)
    frames = [rng.random((height, width)) < 0.6 for _ in range(4)]
    outs, _, _ = run_frames(kind, frames, width, height, src=Pacing(0.3, 3, seed),
                            snk=Pacing(0.4, 4, seed + 10))
    check_equal(kind, frames, outs)


@pytest.mark.parametrize("kind", KINDS)
def test_sink_paused_for_whole_rows(kind):
    width, height = 8, 6
    rng = np.random.default_rng(7)
    frames = [rng.random((height, width)) < 0.7 for _ in range(3)]
    outs, _, _ = run_frames(kind, frames, width, height, snk=Pacing(0.05, 3 * width, 3))
    check_equal(kind, frames, outs)


@pytest.mark.parametrize("kind", ["erode", "dilate", "rank12", "rank1", "rank15", "rank5"])
def test_exhaustive_3x3_frames(kind):
    # Every 3x3 binary frame (512 of them), back to back: all border cases of the kernel.
    codes = np.arange(512)
    frames = [((codes[k] >> np.arange(9)) & 1).astype(bool).reshape(3, 3) for k in codes]
    outs, _, _ = run_frames(kind, frames, 3, 3)
    check_equal(kind, frames, outs)


@pytest.mark.parametrize("kind", KINDS)
def test_throughput_and_latency(kind):
    width, height = 16, 12
    rng = np.random.default_rng(5)
    frames = [rng.random((height, width)) < 0.5 for _ in range(3)]
    outs, cyc, _ = run_frames(kind, frames, width, height)
    check_equal(kind, frames, outs)
    n = width * height
    # Back-to-back frames at one pixel a clock: outputs k and k+1 one clock apart throughout,
    # output (0, 0) one clock after input (1, 1), which transfers on clock width + 2.
    gaps = np.diff(cyc)
    assert (gaps == 1).all(), f"{kind}: output gap of {gaps.max()} at output {int(gaps.argmax())}"
    extra = 2 if kind.startswith("rank") else 0    # the rank erosion: its pipe and FIFO
    assert cyc[0] == width + 3 + extra, f"{kind}: first output on cycle {cyc[0]}"
    assert cyc[-1] - cyc[0] == 3 * n - 1


@pytest.mark.parametrize("kind", KINDS)
def test_last_rows_flushed_without_next_frame(kind):
    width, height = 6, 4
    rng = np.random.default_rng(11)
    frames = [rng.random((height, width)) < 0.5 for _ in range(2)]
    outs, cyc, _ = run_frames(kind, frames, width, height, gap=50)
    check_equal(kind, frames, outs)
    # The first frame's last pixel leaves width + 2 clocks after its last input (clock n).
    n = width * height
    extra = 2 if kind.startswith("rank") else 0
    assert cyc[n - 1] == n + width + 2 + extra, f"{kind}: frame 0 ends on cycle {cyc[n - 1]}"


@pytest.mark.parametrize("bad", [1, 0, -3])
def test_rejects_small_frames(bad):
    with pytest.raises(ValueError, match=r"Erode4x4 width must be >= 2, not "):
        Erode4x4(bad, 4)
    with pytest.raises(TypeError, match=r"Dilate4x4 height must be an int, not 2.0"):
        Dilate4x4(4, 2.0)


def test_rank_erosion_rejects_ranks_outside_1_to_15():
    with pytest.raises(ValueError, match=r"RankErode4x4 k must be <= 15, not 16"):
        RankErode4x4(4, 4, 16)
    with pytest.raises(ValueError, match=r"RankErode4x4 k must be >= 1, not 0"):
        RankErode4x4(4, 4, 0)


def test_rank_erosion_on_a_sparse_band():
    # a 4 px band with holes (one pixel in five clear): rank 12 keeps its middle, the AND of 16
    # keeps nothing; the golden twin is the same function the model runs
    width, height = 24, 12
    band = np.zeros((height, width), dtype=bool)
    band[4:8, 2:22] = True
    band[5, 4::5] = False
    band[6, 6::5] = False
    outs, _, _ = run_frames("rank12", [band], width, height)
    check_equal("rank12", [band], outs)
    assert outs[0][5:7, 6:20].any() and not erode4x4(band).any()


@pytest.mark.parametrize("paced", [False, True])
def test_rank_erosion_takes_each_frames_rank(paced):
    # ranks on i_k, one per frame: back-to-back frames (the last row of one flushed while the
    # next frame's first row and rank come in) each eroded at its own rank
    width, height = 7, 5
    rng = np.random.default_rng(3)
    ranks = [12, 3, 15, 1, 8, 12, 6]
    frames = [rng.random((height, width)) < d for d in (0.8, 0.3, 0.9, 0.1, 0.6, 0.95, 0.5)]
    dut = RankErode4x4(width, height, None)
    src = Pacing(0.3, 3, 1) if paced else None
    snk = Pacing(0.4, 9, 2) if paced else None

    async def producer(ctx):
        for f in frames:
            await stream_send(ctx, dut.i_stream, [int(b) for b in f.ravel()], src)

    async def ranker(ctx):
        await stream_send(ctx, dut.i_k, ranks, Pacing(0.5, 20, 4) if paced else None)

    got = {}

    async def consumer(ctx):
        got["t"] = await stream_collect(ctx, dut.o_stream, count=width * height * len(frames),
                                        pacing=snk)

    run_simulation(dut, [producer, ranker, consumer], max_cycles=20_000, name="rank_ik")
    outs = np.array(got["t"].payloads, dtype=bool).reshape(len(frames), height, width)
    for n, (f, k, o) in enumerate(zip(frames, ranks, outs)):
        assert np.array_equal(o, rank_erode4x4(f, k)), f"frame {n} at rank {k}"
