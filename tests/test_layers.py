"""The layers are kept, not by habit (issue 21): solver at the bottom, then runtime's frame
types and file formats, then capture and viewer (independent of each other), then runtime's
commands, then bench; and no cycle among them. Checked twice: by import-linter's contracts in
`pyproject.toml` (`lint-imports`), and by `bench.code.bench_layers`, which reads every module's
imports, lazy ones included, and also keeps runtime's bottom layer from the rest of runtime."""

import subprocess
import sys
from pathlib import Path

from bench.code.bench_layers import LAYERS, layer_violations, part_edges, strongly_connected

REPO = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"


def lint_imports(*config: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT_IMPORTS), "--no-cache", *map(str, config)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def test_the_import_linter_contracts_are_kept():
    done = lint_imports()
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "2 kept, 0 broken" in done.stdout


def test_the_import_linter_finds_a_broken_layer(tmp_path):
    """A contract the code does break (solver above runtime) is reported broken."""
    config = tmp_path / "upside_down.toml"
    config.write_text('[tool.importlinter]\nroot_packages = ["solver", "runtime"]\n'
                      '[[tool.importlinter.contracts]]\nname = "upside down"\n'
                      'type = "layers"\nlayers = ["solver", "runtime"]\n')
    done = lint_imports(config)
    assert done.returncode != 0 and "BROKEN" in done.stdout, done.stdout[-2000:]


def test_every_import_goes_down_the_layers():
    edges, _ = part_edges()
    assert set(p for edge in edges for p in edge) <= {p for layer in LAYERS for p in layer}
    violations = layer_violations(edges)
    assert not violations, "\n".join(violations[:20])


def test_no_cycle_among_the_parts():
    edges, _ = part_edges()
    graph = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
    assert strongly_connected(graph) == []


def test_a_cycle_and_an_upward_import_are_found():
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [
        ["a", "b", "c"]]
    assert layer_violations({("solver", "runtime"): ["solver.x -> runtime.y"],
                             ("capture", "viewer"): ["capture.z -> viewer.w"],
                             ("runtime", "solver"): ["runtime.y -> solver.x"]}) == [
        "capture.z -> viewer.w", "solver.x -> runtime.y"]
