"""`penumbra bench`: rasterizer throughput, technique render times, ground-truth speed,
whole runs of the default suite."""
from __future__ import annotations

import json

from .cli_common import UserError, activate_mitsuba, check_jobs


def cmd_bench(args) -> int:
    from .bench import CASES, MODES, bench_raster

    if args.what != "suite" and args.repeats is None:
        args.repeats = 10  # frames per row (ground-truth: at most 5 renders)
    if args.what == "ground-truth":
        if args.peer:
            raise UserError("--peer: only for bench raster and bench techniques (llvmpipe draws no ground truth)")
        return _bench_ground_truth(args)
    if args.what == "techniques":
        return _bench_techniques(args)
    if args.what == "suite":
        return _bench_suite(args)
    if args.jobs is not None:
        raise UserError("--jobs: only for bench suite")
    if args.what != "raster":
        raise UserError(f"bench: unknown benchmark '{args.what}' (known: raster, techniques, ground-truth, suite)")
    if args.res is None:
        args.res = 1024  # bench raster's default size
    if not 16 <= args.res <= 8192:
        raise UserError(f"--res {args.res}: must be between 16 and 8192")
    if args.repeats < 1:
        raise UserError(f"--repeats {args.repeats}: must be at least 1")
    cases = args.case or list(CASES)
    for c in cases:
        if c not in CASES:
            raise UserError(f"--case {c}: unknown (known: {', '.join(CASES)})")

    if args.peer:
        return _bench_raster_peer(args, cases)

    def show(row):
        if not args.json:
            print(f"{row['case']:<10} {row['mode']:<7} {row['res']}²  {row['ms_median']:8.2f} ms  "
                  f"{row['fragments_per_s'] / 1e6:8.1f} Mfrag/s  ({row['triangles']} tris, "
                  f"{row['threads']} threads, median of {row['repeats']})", flush=True)

    rows = bench_raster(args.res, args.repeats, cases, MODES, progress=show)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


def _peer_renderer() -> str:
    """The peer's GL renderer, or a UserError saying how to get it."""
    from . import peer

    ok, why = peer.available()
    if not ok:
        raise UserError(f"--peer: {why}")
    return why


def _bench_raster_peer(args, cases) -> int:
    """bench raster --peer: each row with llvmpipe's time and penumbra / llvmpipe."""
    from .bench import MODES
    from .peer import compare_raster

    renderer = _peer_renderer()
    if not args.json:
        print(f"peer: {renderer}; penumbra and llvmpipe frames alternate, medians of {args.repeats}", flush=True)

    def show(row):
        if not args.json:
            print(f"{row['case']:<10} {row['mode']:<7} {row['res']}²  penumbra {row['ms_median']:8.2f} ms  "
                  f"llvmpipe {row['peer_ms_median']:8.2f} ms  {row['peer_ratio']:6.2f}× llvmpipe  "
                  f"{row['fragments_per_s'] / 1e6:8.1f} Mfrag/s  ({row['triangles']} tris, "
                  f"{row['threads']} threads)", flush=True)

    rows = compare_raster(args.res, args.repeats, cases, MODES, progress=show)
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0


def _bench_res(args) -> int:
    """--res for the 512²-specified benchmarks: 512 unless the user gave one."""
    if args.res is None:
        return 512
    if not 16 <= args.res <= 4096:
        raise UserError(f"--res {args.res}: must be between 16 and 4096")
    return args.res


#: The issue's time targets: each technique's median over penumbra's forward one (the
#: technique rows), and penumbra's forward over llvmpipe's (the "forward (llvmpipe)" row).
FORWARD_TARGETS = {
    "planar": 2.0, "shadow_texture": 2.0, "shadow_map": 2.5, "shadow_volume": 3.0, "mirror": 2.5,
    "cubemap": 1.5, "spheremap": 1.5, "equirect": 1.5, "multi_light": 20.0,
}
PEER_TARGET = 1.0


def _verdict(value: float, target: float) -> str:
    return f"target ≤ {target:g}×: {'met' if value <= target else 'missed'}"


def _bench_techniques(args) -> int:
    from .bench import bench_techniques

    res = _bench_res(args)
    if args.repeats < 1:
        raise UserError(f"--repeats {args.repeats}: must be at least 1")
    repeats = min(args.repeats, 10)
    renderer = _peer_renderer() if args.peer else None
    rows = bench_techniques(res, repeats=repeats)
    forward = next((r["ms_median"] for r in rows if r["case"] == "forward"), None)
    for r in rows:
        if forward and "single_render_ms" not in r:  # the bias sweep has its own ratio
            r["rel_forward"] = r["ms_median"] / r.get("forward_ms", forward)  # forward on the same scene
            if r["case"] in FORWARD_TARGETS:
                r["target_rel_forward"] = FORWARD_TARGETS[r["case"]]
    if args.peer:
        from .peer import compare_forward

        peer_row = compare_forward(res, repeats)
        peer_row["rel_forward"] = peer_row["ms_median"] / peer_row["penumbra_ms_median"]
        peer_row["target_peer_ratio"] = PEER_TARGET
        at = next((i + 1 for i, r in enumerate(rows) if r["case"] == "forward"), len(rows))
        rows.insert(at, peer_row)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    if renderer:
        print(f"peer: {renderer}; its forward frame alternates with penumbra's, medians of {repeats}")
    for r in rows:
        line = f"{r['case']:<26} {r['scene']:<18} {r['res']}²  {r['ms_median']:8.1f} ms"
        if "peer_ratio" in r:
            line += (f"  {r['rel_forward']:6.2f}× forward  (penumbra's forward {r['penumbra_ms_median']:.1f} ms "
                     f"in the same run = {r['peer_ratio']:.2f}× llvmpipe; {_verdict(r['peer_ratio'], PEER_TARGET)})")
        elif "rel_forward" in r:
            line += f"  {r['rel_forward']:6.2f}× forward" + (f" ({r['forward_ms']:.1f} ms on {r['scene']})"
                                                             if "forward_ms" in r else "")
            if "target_rel_forward" in r:
                line += f"  ({_verdict(r['rel_forward'], r['target_rel_forward'])})"
        elif "single_render_ms" in r:
            line += f"  ({r['ratio']:.2f}× one render of {r['single_render_ms']:.1f} ms)"
        print(line)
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


def _bench_suite(args) -> int:
    """bench suite: cold, cold with the FLIP maps cached, warm; `--repeats` rounds (1
    unless asked: a round is a few minutes)."""
    from .bench_suite import TARGETS, bench_suite

    if args.peer:
        raise UserError("--peer: only for bench raster and bench techniques")
    if args.repeats is not None and args.repeats < 1:
        raise UserError(f"--repeats {args.repeats}: must be at least 1")
    repeats = 1 if args.repeats is None else args.repeats  # a round takes minutes
    jobs = check_jobs(args)

    def show(k, name, run):
        if not args.json:
            peaks = ", ".join(f"{role} {mb:.0f} MB" for role, mb in sorted(run["peaks_mb"].items()))
            flips = run["flip_maps"]
            print(f"round {k + 1}  {name:<17} {run['wall_s']:7.1f} s  FLIP maps evaluated {flips['ran']}, "
                  f"from the cache {flips['reused']}; peak memory: {peaks}", flush=True)

    if not args.json:
        print(f"default suite, penumbra run --jobs {jobs}, fresh caches; {repeats} round(s) of three runs", flush=True)
    result = bench_suite(jobs, repeats, progress=show)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    peak = max((mb for role, mb in result["peaks_mb"].items() if role != "resource tracker"), default=0.0)
    med = " (medians)" if repeats > 1 else ""
    print(f"cold {result['cold_s']:.1f} s{med}  ({_verdict_s(result['cold_s'], TARGETS['cold_s'])})")
    print(f"warm {result['warm_s']:.1f} s{med}  ({_verdict_s(result['warm_s'], TARGETS['warm_s'])})")
    share = result["flip_share"]
    print(f"FLIP {share:.0%} of the cold run ({result['cold_s'] - result['cold_flip_cached_s']:.1f} s; "
          f"target ≤ {TARGETS['flip_share']:.0%}: {'met' if share <= TARGETS['flip_share'] else 'missed'})")
    print(f"peak memory {peak:.0f} MB in one process (target ≤ {TARGETS['peak_mb']:.0f} MB: "
          f"{'met' if peak <= TARGETS['peak_mb'] else 'missed'})")
    return 0


def _verdict_s(value: float, target: float) -> str:
    return f"target ≤ {target:g} s: {'met' if value <= target else 'missed'}"
