#!/usr/bin/env python3
"""Finds import cycles between the modules of miketalk's three crates.

A module is a file (foo.rs, or foo/mod.rs for the folder); it imports what its `crate::` and
`super::` paths name, in `use` lines and in code and doc links alike (a module's own tests
are left out). Two levels are checked in each crate: the top-level modules (folders and
files under src/), and the files themselves, where a module and its own submodules may use
each other. Exits 1, naming each cycle and an import on it, if there is one.
"""
import collections
import os
import re
import sys

CRATES = {"miketalk-core": "crates/core/src", "gst-plugin-miketalk": "crates/plugin/src",
          "miketalk": "src"}
PATH = r"(?:[a-z_][a-z_0-9]*::)*[A-Za-z_][A-Za-z_0-9]*"


def module_of(root, path):
    parts = os.path.relpath(path, root)[:-3].split("/")
    if parts[-1] in ("mod", "lib", "main"):
        parts = parts[:-1]
    return tuple(parts)


def imports(module, path, modules):
    text = open(path, encoding="utf-8").read()
    text = re.sub(r"(?s)#\[cfg\(test\)\]\s*mod tests\s*\{.*", "", text)
    named = []
    for group in re.finditer(r"crate::\{([^;]*)\}", text, re.S):
        named += [tuple(p.split("::")) for p in re.findall(PATH, group.group(1))]
    named += [tuple(m.group(1).split("::")) for m in re.finditer(r"crate::(" + PATH + ")", text)]
    for m in re.finditer(r"\b((?:super::)+)(" + PATH + ")", text):
        up = m.group(1).count("super")
        named.append(module[: len(module) - up] + tuple(m.group(2).split("::")))
    found = set()
    for name in named:
        target = next((name[:k] for k in range(len(name), 0, -1) if name[:k] in modules), ())
        if target != module:
            found.add(target)
    return found


def cycles(nodes, edges):
    """Strongly connected components of more than one node (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    sys.setrecursionlimit(10000)

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


def main():
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    found = 0
    for crate, src in CRATES.items():
        src = os.path.join(root, src)
        modules = {}
        for folder, _, files in os.walk(src):
            for f in files:
                if f.endswith(".rs"):
                    modules[module_of(src, os.path.join(folder, f))] = os.path.join(folder, f)
        edges = {m: imports(m, p, modules) for m, p in modules.items()}
        top = collections.defaultdict(set)
        for a, targets in edges.items():
            for b in targets:
                if a and b and a[0] != b[0]:
                    top[a[:1]].add(b[:1])
        # Between files: a module and its own submodules may use each other.
        files = {a: {b for b in targets if a[: len(b)] != b and b[: len(a)] != a}
                 for a, targets in edges.items()}
        for level, graph in (("top-level modules", top), ("files", files)):
            for component in cycles(set(graph) | {t for ts in graph.values() for t in ts}, graph):
                found += 1
                names = ["::".join(m) or "crate" for m in component]
                print(f"{crate}: {level} import each other: {' <-> '.join(names)}")
    if found:
        sys.exit(1)
    print("module-cycles: no module of the three crates imports one that imports it back")


main()
