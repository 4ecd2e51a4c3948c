"""The layers are kept, not by habit (issue 21): solver at the bottom, then runtime's frame
types and file formats, then capture and viewer (independent of each other), then runtime's
commands, then bench; and no cycle among them (`bench.bench_layers`, which reads every
module's imports, lazy ones included)."""

from bench.bench_layers import LAYERS, layer_violations, part_edges, strongly_connected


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
