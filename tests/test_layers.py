"""forestcl's imports go one way: no import cycle anywhere in the package, and app/'s modules
import only the layers below them (every import statement counts, those inside functions too)."""

import ast
from pathlib import Path

import forestcl

PACKAGE = Path(forestcl.__file__).resolve().parent

# app/'s layers, bottom first; a module may import app modules of earlier layers only.
APP_LAYERS = [{"config", "flags"}, {"recipe"}, {"jobs"}, {"cluster"}, {"animate", "gui"}, {"cli"}]


def modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def import_graph() -> dict[str, set[str]]:
    """Each module of forestcl and the modules of forestcl it imports."""
    mods = modules()

    def resolve(name):
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name

    graph = {}
    for name, path in mods.items():
        here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                base = (".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module else []))
                        if node.level else node.module)
                targets |= {base} | {f"{base}.{a.name}" for a in node.names}
        graph[name] = {resolve(t) for t in targets
                       if t == "forestcl" or t.startswith("forestcl.")} - {name, ""}
    return graph


def cycles(graph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, found, counter = {}, {}, [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycle_in_forestcl():
    assert cycles(import_graph()) == []


def test_app_imports_only_downward():
    graph = import_graph()
    layer = {name: k for k, names in enumerate(APP_LAYERS) for name in names}
    assert set(layer) == {p.stem for p in (PACKAGE / "app").glob("*.py")} - {"__init__"}
    upward = [(name, other) for name in layer for other in graph[f"forestcl.app.{name}"]
              if other.startswith("forestcl.app.")
              and layer[other.rpartition(".")[2]] >= layer[name]]
    assert upward == []


def test_the_graph_sees_imports_inside_functions():
    graph = import_graph()
    assert "forestcl.app.gui" in graph["forestcl.app.cli"]          # cmd_gui's, in a function
    assert "forestcl.trace.render" in graph["forestcl.app.jobs"]    # FrameRenderer's


if __name__ == "__main__":      # python tests/test_layers.py: the graph's size and any cycle
    graph = import_graph()
    print(f"{len(graph)} modules of forestcl, {sum(map(len, graph.values()))} imports between them")
    for component in cycles(graph):
        print("cycle:", ", ".join(component))
        for name in component:
            for other in sorted(graph[name] & set(component)):
                print(f"    {name} imports {other}")
    print("cycles:", len(cycles(graph)))
