#!/usr/bin/env python3
"""The book's links, and the commands its chapters show.

    python3 scripts/book_check.py links      # every internal link of the built book resolves
    python3 scripts/book_check.py commands   # run every command block of the chapters

`links` reads the HTML that `mdbook build docs/book` wrote (docs/book/build) and checks that
every relative `href` and `src` names a file of the build, and that every `#fragment` names an
`id` on its page. A link out of the book (`http://`, `https://`, `mailto:`, or to the site's root) is not
followed.

`commands` finds every fenced block of a chapter (docs/book/src, the errata's records left out:
their commands are the evidence of their time) whose lines are all commands (`cargo run`,
`bash scripts/`, `python3 scripts/`) and runs each line from the repository's root, as a
reader would paste it, each distinct line once. A flight may exit 0 or 1 (completed, or lost: a study may show a lost
flight); anything else fails. A block after a `<!-- ci: ... -->` line is flown by the CI step
that comment names, and is not run twice.
"""
import html.parser
import pathlib
import re
import subprocess
import sys
import urllib.parse

ROOT = pathlib.Path(__file__).resolve().parent.parent
BOOK = ROOT / "docs" / "book"
COMMAND = re.compile(r"^(cargo run |bash scripts/|python3 scripts/)")


def report(bad, ok):
    """Print each failure, or `ok` when there is none; the exit status."""
    for b in bad:
        print("FAIL:", b)
    if not bad:
        print(ok)
    return 1 if bad else 0


class Links(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.ids, self.links = set(), []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.add(a["id"])
        for k in ("href", "src"):
            if a.get(k):
                self.links.append(a[k])


def links():
    build = BOOK / "build"
    pages = {p: Links() for p in build.rglob("*.html")}
    for p, parser in pages.items():
        parser.feed(p.read_text(encoding="utf-8"))
    bad, n = [], 0
    for p, parser in pages.items():
        for link in parser.links:
            if re.match(r"^[a-z]+:", link) or link.startswith("/"):
                continue  # out of the book, or mdbook's own site root (404.html)
            n += 1
            path, _, frag = link.partition("#")
            target = (p.parent / urllib.parse.unquote(path)).resolve() if path else p
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                bad.append(f"{p.relative_to(build)}: `{link}`: no such file")
            elif frag and target.suffix == ".html":
                ids = pages[target].ids if target in pages else set()
                if frag not in ids:
                    bad.append(f"{p.relative_to(build)}: `{link}`: no `#{frag}` on the page")
    return report(bad, f"the book's {n} internal links resolve ({len(pages)} pages)")


def command_blocks():
    for page in sorted((BOOK / "src").glob("*.md")):
        lines = page.read_text().splitlines()
        i = 0
        while i < len(lines):
            if lines[i].startswith("```"):
                j = i + 1
                while j < len(lines) and not lines[j].startswith("```"):
                    j += 1
                body = [l for l in lines[i + 1:j] if l.strip()]
                elsewhere = i > 0 and lines[i - 1].startswith("<!-- ci:")
                if body and all(COMMAND.match(l) for l in body) and not elsewhere:
                    yield page, body
                i = j + 1
            else:
                i += 1


def commands():
    bad, n, done = [], 0, set()
    for page, body in command_blocks():
        for line in body:
            if line in done:
                continue  # shown on two pages, run once
            done.add(line)
            n += 1
            print(f"$ {line}", flush=True)
            r = subprocess.run(line, shell=True, cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
            if r.returncode not in (0, 1):
                bad.append(f"{page.relative_to(ROOT)}: `{line}` exited {r.returncode}: {r.stderr[-400:]}")
    return report(bad, f"the chapters' {n} commands ran")


if __name__ == "__main__":
    what = sys.argv[1:] or ["links"]
    sys.exit(max({"links": links, "commands": commands}[w]() for w in what))
