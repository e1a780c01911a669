"""The documentation site builds strictly, and its API reference holds every public name.

``mkdocs build --strict`` (mkdocs.yml at the clone's root) fails on a broken link or anchor,
a page missing from the nav, a cross-reference that names nothing and a docstring the
Python handler cannot parse. It writes into a temporary folder, never into the clone.

The public functions and classes of ``rip_gym``, ``nmpc`` and ``ilc`` are read from the
sources: a module's ``__all__`` where it has one (a name it imports stands for the
definition it imports), else its names without a leading underscore, as the handler's
``public`` filter shows them. Each must have a docstring and its own anchor in the built
reference.

The docstrings are Markdown, as the handler renders them: a cross-reference is
``[`name`][module.name]`` (or ``[`module.name`][]``), code is in backticks, a code
block is indented after a line ending in one colon. A Sphinx role (``:func:`name```)
or literal-block marker (``::``) would show on the site as text.
"""

import ast
import os
import pathlib
import re
import subprocess
import sys

import pytest
from published import README, ROOT, read
from test_layers import MODULES  # {module: its syntax tree}, every module of rip_gym, nmpc and ilc

pytest.importorskip("mkdocstrings_handlers.python")  # the docs extra, which the test extra holds

DEFINITIONS = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)


def dunder_all(tree: ast.Module) -> list[str] | None:
    """The module's ``__all__``, or None if it has none."""
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in node.targets):
            return list(ast.literal_eval(node.value))
    return None


def definition(module: str, name: str) -> tuple[str, ast.AST] | None:
    """(path, node) of the function or class `name` of `module`, followed through its imports;
    None for anything else (a constant, a module, a name from outside the packages)."""
    for node in MODULES[module].body:
        if isinstance(node, DEFINITIONS) and node.name == name:
            return f"{module}.{name}", node
        if isinstance(node, ast.ImportFrom) and node.module in MODULES and node.level == 0:
            if any((alias.asname or alias.name) == name for alias in node.names):
                return definition(node.module, name)
    return None


def public_objects() -> dict[str, ast.AST]:
    """{path where defined: node} of every public function and class of the packages."""
    found = {}
    for module, tree in MODULES.items():
        names = dunder_all(tree)
        if names is None:
            names = [n.name for n in tree.body if isinstance(n, DEFINITIONS) and not n.name.startswith("_")]
        found.update(filter(None, (definition(module, name) for name in names)))
    return found


PUBLIC = public_objects()


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> pathlib.Path:
    """The site as ``mkdocs build --strict`` writes it, into a temporary folder."""
    folder = tmp_path_factory.mktemp("site")
    before = sorted(p.name for p in ROOT.iterdir())
    command = [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(folder)]
    # NO_MKDOCS_2_WARNING: mkdocs-material's notice about MkDocs 2.0, printed on every build
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    built = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr
    assert sorted(p.name for p in ROOT.iterdir()) == before, "mkdocs wrote into the clone"
    return folder


def test_the_site_builds_strictly_into_a_temporary_folder(site):
    pages = {p.relative_to(site).as_posix() for p in site.rglob("index.html")}
    assert {"index.html", "environment/index.html", "api/nmpc/index.html", "changelog/index.html"} <= pages


def test_the_public_names_are_read_from_every_module():
    assert {
        "rip_gym.envs.env.RotaryInvertedPendulumEnv",
        "nmpc.policy.NMPCPolicy",
        "ilc.learning.learn",
    } <= set(PUBLIC)
    # a package's re-export stands for its definition, which its own module need not list
    assert "rip_gym.identification.fit.ConventionWarning" in PUBLIC
    assert not any(path.rpartition(".")[2].startswith("_") for path in PUBLIC)


def test_every_public_function_and_class_has_a_docstring():
    missing = sorted(path for path, node in PUBLIC.items() if not (ast.get_docstring(node) or "").strip())
    assert not missing, "public names without a docstring:\n" + "\n".join(missing)


def test_every_public_module_function_and_class_is_in_the_api_reference(site):
    anchors = set()
    for page in (site / "api").rglob("index.html"):
        anchors |= set(re.findall(r'id="([\w.]+)"', page.read_text(encoding="utf-8")))
    missing = sorted((set(MODULES) | set(PUBLIC)) - anchors)
    assert not missing, "not in the API reference (docs/api/*.md):\n" + "\n".join(missing)


# a role as the Markdown renders it (its target in <code>), or a line's closing "::"
SPHINX_MARKUP = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|data|obj|exc|const|ref):(?:<code>|`)|::</p>")


def test_the_site_shows_no_sphinx_markup(site):
    found = [
        f"{page.relative_to(site).as_posix()}: {m.group(0)!r}"
        for page in sorted(site.rglob("*.html"))
        for m in SPHINX_MARKUP.finditer(page.read_text(encoding="utf-8"))
    ]
    assert not found, f"{len(found)} Sphinx roles or markers shown as text:\n" + "\n".join(found[:20])


def test_the_markup_pattern_finds_a_role_and_a_marker_as_the_site_would_show_them():
    assert SPHINX_MARKUP.search("as in :func:<code>rip_gym.evaluation.evaluate.evaluate</code>")
    assert SPHINX_MARKUP.search("with generalized momentum <code>p</code>::</p>")
    assert not SPHINX_MARKUP.search('<a class="autorefs autorefs-internal" href="#x"><code>evaluate</code></a>: ok</p>')


def test_the_readmes_links_reach_their_files():
    # The README links the pages by their paths in docs/, so that they work on GitHub too.
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", read(README))
    local = [t for t in targets if "://" not in t]
    assert {"docs/getting-started.md", "docs/api/index.md", "CHANGELOG.md"} <= set(local)
    assert [t for t in local if not (ROOT / t).is_file()] == []
