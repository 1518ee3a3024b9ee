"""The package's imports point one way (docs/architecture.md).

Every ``import`` of a previewctl module inside previewctl, at module level or
inside a function, is read from the source with :mod:`ast`. Two rules:

1. no upward import: a module of a layer imports only its own layer or lower
   ones (the table ``LAYERS``);
2. no cycle between modules (an ``import`` inside a function included).

The test fails with the offending edges, so it can fail: ``test_the_checker_sees``
feeds it a made-up upward import and a made-up cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from _helpers import parsed

ROOT = Path(__file__).resolve().parent.parent / "src" / "previewctl"

# the package's sources parsed once per run (_helpers.parsed), in the worker of the other source checks
pytestmark = pytest.mark.xdist_group("source")

#: the layers, lowest first: systems and models -> design -> runtime -> simulation -> the controller
#: kinds (adaptive, constrained, controllers) -> metrics
#: -> experiments / reproduce -> config and CLI (the top-level package is the facade)
LAYERS: dict[str, int] = {
    "errors": 0,
    "_validation": 0,
    "_checks": 0,
    "_numba": 0,
    "_docs": 0,
    "_atomic": 0,
    "_signals": 0,
    "_limits": 0,
    "options": 0,
    "_version": 0,
    "_lti": 0,
    "kinds": 0,
    "system": 1,
    "nonlinear": 1,
    "interop": 2,
    "models": 2,
    "design": 3,
    "estimator": 3,
    "runtime": 4,
    "simulation": 5,
    "adaptive": 6,
    "constrained": 6,
    "controllers": 7,
    "metrics": 8,
    "plots": 9,
    "experiments": 10,
    "reproduce": 11,
    "walking": 11,
    "campaign": 11,
    "config": 12,
    "tune": 13,
    "cli": 14,
    "__main__": 14,
    "": 15,  # previewctl/__init__.py, the public facade
}


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path, root: Path = ROOT) -> list[tuple[str, int]]:
    """The previewctl modules ``path`` imports (module level and in functions), with line numbers."""
    mod = module_name(path, root)
    package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(parsed(path)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # "from pkg import name": the module pkg.name when it is one, else pkg (resolved in graph)
            names = [f"{target}.{a.name}" for a in node.names]
            for name in names:
                if name.startswith("previewctl"):
                    out.append((name, node.lineno))
        elif isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.startswith("previewctl")]
    return out


def graph(root: Path = ROOT) -> dict[str, set[str]]:
    modules = {module_name(p, root): p for p in root.rglob("*.py")}
    edges: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        for target, _ in imports_of(path, root):
            # resolve "from pkg import name" to the module when name is one
            while target not in modules and "." in target:
                target = target.rsplit(".", 1)[0]
            if target in modules and target != mod:
                edges[mod].add(target)
    return edges


def layer(mod: str) -> int:
    parts = mod.split(".")
    top = parts[1] if len(parts) > 1 else ""
    if top not in LAYERS:
        raise KeyError(f"module {mod} is in no layer: add its top-level name to LAYERS")
    return LAYERS[top]


def upward(edges: dict[str, set[str]]) -> list[str]:
    return sorted(
        f"{a} (layer {layer(a)}) -> {b} (layer {layer(b)})"
        for a, targets in edges.items()
        for b in targets
        if layer(b) > layer(a)
    )


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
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
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def _without_init_fanout(edges: dict[str, set[str]]) -> dict[str, set[str]]:
    """A package's ``__init__`` re-exporting its own submodules is not a cycle with them."""
    return {a: {b for b in bs if not b.startswith(a + ".")} for a, bs in edges.items()}


def test_no_upward_import() -> None:
    bad = upward(graph())
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_no_import_cycle() -> None:
    found = cycles(_without_init_fanout(graph()))
    assert not found, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in found)


def test_every_module_has_a_layer() -> None:
    for mod in graph():
        layer(mod)


def test_the_checker_sees(tmp_path: Path) -> None:
    pkg = tmp_path / "previewctl"
    (pkg / "design").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "design" / "__init__.py").write_text("")
    (pkg / "simulation.py").write_text("from .design import preview\n")
    # an upward import inside a function, and a cycle design.preview <-> simulation
    (pkg / "design" / "preview.py").write_text("def f():\n    from ..simulation import x\n")
    edges = graph(pkg)
    assert upward(edges) == ["previewctl.design.preview (layer 3) -> previewctl.simulation (layer 5)"]
    assert cycles(_without_init_fanout(edges)) == [["previewctl.design.preview", "previewctl.simulation"]]
    with pytest.raises(KeyError, match="in no layer"):
        layer("previewctl.somewhere_new")


def private_imports(root: Path = ROOT) -> list[str]:
    """``from a.b import _name`` where ``_name`` is not a module and ``a.b`` is in another top-level
    package than the importer (a package's privates are its own; its private *modules* are not
    reported, nor the low-level helpers of the package root's ``_`` modules)."""
    modules = {module_name(p, root): p for p in root.rglob("*.py")}
    out = []
    for mod, path in modules.items():
        top = mod.split(".")[1] if "." in mod else ""
        for target, line in imports_of(path, root):
            owner, name = target.rsplit(".", 1)
            owner_top = owner.split(".")[1] if "." in owner else ""
            if (not name.startswith("_") or name.startswith("__") or target in modules
                    or owner_top.startswith("_") or owner_top == top or owner == "previewctl"):
                continue
            out.append(f"{mod}:{line} imports {owner}.{name}")
    return sorted(out)


#: the cross-package privates still imported (importer -> owner), each with its reason
PRIVATE_IMPORTS_KEPT = {
    # the batched adaptive kernel shares the fixed batch kernel's einsum cache (one per process)
    ("previewctl.adaptive.kernels.batch", "previewctl.simulation.kernels.batch"),
    # the estimator's detectability checks are the duals of the design's stabilizability checks,
    # built from the same balancing and PBH margins (docs/estimation.md)
    ("previewctl.estimator._checks", "previewctl.design.assumptions"),
    ("previewctl.estimator.disturbance", "previewctl.design.assumptions"),
}


def test_no_package_imports_another_packages_privates() -> None:
    # issue 23: the self-tuning redesign used design/preview.py's privates; it now uses a documented
    # package-internal interface. What is left is listed above, with its reason.
    found = {}
    for f in private_imports():
        where, _, target = f.split(" ")
        found[(where.split(":")[0], target.rsplit(".", 1)[0])] = f
    extra = sorted(v for k, v in found.items() if k not in PRIVATE_IMPORTS_KEPT)
    assert not extra, "private names imported across packages:\n" + "\n".join(extra)


def test_the_private_import_checker_sees(tmp_path: Path) -> None:
    pkg = tmp_path / "previewctl"
    for sub in ("design", "adaptive"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "design" / "preview.py").write_text("def _fast():\n    pass\n")
    (pkg / "design" / "_compiled.py").write_text("")
    (pkg / "design" / "other.py").write_text("from .preview import _fast\n")  # same package: fine
    (pkg / "adaptive" / "st.py").write_text("from ..design.preview import _fast\nfrom ..design import _compiled\n")
    assert private_imports(pkg) == ["previewctl.adaptive.st:1 imports previewctl.design.preview._fast"]
