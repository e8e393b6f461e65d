"""StreamFIFO and StreamRegister: order, nothing lost or duplicated under random stalls, and
their rate when neither side pauses (one a clock; a StreamFIFO of depth 1 or 2 one every two)."""

from __future__ import annotations

import numpy as np
import pytest

from evcollide.hdl.streams import StreamFIFO, StreamRegister
from evcollide.hdl.testbench import Pacing, Transfers, run_simulation, stream_collect, \
    stream_send


def _through(dut, payloads, send: Pacing, recv: Pacing) -> Transfers:
    got = Transfers()
    sent: list[int] = []

    async def producer(ctx):
        await stream_send(ctx, dut.i_stream, payloads, send, cycles=sent)

    async def consumer(ctx):
        await stream_collect(ctx, dut.o_stream, count=len(payloads), pacing=recv, out=got)

    run_simulation(dut, [producer, consumer], max_cycles=20 * len(payloads) + 100,
                   name="streams")
    return got


@pytest.mark.parametrize("make,step", [(lambda: StreamRegister(8), 1),
                                       (lambda: StreamFIFO(8, 1), 2),
                                       (lambda: StreamFIFO(8, 2), 2),
                                       (lambda: StreamFIFO(8, 3), 1),
                                       (lambda: StreamFIFO(8, 4), 1)],
                         ids=["register", "fifo1", "fifo2", "fifo3", "fifo4"])
def test_stream_stage_keeps_order_under_stalls_and_its_rate_without(make, step):
    rng = np.random.default_rng(11)
    payloads = [int(v) for v in rng.integers(0, 256, 300)]
    for seed in range(3):
        got = _through(make(), payloads, Pacing(0.3, 3, seed), Pacing(0.4, 4, seed + 10))
        assert got.payloads == payloads, f"seed {seed}: payloads reordered, lost or doubled"
    got = _through(make(), payloads, Pacing.none(), Pacing.none())
    assert got.payloads == payloads
    steps = np.diff(got.cycles)
    assert (steps == step).all(), f"expected one every {step} clocks: gaps {sorted(set(steps))}"


def test_stream_register_rejects_a_bad_shape():
    with pytest.raises(TypeError, match="shape-castable"):
        StreamRegister("eight")
