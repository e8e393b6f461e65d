#!/usr/bin/env python3
"""Where the golden model's detections differ from the float reference's, and whether wider
fixed-point formats change that: per case of the golden-accuracy report at a stated or peak
rate, for the model as built and for variants (more fraction bits in the whole warp datapath,
a finer time step), the events warped to another pixel, the score-mask and mask pixels that
differ, and the windows whose detections are identical.

    python scripts/golden_mismatch.py                      # default profile, 10 rad/s cases
    python scripts/golden_mismatch.py --profile still --cases "rpg shapes"

A row whose score masks differ by a pixel or two while the masks differ by tens is the
opening's amplification: a rank erosion (k of 16) keeps a 4x4 block on one more set pixel, and
the dilation paints 16 around it. Runtime: about two minutes per variant on one core.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from evcollide.host.errors import InputError

#: the variants measured by default (``warp+K`` takes any K)
VARIANTS = ("base", "warp+4", "time12")


def _overrides(name: str, cfg) -> dict | None:
    from evcollide.golden.config import CoeffFormat
    if name == "base":
        return None
    if name == "time12":
        return {"time_bits": 12}
    if name.startswith("warp+"):
        k = int(name[5:])
        w = cfg.warp

        def f(c):
            return CoeffFormat(c.int_bits, c.frac_bits + k)
        return {"warp": dataclasses.replace(
            w, coord_frac=w.coord_frac + k, a=f(w.a), b=f(w.b), c=f(w.c), d=f(w.d), p=f(w.p),
            q=f(w.q), g_frac=w.g_frac + k, vel_frac=w.vel_frac + k)}
    raise InputError.option("--variants", f"unknown variant {name!r} (base, warp+K, time12)")


def _case_rows(case, params, variant: str) -> dict:
    """One case's totals for one variant, from :func:`host.accuracy.compare_engines`."""
    from evcollide.golden.config import PipelineConfig
    from evcollide.host.accuracy import compare_engines
    rec, cam = case.open()
    ov = _overrides(variant, PipelineConfig.from_params(params, cam))
    r = compare_engines(rec, cam, case.omega(rec, cam, params.window_us), params, case.windows,
                        warp=case.warp, golden_overrides=ov)
    pw = r["per_window"]
    with_det = [w for w in pw if w["detections_float"] or w["detections_golden"]]
    return {"windows": r["windows"], "events": r["in_frame"],
            "moved": r["in_frame"] - r["identical"],
            "score_px": sum(w["score_pixels_differ"] for w in pw),
            "mask_px": sum(w["mask_pixels_differ"] for w in pw),
            "amplified": sum(0 < w["score_pixels_differ"] <= 2 and w["mask_pixels_differ"] >= 8
                             for w in pw),
            "det_windows": len(with_det),
            "det_same": sum(w["detections_same"] for w in with_det)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="default", help="profile (default: %(default)s)")
    ap.add_argument("--rate", type=float, default=10.0, help="stated / peak rate, rad/s")
    ap.add_argument("--cases", default=None,
                    help="only the cases whose name contains this text")
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help="comma-separated: base, warp+K (K more fraction bits in every warp "
                         "format), time12 (default: %(default)s)")
    args = ap.parse_args(argv)
    from evcollide.golden.params import PROFILES
    from evcollide.host.accuracy import report_cases
    try:
        if args.profile not in PROFILES:
            raise InputError.option("--profile", f"unknown profile {args.profile!r}")
        params = PROFILES[args.profile]
        variants = [v.strip() for v in args.variants.split(",") if v.strip()]
        cases = [c for c in report_cases(rate=args.rate)
                 if ("stated" in c.group or "fast object" in c.group)
                 and (args.cases is None or args.cases in c.name)]
        if not cases:
            raise InputError.option("--cases", f"no case matches {args.cases!r}")
        print(f"profile {args.profile}, {args.rate:g} rad/s: events on another pixel, "
              f"differing score-mask / mask pixels, windows where 1-2 score pixels became "
              f"8 or more mask pixels, windows with identical detections of those with any")
        print()
        print("| case | variant | windows | events on another pixel | score px | mask px | "
              "amplified windows | identical detections |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
        sums: dict = {}
        for case in cases:
            for v in variants:
                r = _case_rows(case, params, v)
                s = sums.setdefault(v, dict.fromkeys(r, 0))
                for k in r:
                    s[k] += r[k]
                print(f"| {case.name} | {v} | {r['windows']} | {r['moved']:,} of "
                      f"{r['events']:,} | {r['score_px']} | {r['mask_px']} | {r['amplified']} "
                      f"| {r['det_same']} / {r['det_windows']} |", flush=True)
        for v, r in sums.items():
            print(f"| **all** | {v} | {r['windows']} | {r['moved']:,} of {r['events']:,} | "
                  f"{r['score_px']} | {r['mask_px']} | {r['amplified']} | {r['det_same']} / "
                  f"{r['det_windows']} |")
    except InputError as e:
        print(f"golden_mismatch: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
