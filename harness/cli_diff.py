"""`penumbra diff OLD NEW [--out DIR] [--json]`: two runs compared (harness.diff); the
HTML page of the changed records' pictures is reports.write_diff_page's."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from .cli_common import UserError, out_dir


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("diff", help="two runs compared: what changed beyond the reference noise (exit 0/1)")
    p.add_argument("old", metavar="OLD", help="the earlier run: its results.json, results.csv or folder")
    p.add_argument("new", metavar="NEW", help="the later run, likewise")
    p.add_argument("--out", metavar="DIR", help="also write DIR/index.html: the changed records' metrics and, where "
                                                "both runs kept their report's pictures, old | new | reference")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_diff)


def _results(arg: str) -> tuple[Path, list[dict]]:
    """(the run's folder, its records) from a results file or a run folder."""
    from .check_input import CheckError, load_results

    path = Path(arg)
    if path.is_dir():
        found = [path / n for n in ("results.json", "results.csv") if (path / n).is_file()]
        if not found:
            raise UserError(f"{arg}: a folder without results.json or results.csv (a penumbra run's --out)")
        path = found[0]
    try:
        return path.parent, load_results(path)
    except CheckError as exc:
        raise UserError(str(exc)) from None


def cmd_diff(args) -> int:
    from .diff import diff_runs, exit_code, json_result, pictures_of

    old_dir, old = _results(args.old)
    new_dir, new = _results(args.new)
    out = out_dir(args.out) if args.out is not None else None
    result = diff_runs(old, new)
    code = exit_code(result)
    if out is not None:
        _write_page(out, result, pictures_of(old_dir), pictures_of(new_dir))
    if args.json:
        print(json.dumps({"exit_code": code, **json_result(result), **({"page": str(out / "index.html")} if out
                                                                        else {})}, indent=2, default=str))
        return code
    for line in _lines(result):
        print(line)
    if out is not None:
        print(f"→ {out / 'index.html'}")
    return code


def _number(x) -> str:
    return "—" if x is None else f"{x:.4g}"


def _lines(result: dict) -> list[str]:
    out = []
    for m in result["matched"]:
        rows = [r for r in m["metrics"] if r["beyond_noise"]]
        if not rows:
            continue
        out.append(m["label"])
        for r in rows:
            change = "" if r["change"] is None else f"  {r['change']:+.3g} (noise ±{r['tolerance']:.2g}: {r['basis']})"
            out.append(f"  {'WORSE ' if r['worse'] else 'better'} {r['metric']}: {_number(r['old'])} → "
                       f"{_number(r['new'])}{change}")
    for what in ("new", "removed"):
        if result[what]:
            out.append(f"{len(result[what])} {what} record(s): " + "; ".join(result[what]))
    worse = sorted({label for label, _ in result["worse"]})
    if result["unresolved"]:
        out.append(f"{result['unresolved']} change(s) of flip/psnr between two references without a noise floor: "
                   "not judged")
    named = "; ".join(f"{label} ({', '.join(m for lb, m in result['worse'] if lb == label)})" for label in worse)
    out.append(f"{len(result['matched'])} records matched, {result['changed']} changed beyond the reference noise, "
               f"{len(worse)} worse" + (f": {named}" if worse else ""))
    return out


def _write_page(out: Path, result: dict, old_pics: dict, new_pics: dict) -> None:
    """DIR/index.html with the changed records; their pictures copied under DIR/images/."""
    from reports import write_diff_page

    entries = []
    for n, m in enumerate(x for x in result["matched"] if x["changed"]):
        pics = {}
        for side, found in (("old", old_pics.get(m["key"])), ("new", new_pics.get(m["key"]))):
            if found:
                dest = out / "images" / f"{n:04d}-{side}.png"
                dest.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(found["image"], dest)
                pics[side] = f"images/{dest.name}"
        ref = (new_pics.get(m["key"]) or {}).get("reference")
        if ref is not None and pics:
            shutil.copyfile(ref, out / "images" / f"{n:04d}-reference.png")
            pics["reference"] = f"images/{n:04d}-reference.png"
        entries.append({"label": m["label"], "worse": m["worse"], "time_ms": m["time_ms"], "pictures": pics,
                        "metrics": [r for r in m["metrics"] if r["beyond_noise"]]})
    write_diff_page(out, entries, new=result["new"], removed=result["removed"], matched=len(result["matched"]))
