#!/usr/bin/env python3
"""Check a flight review page as a browser shows it.

usage: review_check.py DOM.html SCREENSHOT.png FIRST_SCREEN.png FIGURES [SECTION ...]

DOM.html is what headless Chromium serialized after loading the page (--dump-dom): every
section of the page must be there (the six of every page, and any SECTION named), and FIGURES
figures with an inline SVG each. No number in the page's text, the figures' axis labels
included, may carry more than six significant digits.

SCREENSHOT.png is the whole page; it must not be blank: at least 3 % of its pixels darker than
near-white and at least 50 distinct colours. A blank page has 0 % and one colour; the review
page of a 30 s paper flight measured 12.6 % and about a thousand colours (anti-aliased curves
and text), so the bounds separate the two with room on both sides.

FIRST_SCREEN.png is what a reader sees on opening the page, at 1280 x 900. It must show the
outcome and a figure:
- the outcome's box, in its green (completed) or red (lost) fill, at least 2 000 pixels. The
  box of a 30 s paper flight measured 12 728 pixels (315 x 40); the shortest label a page can
  carry, `PD (flying): completed`, is still about 200 x 40.
- the first figure's flown curve, in the figures' first colour (31, 119, 180), at least 500
  pixels. The 3-D path of a 30 s paper flight measured 2 530 above the fold; a page whose
  figures begin below the fold has none, since nothing else on the page is drawn in it.
"""
import html
import re
import sys

from PIL import Image

SECTIONS = ["outcome", "settings", "gains", "metrics", "constraints", "figures"]
OUTCOME_FILLS = [(0xE3, 0xF4, 0xE1), (0xFB, 0xE4, 0xE2)]
CURVE = (31, 119, 180)
MAX_DIGITS = 6
NUMBER = re.compile(r"(?<![A-Za-z0-9_.])[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def pixels(path):
    im = Image.open(path).convert("RGB")
    data = im.get_flattened_data() if hasattr(im, "get_flattened_data") else im.getdata()
    return im.size, list(data)


def near(p, c, tol):
    return all(abs(a - b) <= tol for a, b in zip(p, c))


def long_numbers(dom):
    """Numbers of the page's text (style and script left out) with more than MAX_DIGITS
    significant digits."""
    body = re.sub(r"<(style|script)\b.*?</\1>", "", dom, flags=re.S)
    text = html.unescape(" ".join(re.findall(r">([^<]+)<", body)))
    bad = []
    for m in NUMBER.finditer(text):
        mantissa = re.split("[eE]", m.group(0))[0].lstrip("+-").replace(".", "").lstrip("0")
        if len(mantissa) > MAX_DIGITS:
            bad.append(m.group(0))
    return bad


def main(dom_path, png_path, first_path, figures, extra):
    bad = []
    dom = open(dom_path, encoding="utf-8").read()
    for s in SECTIONS + extra:
        if f'<section id="{s}"' not in dom:
            bad.append(f"section `{s}` missing from the loaded page")
    found = len(re.findall(r'<figure id="fig-[^"]+">\s*<figcaption>[^<]*</figcaption>\s*<svg', dom))
    if found != figures:
        bad.append(f"{found} figures with an inline SVG, expected {figures}")
    longs = long_numbers(dom)
    if longs:
        bad.append(f"{len(longs)} numbers with more than {MAX_DIGITS} significant digits: {longs[:10]}")
    (w, h), px = pixels(png_path)
    dark = sum(1 for p in px if min(p) < 240) / len(px)
    colours = len(set(px))
    if dark < 0.03 or colours < 50:
        bad.append("the screenshot is blank")
    (fw, fh), first = pixels(first_path)
    fill = max(sum(1 for p in first if near(p, c, 6)) for c in OUTCOME_FILLS)
    curve = sum(1 for p in first if near(p, CURVE, 30))
    print(f"screenshot {w}x{h}: {100 * dark:.1f} % non-white pixels, {colours} colours; "
          f"{found} figures, sections {', '.join(SECTIONS + extra)}; no number over "
          f"{MAX_DIGITS} significant digits: {'yes' if not longs else 'no'}")
    print(f"first screen {fw}x{fh}: outcome box {fill} pixels, first figure's curve {curve} pixels")
    if (fw, fh) != (1280, 900):
        bad.append(f"the first screen is {fw}x{fh}, not 1280x900")
    if fill < 2000:
        bad.append(f"the outcome is not on the first screen ({fill} pixels of its box < 2000)")
    if curve < 500:
        bad.append(f"no figure on the first screen ({curve} pixels of its curve < 500)")
    for b in bad:
        print("FAIL:", b)
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) < 5:
        print(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5:]))
