"""Support3x3 (the raster-causal support filter before the 4x4 stages) against its golden twin,
bit for bit, several frames back to back, with idles and backpressure; the twin against
OpenCV."""

import numpy as np
import pytest

from evcollide.golden.morphology import support3x3
from evcollide.hdl.morphology import Support3x3
from evcollide.hdl.testbench import Pacing, run_simulation, stream_collect, stream_send


def run_frames(frames, width, height, k, src=None, snk=None, gap=0):
    dut = Support3x3(width, height, k)
    n_out = sum(f.size for f in frames)

    async def producer(ctx):
        for f in frames:
            await stream_send(ctx, dut.i_stream, [int(b) for b in f.ravel()], src)
            if gap:
                await ctx.tick().repeat(gap)

    got = {}

    async def consumer(ctx):
        got["t"] = await stream_collect(ctx, dut.o_stream, count=n_out, pacing=snk)

    run_simulation(dut, [producer, consumer], max_cycles=20 * n_out + 1000, name="support")
    flat = np.array(got["t"].payloads, dtype=bool)
    return flat.reshape(len(frames), height, width), got["t"].cycles


def check_equal(frames, outs, k):
    for n, (f, o) in enumerate(zip(frames, outs)):
        exp = support3x3(f, k)
        if not np.array_equal(exp, o):
            r, c = np.argwhere(exp != o)[0]
            raise AssertionError(f"k={k} frame {n}: pixel (row {r}, col {c}) is {int(o[r, c])}, "
                                 f"golden {int(exp[r, c])}; {int((exp != o).sum())} differ")


def test_golden_twin_equals_opencv():
    cv2 = pytest.importorskip("cv2")
    # the four neighbours before a pixel in raster order: W, NW, N, NE (anchor at the centre)
    kernel = np.array([[1, 1, 1], [1, 0, 0], [0, 0, 0]], np.float32)
    rng = np.random.default_rng(3)
    for shape in ((1, 1), (1, 7), (5, 1), (2, 2), (18, 24), (180, 240)):
        m = rng.random(shape) < 0.4
        n = cv2.filter2D(m.astype(np.uint8), cv2.CV_16S, kernel, borderType=cv2.BORDER_CONSTANT)
        for k in range(5):
            assert np.array_equal(support3x3(m, k), m & (n >= k)), (shape, k)
    # k = 0 is a copy; an isolated pixel goes at k = 1; a line keeps all but its first pixel
    line = np.zeros((5, 9), bool)
    line[2, 1:8] = True
    line[0, 0] = True
    assert np.array_equal(support3x3(line, 0), line)
    out = support3x3(line, 1)
    assert not out[0, 0] and not out[2, 1] and out[2, 2:8].all(), out.astype(int)
    # a vertical line likewise (its top pixel has no neighbour before it); a 2 x 2 block keeps
    # three pixels at k = 1, one (the last) at k = 3
    col = np.zeros((6, 3), bool)
    col[1:5, 1] = True
    assert support3x3(col, 1)[:, 1].tolist() == [False, False, True, True, True, False]
    sq = np.zeros((4, 4), bool)
    sq[1:3, 1:3] = True
    assert int(support3x3(sq, 1).sum()) == 3
    assert np.argwhere(support3x3(sq, 3)).tolist() == [[2, 2]]
    with pytest.raises(ValueError):
        support3x3(line, 5)


@pytest.mark.parametrize("width,height", [(2, 2), (3, 2), (2, 5), (5, 4), (16, 12)])
@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_random_frames_full_rate(width, height, k):
    rng = np.random.default_rng(width * 100 + height + k)
    frames = [rng.random((height, width)) < d for d in (0.5, 0.85, 0.15, 1.0, 0.0, 0.3)]
    outs, _ = run_frames(frames, width, height, k)
    check_equal(frames, outs, k)


@pytest.mark.parametrize("k", [1, 2, 4])
def test_exhaustive_3x3_frames(k):
    # Every 3x3 binary frame, back to back: all border cases of the window.
    codes = np.arange(512)
    frames = [((c >> np.arange(9)) & 1).astype(bool).reshape(3, 3) for c in codes]
    outs, _ = run_frames(frames, 3, 3, k)
    check_equal(frames, outs, k)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_idles_and_backpressure(seed):
    width, height = 7, 6
    rng = np.random.default_rng(seed)
    frames = [rng.random((height, width)) < 0.5 for _ in range(4)]
    outs, _ = run_frames(frames, width, height, 2, src=Pacing(0.3, 3, seed),
                         snk=Pacing(0.4, 4, seed + 10))
    check_equal(frames, outs, 2)
    # a sink paused for whole rows at a time
    outs, _ = run_frames(frames, width, height, 1, snk=Pacing(0.05, 3 * width, seed))
    check_equal(frames, outs, 1)


def test_throughput_and_latency():
    width, height = 16, 12
    rng = np.random.default_rng(5)
    frames = [rng.random((height, width)) < 0.5 for _ in range(3)]
    outs, cyc = run_frames(frames, width, height, 1)
    check_equal(frames, outs, 1)
    n = width * height
    # back-to-back frames at one pixel a clock, each output one clock after its input (the
    # first input transfers on clock 1): no row of latency, no flush
    gaps = np.diff(cyc)
    assert (gaps == 1).all(), f"output gap of {gaps.max()} at output {int(gaps.argmax())}"
    assert cyc[0] == 2, f"first output on cycle {cyc[0]}, not 2"
    assert cyc[-1] - cyc[0] == 3 * n - 1


@pytest.mark.parametrize("args,exc,msg", [
    ((1, 4, 1), ValueError, r"Support3x3 width must be >= 2, not 1"),
    ((4, 4, 0), ValueError, r"Support3x3 k must be >= 1, not 0"),
    ((4, 4, 5), ValueError, r"Support3x3 k must be <= 4, not 5"),
    ((4, 2.0, 1), TypeError, r"Support3x3 height must be an int, not 2.0"),
])
def test_rejects_bad_parameters(args, exc, msg):
    with pytest.raises(exc, match=msg):
        Support3x3(*args)
