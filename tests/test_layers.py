"""The layers point one way: read from the import statements of every module, not from a list.

Each module of ``rip_gym`` says its layer in its docstring's first line (``Layer N: ...``)
and lives in that layer's folder; a plugin module (``nmpc``, ``ilc``) says ``Plugin NAME,
layer N: ...``, the highest rip_gym layer it builds on. A module may import its own layer
and those below, never above; no import cycle anywhere, imports inside functions
included; and ``rip_gym`` never imports a plugin.
"""

import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("rip_gym", "nmpc", "ilc")
PLUGINS = ("nmpc", "ilc")
# rip_gym's folders and their layers; the modules beside them (files, plotting, jobs, ...)
# are utilities of layer 0.
FOLDERS = {
    "rip_gym": 1,  # the package itself registers the env by its entry-point string
    "rip_gym.model": 1,
    "rip_gym.sim": 2,
    "rip_gym.envs": 3,
    "rip_gym.estimation": 3,  # estimators from the angles and the torque, for any policy
    "rip_gym.rig": 3,  # real rigs, beside the env: the protocol, the emulator, the devices
    "rip_gym.policies": 4,
    "rip_gym.evaluation": 5,
    "rip_gym.identification": 5,
    "rip_gym.training": 6,
    "rip_gym.cli": 7,
}
FIRST_LINE = re.compile(r"^(?:Plugin (?P<plugin>\w+), layer|Layer) (?P<layer>\d)\b")


def module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, ast.Module]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            found[module_name(path)] = ast.parse(path.read_text(encoding="utf-8"), str(path))
    return found


MODULES = modules()


def _type_checking_only(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> bool:
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return True
    return False


def imports_of(name: str, tree: ast.Module) -> set[str]:
    """The project modules `name` imports, at the top or inside functions (not for type checking)."""
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    package = name if (ROOT / name.replace(".", "/") / "__init__.py").exists() else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        # only an import statement is traced up to a TYPE_CHECKING guard: tracing every node
        # cost collecting the suite seconds
        if not isinstance(node, (ast.Import, ast.ImportFrom)) or _type_checking_only(node, parents):
            continue
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        else:
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + [base]).strip(".")
            # `from pkg import mod` imports the module pkg.mod; `from mod import name`, mod
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
        found |= {t for t in targets if t.split(".")[0] in PACKAGES}
    found.discard(name)
    return found


GRAPH = {name: imports_of(name, tree) for name, tree in MODULES.items()}


def declared_layer(name: str) -> tuple[str | None, int]:
    doc = ast.get_docstring(MODULES[name]) or ""
    match = FIRST_LINE.match(doc)
    assert match, f"{name}: the docstring's first line must say its layer ('Layer N: ...'), got {doc[:60]!r}"
    return match["plugin"], int(match["layer"])


def folder_layer(name: str) -> int:
    path = (ROOT / name.replace(".", "/")).with_suffix(".py")
    if path.is_file() and path.parent == ROOT / "rip_gym":
        return 0
    key = max((k for k in FOLDERS if name == k or name.startswith(k + ".")), key=len)
    return FOLDERS[key]


@pytest.mark.parametrize("name", sorted(MODULES))
def test_every_module_says_its_layer_and_sits_in_its_folder(name):
    plugin, layer = declared_layer(name)
    top = name.split(".")[0]
    if top in PLUGINS:
        assert plugin == top, f"{name}: a plugin module's first line is 'Plugin {top}, layer N: ...'"
    else:
        assert plugin is None and layer == folder_layer(name), (
            f"{name} says layer {layer}; its folder is layer {folder_layer(name)}"
        )


def test_no_import_reaches_a_higher_layer():
    upward = [
        f"{a} (layer {declared_layer(a)[1]}) imports {b} (layer {declared_layer(b)[1]})"
        for a, targets in GRAPH.items()
        for b in targets
        if declared_layer(b)[1] > declared_layer(a)[1]
    ]
    assert not upward, "\n".join(upward)


def test_rip_gym_never_imports_a_plugin():
    crossing = [f"{a} imports {b}" for a, ts in GRAPH.items() if a.split(".")[0] == "rip_gym" for b in ts
                if b.split(".")[0] in PLUGINS]  # fmt: skip
    assert not crossing, "\n".join(crossing)


def test_plugins_do_not_import_each_other():
    crossing = [f"{a} imports {b}" for a, ts in GRAPH.items() for b in ts
                if a.split(".")[0] in PLUGINS and b.split(".")[0] in PLUGINS and a.split(".")[0] != b.split(".")[0]]  # fmt: skip
    assert not crossing, "\n".join(crossing)


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's components of more than one module (or a module importing itself)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    assert strongly_connected(GRAPH) == []


def test_the_cycle_finder_finds_cycles():
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert strongly_connected({"a": {"b"}, "b": set()}) == []


def test_the_graph_sees_lazy_and_from_imports():
    assert "rip_gym.model.params" in GRAPH["rip_gym"]
    assert "rip_gym.evaluation.evaluate" in GRAPH["rip_gym.evaluation.compare"]  # `from pkg import mod`
    code = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from rip_gym.cli import main\n"
        "def f():\n    from rip_gym.training import train\n    import nmpc.policy\n"
    )
    found = imports_of("rip_gym.model.angles", ast.parse(code))
    assert found == {"rip_gym.training.train", "nmpc.policy"}  # inside a function: seen; typing only: not
