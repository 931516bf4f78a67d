#!/usr/bin/env python3
"""Checks that the libraries' dependencies point the way the README's library table says.

The table between `<!-- library-graph` and `<!-- end library-graph -->` in README.md lists
each library, its folder and the libraries it uses.  This check fails when
  - a library in the table has no folder, or its CMakeLists.txt does not define it;
  - a library defined anywhere under the source folders is missing from the table;
  - the table's graph has a cycle or names an unknown library;
  - a library's target_link_libraries names a gyro_* library that is not reachable
    through the libraries its row lists;
  - a source or header of a library includes "gyro/<x>/..." owned by a library that is
    neither itself nor reachable through the libraries its row lists.

  check_layers.py ROOT              check the tree at ROOT
  check_layers.py ROOT --self-test  also show that it fails on injected violations
"""
import re
import shutil
import sys
import tempfile
from pathlib import Path

SOURCE_DIRS = ("drivers", "plant_emulator", "calibration", "rt", "tools")
SUFFIXES = {".cpp", ".hpp", ".h", ".cc"}


def read_table(root):
    text = (root / "README.md").read_text()
    m = re.search(r"<!-- library-graph.*?-->\n(.*?)<!-- end library-graph -->", text, re.S)
    if not m:
        raise SystemExit("README.md: no library-graph table")
    libs = {}
    for line in m.group(1).splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 4 or not cells[0].startswith("`"):
            continue
        name = cells[0].strip("`")
        uses = re.findall(r"`(gyro_\w+)`", cells[3])
        libs[name] = {"folder": cells[1].strip("`"), "uses": uses}
    return libs


def closure(libs, name, errors):
    seen, stack = set(), [(name, (name,))]
    while stack:
        cur, path = stack.pop()
        for dep in libs.get(cur, {}).get("uses", []):
            if dep == name:
                errors.append("cycle: " + " -> ".join(path + (dep,)))
                continue
            if dep not in libs:
                errors.append(f"{cur}: uses unknown library {dep}")
                continue
            if dep not in seen:
                seen.add(dep)
                stack.append((dep, path + (dep,)))
    return seen


def defined_libraries(root):
    out = {}
    for d in SOURCE_DIRS:
        for cm in (root / d).rglob("CMakeLists.txt"):
            for name in re.findall(r"add_library\(\s*(gyro_\w+)", cm.read_text()):
                out[name] = cm.parent.relative_to(root).as_posix()
    return out


def linked(cmake_text, name):
    names = set()
    for m in re.finditer(r"target_link_libraries\(\s*" + re.escape(name) + r"\b(.*?)\)", cmake_text, re.S):
        names.update(re.findall(r"\b(gyro_\w+)\b", m.group(1)))
    return names


def check(root):
    errors = []
    libs = read_table(root)
    defined = defined_libraries(root)
    for name in defined:
        if name not in libs:
            errors.append(f"{defined[name]}: library {name} is not in README.md's library table")
    owner = {}  # include prefix "gyro/x/" -> library
    for name, row in libs.items():
        folder = root / row["folder"]
        cm = folder / "CMakeLists.txt"
        if not cm.is_file() or defined.get(name) != row["folder"]:
            errors.append(f"{name}: not defined by {row['folder']}/CMakeLists.txt")
            continue
        inc = folder / "include" / "gyro"
        if inc.is_dir():
            for sub in inc.iterdir():
                if sub.is_dir():
                    owner[f"gyro/{sub.name}/"] = name
    reach = {name: closure(libs, name, errors) for name in libs}
    for name, row in libs.items():
        folder = root / row["folder"]
        cm = folder / "CMakeLists.txt"
        if not cm.is_file():
            continue
        for dep in sorted(linked(cm.read_text(), name) - {name}):
            if dep not in reach[name]:
                errors.append(f"{row['folder']}/CMakeLists.txt: {name} links {dep}, which "
                              f"it does not use (README.md's library table)")
        allowed = reach[name] | {name}
        for f in sorted(folder.rglob("*")):
            if f.suffix not in SUFFIXES:
                continue
            for n, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
                m = re.match(r'\s*#\s*include\s+"(gyro/[^/"]+/)', line)
                if not m:
                    continue
                lib = owner.get(m.group(1))
                rel = f.relative_to(root).as_posix()
                if lib is None:
                    errors.append(f"{rel}:{n}: includes {m.group(1)}..., which no library owns")
                elif lib not in allowed:
                    errors.append(f"{rel}:{n}: {name} includes {m.group(1)}... of {lib}, "
                                  f"a library it does not use (README.md's library table)")
    return sorted(set(errors))


def self_test(root):
    """Copies the tree's sources and the README, injects one violation at a time, and
    requires each to be caught (and the clean copy to pass)."""
    def inject_include(t):
        p = t / "plant_emulator/model/src/device.cpp"
        p.write_text('#include "gyro/runner/runner.hpp"\n' + p.read_text())

    def inject_link(t):
        p = t / "drivers/bus/CMakeLists.txt"
        p.write_text(p.read_text() + "\ntarget_link_libraries(gyro_bus PUBLIC gyro_model)\n")

    def inject_cycle(t):
        p = t / "README.md"
        s = p.read_text()
        p.write_text(re.sub(r"(\| `gyro_params` \|.*\| )— \|", r"\1`gyro_runner` |", s, count=1))

    def inject_undeclared(t):
        d = t / "rt/extra"
        d.mkdir()
        (d / "CMakeLists.txt").write_text("add_library(gyro_extra x.cpp)\n")

    cases = {"include of a layer above": inject_include, "link of a layer beside": inject_link,
             "cycle in the table": inject_cycle, "library not in the table": inject_undeclared}
    failures = 0
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "clean"
        base.mkdir()
        shutil.copy(root / "README.md", base / "README.md")
        for d in SOURCE_DIRS:
            shutil.copytree(root / d, base / d, ignore=shutil.ignore_patterns("*.png", "*.csv", "*.log"))
        if check(base):
            print("self-test: the clean copy does not pass")
            return 1
        for what, inject in cases.items():
            t = Path(tmp) / re.sub(r"\W+", "_", what)
            shutil.copytree(base, t)
            inject(t)
            errs = check(t)
            print(f"self-test: {what}: {'caught: ' + errs[0] if errs else 'NOT CAUGHT'}")
            failures += not errs
    return 1 if failures else 0


def main():
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    root = Path(sys.argv[1]).resolve()
    errors = check(root)
    for e in errors:
        print(e)
    libs = read_table(root)
    print(f"layering: {len(libs)} libraries, {len(errors)} violations")
    rc = 1 if errors else 0
    if "--self-test" in sys.argv[2:]:
        rc |= self_test(root)
    return rc


if __name__ == "__main__":
    sys.exit(main())
