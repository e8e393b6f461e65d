// Fast whole-recording testbench of the EventPipeline top level (Verilator C++).
//
// Built by evcollide.sim.fastsim with the exported Verilog (module "top", prefix Vtop) and a
// generated harness_config.h naming the port widths. It reads commands from stdin and answers
// on stdout, so one process can simulate a whole recording continuously (windows ping-pong as
// in hardware) while the host feeds it window by window or all at once.
//
// Protocol (little-endian 32-bit words; "u64" is two words, low first; payloads are
// ceil(bits / 32) words, low word first):
//   1 EVENTS  n, then n x (u64 due_cycle, IN_NW payload words)   queue input items
//   2 COEFFS  n, then n x COEFF_NW payload words                  queue coefficient sets
//   3 MODE    score, count_min                                     run-time inputs
//   4 RUN     u64 target_windows, u64 max_cycles, flags            simulate, then answer
//             runs until target_windows MASK_PIXELS words have left in total (since the last
//             reset) and, with flags bit 0, until the input queue is empty too; gives up after
//             max_cycles clocks of this RUN (status 1).
//   5 RESET   cycles                                               rst high for that many clocks
//   0 QUIT
// Answer to RUN: magic 0x50534552, status, u64 cycle, u64 stall_cycles, u64 coeff_wait_cycles,
//   u64 cpu_ns (CPU time of this RUN's simulation loop),
//   u64 n_out,  n_out  x (u64 cycle, OUT_NW words)      output transfers since the last answer
//   u64 n_in,   n_in   x u64 cycle, n_in x u64 wait     input transfers (queue order) and the
//                                                        clocks each was valid and not ready
//   u64 n_cell, n_cell x (u64 seq, CELL_NW words)        non-zero scanned cells (probes)
//   u64 n_bit,  n_bit  x u64 seq                         set score bits (probes)
//   u64 cell_seq, u64 bit_seq                            probe counts since the last reset
//   u64 addr_errors                                      cells whose address was not
//                                                        (cell index mod PIXELS): out of step
//   HAS_FRONT_END builds only (the EVT 3.0 word-input top, evcollide.sim.evt3_top; the input
//   items are then 16-bit words):
//   u64 n_ev,   n_ev   x EVENT_NW words                  events the time clamp passed on
//   u64 n_snap, n_snap x COUNTERS_NW words               the counters port on the clock of
//                                                        each MASK_PIXELS output word
// Clock model: inputs are set, the model settles with clk low (ready/valid/probes sampled:
// a transfer happens on this edge iff valid & ready), then the rising edge. Cycle 0 is the
// first clock after reset. stall_cycles counts clocks with an input item valid and not ready.

#include <ctime>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <vector>

#include "Vtop.h"
#include "verilated.h"
#include "harness_config.h"

#ifndef HAS_FRONT_END
#define HAS_FRONT_END 0
#endif

// Verilator mangles a double underscore in a port name ("__" -> "___05F").
#define I_STREAM_PAYLOAD i_stream___05Fpayload
#define I_STREAM_VALID i_stream___05Fvalid
#define I_STREAM_READY i_stream___05Fready
#define I_COEFF_PAYLOAD i_coeff___05Fpayload
#define I_COEFF_VALID i_coeff___05Fvalid
#define I_COEFF_READY i_coeff___05Fready
#define O_STREAM_PAYLOAD o_stream___05Fpayload
#define O_STREAM_VALID o_stream___05Fvalid
#define O_STREAM_READY o_stream___05Fready

#define NW(bits) (((bits) + 31) / 32)
static const int IN_NW = NW(IN_BITS);
static const int COEFF_NW = NW(COEFF_BITS);
static const int OUT_NW = NW(OUT_BITS);
#if HAS_PROBES
static const int CELL_NW = NW(CELL_BITS);
#endif
#if HAS_FRONT_END
static const int EVENT_NW = NW(EVENT_BITS);
static const int COUNTERS_NW = NW(COUNTERS_BITS);
#endif

// ---- port access: one overload per Verilator port type ----------------------------------
static inline void put(CData& p, const uint32_t* w) { p = (CData)w[0]; }
static inline void put(SData& p, const uint32_t* w) { p = (SData)w[0]; }
static inline void put(IData& p, const uint32_t* w) { p = (IData)w[0]; }
static inline void put(QData& p, const uint32_t* w) { p = (QData)w[0] | ((QData)w[1] << 32); }
template <std::size_t N> static inline void put(VlWide<N>& p, const uint32_t* w) {
    for (std::size_t i = 0; i < N; i++) p[i] = w[i];
}
static inline void get(CData p, uint32_t* w) { w[0] = p; }
static inline void get(SData p, uint32_t* w) { w[0] = p; }
static inline void get(IData p, uint32_t* w) { w[0] = p; }
static inline void get(QData p, uint32_t* w) { w[0] = (uint32_t)p; w[1] = (uint32_t)(p >> 32); }
template <std::size_t N> static inline void get(const VlWide<N>& p, uint32_t* w) {
    for (std::size_t i = 0; i < N; i++) w[i] = p[i];
}

// ---- stdin / stdout ---------------------------------------------------------------------
static bool rd(void* buf, size_t words) {
    return fread(buf, 4, words, stdin) == words;
}
static uint32_t rd32() {
    uint32_t v;
    if (!rd(&v, 1)) exit(0);  // the host closed the pipe: end quietly
    return v;
}
static uint64_t rd64() {
    uint64_t lo = rd32();
    uint64_t hi = rd32();
    return lo | (hi << 32);
}
static std::vector<uint32_t> obuf;
static inline void w32(uint32_t v) { obuf.push_back(v); }
static inline void w64(uint64_t v) {
    obuf.push_back((uint32_t)v);
    obuf.push_back((uint32_t)(v >> 32));
}
static void flush_out() {
    if (!obuf.empty() && fwrite(obuf.data(), 4, obuf.size(), stdout) != obuf.size()) exit(3);
    fflush(stdout);
    obuf.clear();
}

struct Item { uint64_t due; uint32_t w[IN_NW]; };
struct Coeff { uint32_t w[COEFF_NW]; };

int main(int argc, char** argv) {
    Verilated::commandArgs(argc, argv);
    Vtop* top = new Vtop;
    std::deque<Item> items;
    std::deque<Coeff> coeffs;
    std::vector<uint64_t> out_cyc, in_cyc, in_wait, cell_seq_v, bit_seq_v;
    uint64_t head_wait = 0;  // clocks the head input item has been valid and not taken
    std::vector<uint32_t> out_w, cell_w, inbuf;
    uint64_t cycle = 0, stalls = 0, cstalls = 0, windows = 0;
    uint64_t cell_seq = 0, bit_seq = 0, addr_errors = 0;
    uint32_t score = 0, count_min = 1;
    uint32_t ow[OUT_NW];
#if HAS_FRONT_END
    std::vector<uint32_t> fe_ev, fe_snap;
    uint64_t n_fe_ev = 0, n_fe_snap = 0;
#endif

    auto clock = [&](int rst) {
        top->rst = rst;
        top->clk = 0;
        top->eval();
        top->clk = 1;
        top->eval();
    };
    top->I_STREAM_VALID = 0;
    top->I_COEFF_VALID = 0;
    top->O_STREAM_READY = 1;
    for (int i = 0; i < 4; i++) clock(1);
    top->rst = 0;

    for (;;) {
        uint32_t cmd = rd32();
        if (cmd == 0) break;
        if (cmd == 1) {
            // One read for the whole batch (a read per item cost 6% of the run time).
            uint32_t n = rd32();
            const size_t rec = 2 + IN_NW;
            inbuf.resize((size_t)n * rec);
            if (n && !rd(inbuf.data(), inbuf.size())) return 2;
            for (uint32_t i = 0; i < n; i++) {
                const uint32_t* r = &inbuf[(size_t)i * rec];
                Item it;
                it.due = (uint64_t)r[0] | ((uint64_t)r[1] << 32);
                for (int j = 0; j < IN_NW; j++) it.w[j] = r[2 + j];
                items.push_back(it);
            }
        } else if (cmd == 2) {
            uint32_t n = rd32();
            inbuf.resize((size_t)n * COEFF_NW);
            if (n && !rd(inbuf.data(), inbuf.size())) return 2;
            for (uint32_t i = 0; i < n; i++) {
                Coeff c;
                for (int j = 0; j < COEFF_NW; j++) c.w[j] = inbuf[(size_t)i * COEFF_NW + j];
                coeffs.push_back(c);
            }
        } else if (cmd == 3) {
            score = rd32();
            count_min = rd32();
        } else if (cmd == 5) {
            uint32_t n = rd32();
            top->I_STREAM_VALID = 0;
            top->I_COEFF_VALID = 0;
            for (uint32_t i = 0; i < n; i++) clock(1);
            top->rst = 0;
            items.clear();
            coeffs.clear();
            head_wait = 0;
            windows = 0;
            cycle = 0;
            cell_seq = 0;
            bit_seq = 0;
            addr_errors = 0;
        } else if (cmd == 4) {
            uint64_t target = rd64();
            uint64_t budget = rd64();
            uint32_t flags = rd32();
            bool drain = flags & 1;
            uint32_t status = 0;
            uint64_t start = cycle;
            timespec ts0, ts1;
            clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts0);
            top->score = score;
            top->count_min = count_min;
            bool in_loaded = false, c_loaded = false;
            while (windows < target || (drain && !items.empty())) {
                if (cycle - start >= budget) { status = 1; break; }
                // Inputs for this clock.
                bool in_v = !items.empty() && items.front().due <= cycle;
                if (in_v && !in_loaded) {
                    put(top->I_STREAM_PAYLOAD, items.front().w);
                    in_loaded = true;
                }
                top->I_STREAM_VALID = in_v;
                bool c_v = !coeffs.empty();
                if (c_v && !c_loaded) {
                    put(top->I_COEFF_PAYLOAD, coeffs.front().w);
                    c_loaded = true;
                }
                top->I_COEFF_VALID = c_v;
                top->clk = 0;
                top->eval();
                // Sample: what transfers on this edge.
#if HAS_IN_READY
                bool in_x = in_v && top->I_STREAM_READY;
#else
                bool in_x = in_v;
#endif
                if (in_v && !in_x) { stalls++; head_wait++; }
                bool c_x = c_v && top->I_COEFF_READY;
                if (top->coeff_wait) cstalls++;
                if (top->O_STREAM_VALID) {
                    get(top->O_STREAM_PAYLOAD, ow);
                    out_cyc.push_back(cycle);
                    for (int i = 0; i < OUT_NW; i++) out_w.push_back(ow[i]);
                    if (((ow[0] >> KIND_LSB) & ((1u << KIND_BITS) - 1)) == KIND_LAST) {
                        windows++;
#if HAS_FRONT_END
                        uint32_t cw[COUNTERS_NW];
                        get(top->counters, cw);
                        for (int i = 0; i < COUNTERS_NW; i++) fe_snap.push_back(cw[i]);
                        n_fe_snap++;
#endif
                    }
                }
#if HAS_FRONT_END
                if (top->probe_event_valid) {
                    uint32_t ew[EVENT_NW];
                    get(top->probe_event, ew);
                    for (int i = 0; i < EVENT_NW; i++) fe_ev.push_back(ew[i]);
                    n_fe_ev++;
                }
#endif
#if HAS_PROBES
                if (top->probe_cell_valid) {
                    uint32_t cw[CELL_NW];
                    get(top->probe_cell, cw);
                    bool nz = false;
                    for (int i = 0; i < CELL_NW; i++) nz |= cw[i] != 0;
                    // Scan order check: the k-th cell of a scan is address k (raster order).
                    if ((uint64_t)top->probe_addr != cell_seq % PIXELS) addr_errors++;
                    if (nz) {
                        cell_seq_v.push_back(cell_seq);
                        for (int i = 0; i < CELL_NW; i++) cell_w.push_back(cw[i]);
                    }
                    cell_seq++;
                }
                if (top->probe_bit_valid) {
                    if (top->probe_bit) bit_seq_v.push_back(bit_seq);
                    bit_seq++;
                }
#endif
                top->clk = 1;
                top->eval();
                if (in_x) {
                    in_cyc.push_back(cycle);
                    in_wait.push_back(head_wait);
                    head_wait = 0;
                    items.pop_front();
                    in_loaded = false;
                }
                if (c_x) { coeffs.pop_front(); c_loaded = false; }
                cycle++;
            }
            top->I_STREAM_VALID = 0;
            top->I_COEFF_VALID = 0;
            clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts1);
            uint64_t cpu_ns = (uint64_t)(ts1.tv_sec - ts0.tv_sec) * 1000000000ull
                              + (uint64_t)(ts1.tv_nsec - ts0.tv_nsec);
            w32(0x50534552u);
            w32(status);
            w64(cycle);
            w64(stalls);
            w64(cstalls);
            w64(cpu_ns);
            w64(out_cyc.size());
            for (size_t i = 0; i < out_cyc.size(); i++) {
                w64(out_cyc[i]);
                for (int j = 0; j < OUT_NW; j++) w32(out_w[i * OUT_NW + j]);
            }
            w64(in_cyc.size());
            for (uint64_t c : in_cyc) w64(c);
            for (uint64_t c : in_wait) w64(c);
#if HAS_PROBES
            w64(cell_seq_v.size());
            for (size_t i = 0; i < cell_seq_v.size(); i++) {
                w64(cell_seq_v[i]);
                for (int j = 0; j < CELL_NW; j++) w32(cell_w[i * CELL_NW + j]);
            }
            w64(bit_seq_v.size());
            for (uint64_t s : bit_seq_v) w64(s);
#else
            w64(0);
            w64(0);
#endif
            w64(cell_seq);
            w64(bit_seq);
            w64(addr_errors);
#if HAS_FRONT_END
            w64(n_fe_ev);
            for (uint32_t v : fe_ev) w32(v);
            w64(n_fe_snap);
            for (uint32_t v : fe_snap) w32(v);
            fe_ev.clear(); fe_snap.clear();
            n_fe_ev = 0; n_fe_snap = 0;
#endif
            flush_out();
            out_cyc.clear(); out_w.clear(); in_cyc.clear(); in_wait.clear();
            cell_seq_v.clear(); cell_w.clear(); bit_seq_v.clear();
        } else {
            fprintf(stderr, "harness: unknown command %u\n", cmd);
            return 2;
        }
    }
    top->final();
    delete top;
    return 0;
}
