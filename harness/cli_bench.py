"""`penumbra bench`: rasterizer throughput, technique render times, ground-truth speed."""
from __future__ import annotations

import json

from .cli_common import UserError, activate_mitsuba


def cmd_bench(args) -> int:
    from .bench import CASES, MODES, bench_raster

    if args.what == "ground-truth":
        return _bench_ground_truth(args)
    if args.what == "techniques":
        return _bench_techniques(args)
    if args.what != "raster":
        raise UserError(f"bench: unknown benchmark '{args.what}' (known: raster, techniques, ground-truth)")
    if not 16 <= args.res <= 8192:
        raise UserError(f"--res {args.res}: must be between 16 and 8192")
    if args.repeats < 1:
        raise UserError(f"--repeats {args.repeats}: must be at least 1")
    cases = args.case or list(CASES)
    for c in cases:
        if c not in CASES:
            raise UserError(f"--case {c}: unknown (known: {', '.join(CASES)})")

    def show(row):
        if not args.json:
            print(f"{row['case']:<10} {row['mode']:<7} {row['res']}²  {row['ms_median']:8.2f} ms  "
                  f"{row['fragments_per_s'] / 1e6:8.1f} Mfrag/s  ({row['triangles']} tris, "
                  f"{row['threads']} threads, median of {row['repeats']})", flush=True)

    rows = bench_raster(args.res, args.repeats, cases, MODES, progress=show)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


def _bench_res(args) -> int:
    """--res for the 512²-specified benchmarks: 512 unless the user asked for another size."""
    if not 16 <= args.res <= 4096:
        raise UserError(f"--res {args.res}: must be between 16 and 4096")
    return 512 if args.res == 1024 else args.res  # 1024 is --res's default (for bench raster)


def _bench_techniques(args) -> int:
    from .bench import bench_techniques

    res = _bench_res(args)

    def show(row):
        if not args.json:
            extra = f"  ({row['ratio']:.2f}× one render of {row['single_render_ms']:.1f} ms)" if "ratio" in row else ""
            print(f"{row['case']:<26} {row['scene']:<18} {row['res']}²  {row['ms_median']:8.1f} ms{extra}", flush=True)

    rows = bench_techniques(res, repeats=min(args.repeats, 10), progress=show)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


def _bench_ground_truth(args) -> int:
    from .bench import bench_ground_truth

    res = _bench_res(args)
    mi, _ = activate_mitsuba()

    def show(row):
        if not args.json:
            print(f"{row['case']:<12} {row['variant']:<12} {row['res']}²  {row['s_median']:8.3f} s  "
                  f"{row['samples_per_s'] / 1e6:8.2f} M samples/s  ({row['samples_per_pixel']} per pixel, "
                  f"median of {row['repeats']})", flush=True)

    rows = bench_ground_truth(mi, res, repeats=min(args.repeats, 5), progress=show)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0
