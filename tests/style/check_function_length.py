#!/usr/bin/env python3
"""Lists the functions longer than a limit (default 80 lines) in the libraries and tools.

  check_function_length.py ROOT [--limit N] [--list]

A function is a brace block opened after a `)` (possibly followed by const, noexcept,
override, a trailing return type or a member-initialiser list) at namespace or class
scope; its length is the count of lines from its signature's first line to its closing
brace. Lambdas and blocks inside a function count toward that function. Comments and
string literals are blanked before the braces are matched. Exit 1 when any function is
over the limit (each is printed as FILE:LINE: NAME: N lines); --list prints the ten
longest in any case.
"""
import re
import sys
from pathlib import Path

DIRS = ("drivers", "plant_emulator", "calibration", "rt", "tools")
SUFFIXES = {".cpp", ".hpp", ".cc", ".h"}


def blank(text):
    """Replaces comments, string and char literals by spaces, keeping newlines."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i)); i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append(re.sub(r"[^\n]", " ", text[i:j])); i = j
        elif text.startswith('R"', i):
            m = re.match(r'R"([^(]*)\(', text[i:])
            end = text.find(")" + (m.group(1) if m else "") + '"', i)
            j = n if end < 0 else end + len(m.group(1) if m else "") + 2
            out.append(re.sub(r"[^\n]", " ", text[i:j])); i = j
        elif c in "\"'":
            j = i + 1
            while j < n and text[j] != c:
                j += 2 if text[j] == "\\" else 1
            j = min(j + 1, n)
            out.append(re.sub(r"[^\n]", " ", text[i:j])); i = j
        else:
            out.append(c); i += 1
    return "".join(out)


HEAD = re.compile(r"\)\s*(const|noexcept(\([^)]*\))?|override|final|mutable|&|&&|\s)*"
                  r"(->\s*[\w:<>,\s*&]+)?\s*(:\s*[^;{}]*)?$", re.S)


def functions(path):
    text = blank(path.read_text(errors="replace"))
    stack = []  # for each open brace: (kind, start line, name)
    line = 1
    last = 0  # index after the last ; { or }
    for i, c in enumerate(text):
        if c == "\n":
            line += 1
        elif c == "{":
            head = text[last:i]
            inside_fn = any(k == "fn" for k, _, _ in stack)
            kind = "block"
            name = ""
            if not inside_fn and HEAD.search(head.rstrip()) and not re.search(r"\b(namespace|class|struct|enum|union)\b[^()]*$", head):
                m = re.search(r"([~\w:]+(?:operator\s*\S+)?)\s*\(", head)
                if m and m.group(1) not in ("if", "for", "while", "switch", "catch", "return"):
                    kind, name = "fn", m.group(1)
            first = head.lstrip("\n \t")
            start = line - head[len(head) - len(first):].count("\n") if first else line
            stack.append((kind, start, name))
            last = i + 1
        elif c == "}":
            if stack:
                kind, start, name = stack.pop()
                if kind == "fn":
                    yield name, start, line - start + 1
            last = i + 1
        elif c == ";":
            last = i + 1


def main():
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    root = Path(sys.argv[1])
    limit = int(sys.argv[sys.argv.index("--limit") + 1]) if "--limit" in sys.argv else 80
    found = []
    for d in DIRS:
        for f in sorted((root / d).rglob("*")):
            if f.suffix in SUFFIXES:
                for name, start, n in functions(f):
                    found.append((n, f.relative_to(root).as_posix(), start, name))
    found.sort(reverse=True)
    over = [x for x in found if x[0] > limit]
    for n, f, start, name in over:
        print(f"{f}:{start}: {name}: {n} lines (limit {limit})")
    if "--list" in sys.argv:
        for n, f, start, name in found[:10]:
            print(f"  {n:4d}  {f}:{start}: {name}")
    print(f"function length: {len(found)} functions, {len(over)} over {limit} lines")
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
