"""``pacp crossovers RD.json [--codec mae] [--anchor jpeg] [--anchor-rd A.json] [--at 0.29 1.0]``: where one codec's
curve crosses another's.

For PSNR and MS-SSIM (dB) of one ``pacp eval`` run, prints the rates at which
the codec's mean curve crosses the anchor's, which is ahead between them, and
both curves at each ``--at`` rate and at the codec's highest rate
(:func:`pacp_eval.compare.crossovers`). ``--anchor-rd`` takes the anchor's
curve from another run on the same images (a run of the MAE alone against the
JPEG of an earlier full run, say).
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("rd", help="rd.json of a pacp eval run holding the codec (and the anchor, unless --anchor-rd)")
    p.add_argument("--codec", default="mae", help="codec to test (default: mae)")
    p.add_argument("--anchor", default="jpeg", help="codec to compare with (default: jpeg)")
    p.add_argument("--anchor-rd", metavar="A", help="rd.json holding the anchor's curve (default: RD itself)")
    p.add_argument("--at", type=float, nargs="*", default=[], metavar="BPP", help="rates at which to print both curves")


def run(args: argparse.Namespace) -> int:
    from pacp_eval.compare import crossovers

    for c in crossovers(args.rd, args.codec, args.anchor, args.at, args.anchor_rd):
        if c.shared is None:
            print(f"{c.label}: the curves share no range of rates ({args.codec} {c.codec_range[0]:.3f}-{c.codec_range[1]:.3f} bpp, "
                  f"{args.anchor} {c.anchor_range[0]:.3f}-{c.anchor_range[1]:.3f})")
            continue
        lo, hi = c.shared
        at = ", ".join(f"{b:.3f}" for b in c.crossings)
        crossing = f"crosses {args.anchor} at {at} bpp" if at else f"does not cross {args.anchor}"
        print(f"{c.label}: both cover {lo:.3f}-{hi:.3f} bpp; {args.codec} {crossing}; "
              f"ahead from the low end: {' then '.join(c.ahead)}")
        for bpp, a, b in c.values:
            if a is None:
                print(f"  {bpp:.3f} bpp: outside the range both cover")
            else:
                print(f"  {bpp:.3f} bpp: {args.codec} {a:.2f}, {args.anchor} {b:.2f} ({a - b:+.2f})")
    return 0
