#!/usr/bin/env python3
"""Check a flight review page as a browser shows it.

usage: review_check.py DOM.html SCREENSHOT.png FIGURES

DOM.html is what headless Chromium serialized after loading the page (--dump-dom): every
section of the page must be there, and FIGURES figures with an inline SVG each. The
screenshot must not be blank: at least 3 % of its pixels darker than near-white and at least 50
distinct colours. A blank page has 0 % and one colour; the review page of a 30 s paper flight
measured 12.6 % and about a thousand colours (anti-aliased curves and text), so the bounds
separate the two with room on both sides.
"""
import re
import sys

from PIL import Image

SECTIONS = ["outcome", "settings", "gains", "metrics", "constraints", "figures"]


def main(dom_path, png_path, figures):
    bad = []
    dom = open(dom_path, encoding="utf-8").read()
    for s in SECTIONS:
        if f'<section id="{s}"' not in dom:
            bad.append(f"section `{s}` missing from the loaded page")
    found = len(re.findall(r'<figure id="fig-[^"]+">\s*<figcaption>[^<]*</figcaption>\s*<svg', dom))
    if found != figures:
        bad.append(f"{found} figures with an inline SVG, expected {figures}")
    im = Image.open(png_path).convert("RGB")
    w, h = im.size
    px = list(im.getdata()) if not hasattr(im, "get_flattened_data") else list(im.get_flattened_data())
    dark = sum(1 for p in px if min(p) < 240) / len(px)
    colours = len(set(px))
    print(f"screenshot {w}x{h}: {100 * dark:.1f} % non-white pixels, {colours} colours; "
          f"{found} figures, sections {', '.join(SECTIONS)}")
    if dark < 0.03 or colours < 50:
        bad.append("the screenshot is blank")
    for b in bad:
        print("FAIL:", b)
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) != 4:
        print(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3])))
