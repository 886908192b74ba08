"""`penumbra convert`: look at an EXR (a reference, a render) without a script — as an
sRGB PNG at an exposure, as an EXR again, or as numbers."""
from __future__ import annotations

import json
from pathlib import Path

from .cli_common import UserError, check_image_out


def cmd_convert(args) -> int:
    from scenes.files import read_exr

    from .images import statistics, write_image

    src = Path(args.input)
    if src.suffix.lower() != ".exr":
        raise UserError(f"{args.input}: convert reads an .exr image (a PNG is already for viewing)")
    if args.output is None and not args.json:
        raise UserError("convert: give OUT (.png or .exr) to write, or --json for the image's numbers")
    if not -64.0 <= args.exposure <= 64.0:
        raise UserError(f"--exposure {args.exposure:g}: must be a number of stops between -64 and 64")
    out = check_image_out(args.output, flag="") if args.output is not None else None
    if out is not None and out.resolve() == src.resolve():
        raise UserError(f"{args.output}: is the input; give another OUT")
    try:
        image = read_exr(src, rgb=True)
    except (OSError, ValueError) as exc:
        raise UserError(str(exc), file=str(src)) from None
    stats = statistics(image)
    if out is not None:
        try:
            write_image(out, image, args.exposure)
        except OSError as exc:
            raise UserError(f"{out}: cannot write ({exc.strerror or exc})") from None
    if args.json:
        print(json.dumps({"input": str(src), "output": None if out is None else str(out),
                          "exposure": args.exposure, **stats}, indent=2))
        return 0
    lum = stats["luminance"]
    bad = ", ".join(f"{stats[k]} {k}" for k in ("nan", "inf", "negative") if stats[k])
    numbers = (f"luminance mean {lum['mean']:.4g}, median {lum['median']:.4g}, max {lum['max']:.4g}"
               if lum["mean"] is not None else "no finite values")
    exposure = f", exposure {args.exposure:+g} stops" if out.suffix.lower() == ".png" else ""
    print(f"wrote {out} ({stats['width']}×{stats['height']}{exposure}; {numbers}" + (f"; {bad}" if bad else "") + ")")
    return 0
