#!/usr/bin/env python3
"""List the non-test Rust functions longer than a limit (default 120 lines), longest first.

A function's length is counted from the line of its `fn` keyword to the line of its closing
brace. Test code is left out: files under a `tests/` folder, `#[cfg(test)]` modules and
`#[test]` functions. Exits 1 when it lists any, so a check can call it.

    scripts/long-functions.py [--limit N] [PATH ...]   (default: the workspace's crates)
"""
import argparse
import os
import re
import sys

FN = re.compile(r"\bfn\s+([A-Za-z_][A-Za-z0-9_]*)")


def strip(src):
    """The source with comments, strings and char literals blanked (newlines kept)."""
    out, i, n = [], 0, len(src)
    while i < n:
        c = src[i]
        if src.startswith("//", i):
            j = src.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif src.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if src.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif src.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == "r" and re.match(r'r#*"', src[i:i + 10]) and (i == 0 or not (src[i - 1].isalnum() or src[i - 1] == "_")):
            m = re.match(r'r(#*)"', src[i:])
            end = '"' + m.group(1)
            j = src.find(end, i + len(m.group(0)))
            j = n if j < 0 else j + len(end)
            out.append(re.sub(r"[^\n]", " ", src[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and src[j] != '"':
                j += 2 if src[j] == "\\" else 1
            out.append(re.sub(r"[^\n]", " ", src[i:j + 1]))
            i = j + 1
        elif c == "'" and re.match(r"'(\\.|[^\\'\n])'", src[i:i + 12]) or (c == "'" and re.match(r"'\\u\{[0-9a-fA-F]+\}'", src[i:i + 12])):
            m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\.|[^\\'\n])'", src[i:])
            out.append(" " * len(m.group(0)))
            i += len(m.group(0))
        else:
            out.append(c)
            i += 1
    return "".join(out)


def matching(src, open_at):
    depth = 0
    for j in range(open_at, len(src)):
        if src[j] == "{":
            depth += 1
        elif src[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    return len(src) - 1


def test_spans(src):
    """Byte ranges of #[cfg(test)] items and #[test] functions."""
    spans = []
    for m in re.finditer(r"#\[(cfg\(test\)|test)\]", src):
        brace = src.find("{", m.end())
        semi = src.find(";", m.end())
        if brace < 0 or (0 <= semi < brace):
            continue
        spans.append((m.start(), matching(src, brace)))
    return spans


def functions(path):
    raw = open(path, encoding="utf-8").read()
    src = strip(raw)
    skip = test_spans(src)
    for m in FN.finditer(src):
        if any(a <= m.start() <= b for a, b in skip):
            continue
        # The body starts at the first `{` after the signature; a `;` first is a declaration.
        k, depth = m.end(), 0
        while k < len(src):
            ch = src[k]
            if ch in "(<[":
                depth += 1
            elif ch in ")>]":
                depth -= 1
            elif ch == ";" and depth <= 0:
                k = -1
                break
            elif ch == "{" and depth <= 0:
                break
            k += 1
        if k < 0 or k >= len(src):
            continue
        end = matching(src, k)
        first = src.count("\n", 0, m.start()) + 1
        last = src.count("\n", 0, end) + 1
        yield m.group(1), first, last - first + 1


def rust_files(roots):
    for root in roots:
        if os.path.isfile(root):
            yield root
            continue
        for d, dirs, files in os.walk(root):
            dirs[:] = [x for x in dirs if x not in ("target", "tests", ".git", "node_modules")]
            for f in files:
                if f.endswith(".rs") and f != "tests.rs":
                    yield os.path.join(d, f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limit", type=int, default=120)
    ap.add_argument("paths", nargs="*")
    args = ap.parse_args()
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    roots = args.paths or [
        os.path.join(here, c)
        for c in sorted(os.listdir(here))
        if os.path.isfile(os.path.join(here, c, "Cargo.toml")) and c != "tests"
    ]
    long = []
    for path in rust_files(roots):
        for name, line, length in functions(path):
            if length > args.limit:
                long.append((length, os.path.relpath(path, here), line, name))
    for length, path, line, name in sorted(long, reverse=True):
        print(f"{length:5} {path}:{line} {name}")
    if long:
        print(f"{len(long)} functions over {args.limit} lines", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
