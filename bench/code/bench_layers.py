"""The project's import graph between its parts, measured (issue 21): which part imports which,
the cycles among them, and the modules over 500 lines.

    .venv/bin/python -m bench.code.bench_layers [--out bench/results/layers.json]

A part is a package, or `runtime`'s two layers taken apart: ``runtime.formats`` and the frame
types (`TYPES`), which issue 21 puts at the bottom beside `solver`, and the rest of
``runtime`` (the commands, the live loop, the sinks). Imports are read from the source
(`ast`), at any depth (a function's lazy import counts: it is a dependency all the same).
Cycles are the strongly connected parts of that graph (Tarjan).
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("solver", "runtime", "capture", "viewer", "bench")
#: The packages of ``runtime``'s bottom layer: its frame types and its file formats.
TYPES = ("runtime.types",)
MAX_LINES = 500


def part_of(module: str) -> str | None:
    """The part a dotted module name belongs to, or None outside the project."""
    if any(module == t or module.startswith(t + ".") for t in TYPES + ("runtime.formats",)):
        return "runtime.types+formats"
    top = module.split(".")[0]
    return top if top in PACKAGES else None


def module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Every project module ``path`` imports, at any depth."""
    tree = ast.parse(path.read_text(), str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one node."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


#: The layers, bottom first: a part may import only parts of lower layers; parts of one
#: layer are independent of each other (issue 21).
LAYERS = (("solver",), ("runtime.types+formats",), ("capture", "viewer"), ("runtime",),
          ("bench",))


def part_edges() -> tuple[dict[tuple[str, str], list[str]], list[tuple[str, int]]]:
    """The imports between parts, ``{(importing, imported): ["module -> import", ...]}``, and
    the modules (not bench's) over `MAX_LINES` lines."""
    edges: dict[tuple[str, str], list[str]] = {}
    long_modules = []
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            name = module_name(path)
            lines = len(path.read_text().splitlines())
            if lines > MAX_LINES and package != "bench":
                long_modules.append((name, lines))
            source = part_of(name)
            for imported in imports_of(path):
                target = part_of(imported)
                if target is not None and target != source:
                    edges.setdefault((source, target), []).append(f"{name} -> {imported}")
    return edges, long_modules


def layer_violations(edges) -> list[str]:
    """The imports `LAYERS` forbids: upwards, or between the parts of one layer."""
    rank = {part: k for k, layer in enumerate(LAYERS) for part in layer}
    return sorted(why for (a, b), whys in edges.items() if rank[a] <= rank[b] for why in whys)


def main() -> None:
    from bench.common import bench_arguments, write_report

    args = bench_arguments(__doc__, "layers")
    edges, long_modules = part_edges()
    graph: dict[str, set[str]] = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
    cycles = strongly_connected(graph)
    print("imports between parts (importing -> imported: count, an example):")
    for (a, b), why in sorted(edges.items()):
        print(f"  {a:22} -> {b:22} {len(why):3d}  e.g. {sorted(why)[0]}")
    print(f"cycles among parts: {cycles or 'none'}")
    violations = layer_violations(edges)
    print(f"imports against the layers {LAYERS}: {violations or 'none'}")
    print(f"modules over {MAX_LINES} lines: " + ", ".join(f"{n} ({k})" for n, k in
                                                        sorted(long_modules, key=lambda x: -x[1])))
    write_report(args.out, {"edges": {f"{a} -> {b}": sorted(v) for (a, b), v in edges.items()},
                            "cycles": cycles, "violations": violations,
                            "long_modules": long_modules})


if __name__ == "__main__":
    main()
