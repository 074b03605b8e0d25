#!/usr/bin/env python3
"""Structure checks that CI enforces (ARCHITECTURE.md, "Inside a crate").

1. Module imports run one way: in every crate, the graph of `crate::module` references between
   modules (imports and paths in code; comments and doc links do not count; a path counts as
   the longest module it names, `crate::flight::sim::X` as `flight::sim`) has no cycle.
   A name re-exported at the crate root (`pub use module::Name` in lib.rs) counts as the module
   that defines it. In a crate with folders, the graph between its folders and top-level
   modules has no cycle either.
2. No function of bctt-core outside tests is longer than 80 lines (signature to closing brace).
3. No source file of the harness (firmware-sim/src) is longer than 600 lines, but a test module
   in its own file (`tests.rs`, as `wind.rs`'s `mod tests;`).

Prints what it checked; exits 1 with every offence listed.
"""
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
CRATES = ["crates/bctt-core", "crates/plant", "crates/firmware", "crates/estimator", "firmware-sim", "boards/stm32f405"]
MAX_FN_LINES = 80
LONG_FN_CRATES = {"crates/bctt-core"}
MAX_FILE_LINES = 600
SHORT_FILE_CRATES = {"firmware-sim"}

STRING = re.compile(r'b?"(?:[^"\\]|\\.)*"|\'(?:[^\'\\]|\\.)\'')
LINE_COMMENT = re.compile(r"//.*$")


def code_lines(text):
    """The source with comments and string contents blanked, line numbers kept."""
    out = []
    in_block = False
    for line in text.splitlines():
        if in_block:
            end = line.find("*/")
            if end < 0:
                out.append("")
                continue
            line = line[end + 2:]
            in_block = False
        line = STRING.sub('""', line)
        line = LINE_COMMENT.sub("", line)
        start = line.find("/*")
        if start >= 0 and line.find("*/", start) < 0:
            line = line[:start]
            in_block = True
        out.append(line)
    return out


def module_name(src, path):
    rel = path.relative_to(src).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "mod":
        parts = parts[:-1]
    if parts in (["lib"], ["main"]):
        return ""
    return "::".join(parts)


def reexports(lib_lines):
    """`pub use module::{A, B}` / `pub use module::A` at the root: name -> module."""
    names = {}
    text = " ".join(lib_lines)
    for m in re.finditer(r"pub\s+use\s+([a-z_][a-z0-9_]*)::(\{[^}]*\}|[A-Za-z_][A-Za-z0-9_]*)", text):
        module, items = m.group(1), m.group(2)
        for item in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", items):
            if item != "self":
                names[item] = module
    return names


def crate_graph(crate_dir):
    """The import graph of a crate's modules, by their full paths (`flight::sim`)."""
    src = ROOT / crate_dir / "src"
    files = [p for p in src.rglob("*.rs") if "bin" not in p.relative_to(src).parts]
    modules = {module_name(src, p): p for p in files}
    lib = src / "lib.rs"
    names = reexports(code_lines(lib.read_text())) if lib.exists() else {}
    known = {m for m in modules if m}
    graph = {m: set() for m in known}

    def resolve(segs):
        """The longest known module a path `crate::a::b::..` names."""
        if segs and segs[0] not in known and segs[0] in names:
            whole = names[segs[0]] + "::" + segs[0]
            segs = whole.split("::") + segs[1:] if whole in known else [names[segs[0]]] + segs[1:]
        best = None
        for k in range(1, len(segs) + 1):
            cand = "::".join(segs[:k])
            if cand in known:
                best = cand
        return best

    path_re = re.compile(r"\bcrate((?:::[A-Za-z_][A-Za-z0-9_]*)*)(::\{[^}]*\})?")
    for mod, path in modules.items():
        if not mod:
            continue
        body = " ".join(code_lines(path.read_text()))
        refs = set()
        for m in path_re.finditer(body):
            base = [x for x in m.group(1).split("::") if x]
            groups = [[]]
            if m.group(2):
                groups = [[x] for x in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", m.group(2)) if x != "self"] or [[]]
            for g in groups:
                r = resolve(base + g)
                if r:
                    refs.add(r)
        graph[mod].update(r for r in refs if r != mod and not mod.startswith(r + "::"))
    return graph


def folder_graph(graph):
    """The same graph between the crate's top-level modules and folders."""
    top = {}
    for m, refs in graph.items():
        me = m.split("::")[0]
        top.setdefault(me, set()).update(r.split("::")[0] for r in refs if r.split("::")[0] != me)
    return top


def find_cycle(graph):
    state = {}
    stack = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                c = visit(m)
                if c:
                    return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            c = visit(n)
            if c:
                return c
    return None


FN = re.compile(r"^\s*(pub(\([^)]*\))?\s+)?(const\s+)?(unsafe\s+)?fn\s+([A-Za-z_][A-Za-z0-9_]*)")


def long_functions(crate_dir):
    src = ROOT / crate_dir / "src"
    found = []
    for path in sorted(src.rglob("*.rs")):
        lines = code_lines(path.read_text())
        # Tests sit in `#[cfg(test)] mod tests { .. }` at the end of a file.
        end = len(lines)
        for i, l in enumerate(lines):
            if l.strip() == "#[cfg(test)]" and i + 1 < len(lines) and lines[i + 1].strip().startswith("mod "):
                end = i
                break
        i = 0
        while i < end:
            m = FN.match(lines[i])
            if not m:
                i += 1
                continue
            depth, opened, j = 0, False, i
            while j < end:
                for ch in lines[j]:
                    if ch == "{":
                        depth += 1
                        opened = True
                    elif ch == "}":
                        depth -= 1
                if opened and depth == 0:
                    break
                if not opened and lines[j].rstrip().endswith(";"):
                    break  # a declaration without a body
                j += 1
            n = j - i + 1
            if opened and n > MAX_FN_LINES:
                found.append(f"{path.relative_to(ROOT)}:{i + 1}: fn {m.group(5)} is {n} lines (> {MAX_FN_LINES})")
            i += 1
    return found


def long_files(crate_dir):
    src = ROOT / crate_dir / "src"
    found = []
    for path in sorted(src.rglob("*.rs")):
        if path.name == "tests.rs":
            continue
        n = len(path.read_text().splitlines())
        if n > MAX_FILE_LINES:
            found.append(f"{path.relative_to(ROOT)} is {n} lines (> {MAX_FILE_LINES})")
    return found


def main():
    bad = []
    for crate in CRATES:
        if not (ROOT / crate / "src").exists():
            continue
        graph = crate_graph(crate)
        cycle = find_cycle(graph)
        edges = sum(len(v) for v in graph.values())
        if cycle:
            bad.append(f"{crate}: import cycle {' -> '.join(cycle)}")
        else:
            print(f"ok: {crate}: {len(graph)} modules, {edges} imports, no cycle")
        folders = folder_graph(graph)
        if any("::" in m for m in graph):
            cycle = find_cycle(folders)
            if cycle:
                bad.append(f"{crate}: folders import each other: {' -> '.join(cycle)}")
            else:
                n = sum(len(v) for v in folders.values())
                print(f"ok: {crate}: {len(folders)} folders and top-level modules, {n} imports between them, one way")
        if crate in SHORT_FILE_CRATES:
            longs = long_files(crate)
            bad.extend(longs)
            if not longs:
                print(f"ok: {crate}: no source file but tests longer than {MAX_FILE_LINES} lines")
        if crate in LONG_FN_CRATES:
            longs = long_functions(crate)
            bad.extend(longs)
            if not longs:
                print(f"ok: {crate}: no function outside tests longer than {MAX_FN_LINES} lines")
    for b in bad:
        print("FAIL:", b)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
