"""``evcollide bench``: throughput figures measured in one run, as ratios where machines are
noisy. Each part is added by the issue that builds the part it measures."""

from __future__ import annotations

import json
import platform
from pathlib import Path

__all__ = ["run_bench"]


def run_bench(args) -> int:
    results: dict = {"machine": platform.machine(), "python": platform.python_version()}
    from evcollide.host.cluster import benchmark_cluster
    sizes = (3000, 10000) if args.quick else (3000, 10000, 21000)
    cl = benchmark_cluster(n_pixels_list=sizes)
    results["cluster"] = cl["masks"]
    results["cluster_speedup_vs_sklearn"] = cl["cluster_speedup_vs_sklearn"]
    print("clustering (exact fast path vs scikit-learn DBSCAN, same masks, same run):")
    for m in cl["masks"]:
        print(f"  {m['pixels']:6d} px: fast {m['fast_ms']:8.2f} ms, sklearn {m['sklearn_ms']:8.1f}"
              f" ms, speed-up {m['speedup']:6.1f}x")
    print("  cluster_speedup_vs_sklearn (masks >= 10k px): "
          f"{cl['cluster_speedup_vs_sklearn']:.1f}x")
    try:
        from evcollide.host.bench_golden import bench_golden
    except ImportError:
        bench_golden = None
    if bench_golden is not None:
        g = bench_golden(quick=args.quick)
        results.update(g)
        print("golden model:")
        for k, v in g.items():
            if isinstance(v, (int, float)):
                print(f"  {k}: {v:,.3f}" if isinstance(v, float) else f"  {k}: {v:,}")
    try:
        from evcollide.sim.bench_rtl import bench_rtl
    except ImportError:
        bench_rtl = None
    if bench_rtl is not None:
        r = bench_rtl(quick=args.quick)
        results.update(r)
        print("RTL (simulated):")
        for k, v in r.items():
            if isinstance(v, (int, float)):
                print(f"  {k}: {v:,.3f}" if isinstance(v, float) else f"  {k}: {v:,}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0
