"""The layering of the extension and the document of its data contract.

- ``precompute/`` (the bpy-free core) and ``chebdiff_addon/`` (the Blender side) have no import
  cycles; the core imports no Blender module and neither imports a tool of the repository
  (``tests/``, ``benchmarks/``, ``studies/``, ``scripts/``) or ``analysis/``; inside the extension
  (which imports as ``bl_ext.<repository>.chebdiff``) both reach their own modules by relative imports.
- ``analysis/`` (the report, the figures and their studies) has no import cycles, imports no
  Blender module, the add-on or a tool, and stays out of the extension with ``studies/``.
- ``chebdiff_addon/`` has rooms, one subpackage per job, layered bottom to top as ``ROOMS`` lists them:
  a room's modules import their own room, the rooms below it, ``contract`` and ``precompute``, never a room
  above (``shading`` never imports ``bake`` or ``ui``, ``bake`` never ``ui``); only the add-on's root modules
  (``__init__``, ``handlers``) reach every room.
- ``docs/ARCHITECTURE.md``'s "Data contract" section lists exactly the names and values of
  ``chebdiff_addon/contract.py``.

Every import counts, also those inside functions (a lazy import is still a dependency).
Modules are read with :mod:`ast`, never imported, so the tests see what the code says. Module
names are dotted from the repository root, which is the extension's root package: the add-on's
``from ..precompute import tables`` is ``precompute.tables``.
"""
from __future__ import annotations

import ast
import importlib
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE, ADDON, ANALYSIS = "precompute", "chebdiff_addon", "analysis"
#: The repository's tools: nothing shipped in the extension may import them.
TOOLS = {"benchmarks", "tests", "studies", "scripts"}
#: Blender's modules, which the core must never import (it runs outside Blender too).
BLENDER = {"bpy", "bmesh", "gpu", "gpu_extras", "mathutils", "addon_utils", "bpy_extras", "cycles"}
#: The add-on's rooms, bottom to top: each may import those before it, none those after it.
ROOMS = ("shading", "bake", "ui")
#: The one module at the add-on's root that the rooms import.
SHARED = f"{ADDON}.contract"
CONTRACT = ROOT / ADDON / "contract.py"
ARCHITECTURE = ROOT / "docs" / "ARCHITECTURE.md"
CONTRACT_SECTION = "## Data contract"


@dataclass(frozen=True)
class Import:
    target: str  # the imported module (or the module an imported name belongs to), absolute
    relative: bool


def _module_name(path: Path) -> str:
    """The dotted name of a module file from the repository root (a package's ``__init__`` named as the package)."""
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules(package: str) -> dict[str, ast.Module]:
    """Module name → syntax tree of every module of ``package`` and its subpackages."""
    return {_module_name(path): ast.parse(path.read_text(encoding="utf-8"), str(path))
            for path in sorted((ROOT / package).rglob("*.py"))}


def _packages(package: str) -> set[str]:
    """``package`` and the dotted names of its subpackages."""
    return {_module_name(path) for path in (ROOT / package).rglob("__init__.py")}


def _imports(module: str, tree: ast.Module, known: set[str], packages: set[str]) -> set[Import]:
    """Every import of ``module`` (at any depth of its tree), resolved to absolute names.

    ``from X import y`` imports the module ``X.y`` when that is one of ``known``, else the name
    ``y`` of module ``X``. String arguments of ``importlib.import_module``, ``__import__`` and
    ``spec_from_file_location`` count as absolute imports of their top-level name.
    """
    package = module if module in packages else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(Import(alias.name, False) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(part for part in [*parts, node.module or ""] if part)
            else:
                base = node.module or ""
            for alias in node.names:
                submodule = f"{base}.{alias.name}" if base else alias.name
                found.add(Import(submodule if submodule in known or not base else base, bool(node.level)))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
                "import_module", "spec_from_file_location", "__import__"):
            for arg in node.args:
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    found.add(Import(arg.value.lstrip(".").split(".")[0].split("/")[0], False))
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every elementary cycle found by a depth-first search (each reported once, from its smallest node)."""
    found = []

    def visit(start, node, path, on_path):
        for nxt in sorted(graph.get(node, ())):
            if nxt == start:
                found.append(path + [start])
            elif nxt not in on_path and nxt > start:
                visit(start, nxt, path + [nxt], on_path | {nxt})

    for start in sorted(graph):
        visit(start, start, [start], {start})
    return found


@pytest.fixture(scope="module")
def extension():
    """Module name → its imports, for both packages (each resolved against both)."""
    trees = {**_modules(CORE), **_modules(ADDON)}
    packages = _packages(CORE) | _packages(ADDON)
    return {name: _imports(name, tree, set(trees), packages) for name, tree in trees.items()}


@pytest.fixture(scope="module")
def analysis():
    """Module name → its imports, for ``analysis/`` (resolved against the core's modules and its own)."""
    trees = {**_modules(CORE), **_modules(ANALYSIS)}
    return {name: _imports(name, tree, set(trees), {CORE, ANALYSIS}) for name, tree in trees.items()
            if name.split(".")[0] == ANALYSIS}


def _graph(extension, package: str) -> dict[str, set[str]]:
    inside = {name for name in extension if name == package or name.startswith(package + ".")}
    return {name: {i.target for i in extension[name] if i.target in inside and i.target != name} for name in inside}


def _tops(extension, package: str) -> dict[str, set[str]]:
    return {name: {i.target.split(".")[0] for i in imports} for name, imports in extension.items()
            if name == package or name.startswith(package + ".")}


@pytest.mark.parametrize("package, minimum", [(CORE, 20), (ADDON, 15)])
def test_no_import_cycles(extension, package, minimum):
    graph = _graph(extension, package)
    assert len(graph) > minimum
    cycles = _cycles(graph)
    assert not cycles, f"import cycles in {package}/: " + "; ".join(" → ".join(c) for c in cycles)


def test_core_imports_no_blender_and_no_tools(extension):
    forbidden = BLENDER | TOOLS | {ADDON, ANALYSIS}
    offending = {name: sorted(top & forbidden) for name, top in _tops(extension, CORE).items() if top & forbidden}
    assert not offending, f"precompute/ imports Blender, the add-on, analysis/ or repository tools: {offending}"


def test_addon_imports_no_tools(extension):
    forbidden = TOOLS | {ANALYSIS}
    offending = {name: sorted(top & forbidden) for name, top in _tops(extension, ADDON).items() if top & forbidden}
    assert not offending, f"chebdiff_addon/ imports analysis/ or repository tools: {offending}"


def test_analysis_has_no_cycles_and_imports_only_the_core(analysis):
    graph = _graph(analysis, ANALYSIS)
    assert len(graph) >= 7
    cycles = _cycles(graph)
    assert not cycles, "import cycles in analysis/: " + "; ".join(" → ".join(c) for c in cycles)
    forbidden = BLENDER | TOOLS | {ADDON}
    offending = {name: sorted(top & forbidden) for name, top in _tops(analysis, ANALYSIS).items() if top & forbidden}
    assert not offending, f"analysis/ imports Blender, the add-on or repository tools: {offending}"
    assert any(CORE in top for top in _tops(analysis, ANALYSIS).values())


def _room(module: str) -> str | None:
    """The room of an add-on module, None for the add-on's root modules."""
    parts = module.split(".")
    return parts[1] if len(parts) > 2 and parts[1] in ROOMS else None


def _upward_imports(imports: dict[str, set[Import]]) -> dict[str, list[str]]:
    """Add-on module → the add-on modules it imports against the rooms' order: a room above its own, or a
    root module other than ``contract`` (``__init__`` and ``handlers`` sit above every room)."""
    offending = {}
    for name, found in imports.items():
        room = _room(name)
        if room is None:
            continue
        allowed = set(ROOMS[: ROOMS.index(room) + 1])
        wrong = sorted(i.target for i in found if i.target.split(".")[0] == ADDON and i.target != SHARED
                       and _room(i.target) not in allowed)
        if wrong:
            offending[name] = wrong
    return offending


def test_addon_rooms_import_only_downward(extension):
    addon = {name: imports for name, imports in extension.items() if name.split(".")[0] == ADDON}
    assert {_room(name) for name in addon} == {*ROOMS, None}
    offending = _upward_imports(addon)
    assert not offending, f"add-on modules importing a room above their own (or a root module): {offending}"


def test_room_rule_sees_shading_import_ui():
    """The rule above can fail: a lazy import of a ui module inside a shading function is found."""
    source = "from .. import contract\nfrom . import nodes\ndef f():\n    from ..ui import panels\n"
    known = {f"{ADDON}.contract", f"{ADDON}.shading.nodes", f"{ADDON}.ui.panels"}
    module = f"{ADDON}.shading.material"
    found = _imports(module, ast.parse(source), known, {ADDON, f"{ADDON}.shading", f"{ADDON}.ui"})
    assert _upward_imports({module: found}) == {module: [f"{ADDON}.ui.panels"]}
    assert _upward_imports({f"{ADDON}.ui.panels": {Import(f"{ADDON}.shading.nodes", True)}}) == {}


def test_import_rules_see_an_import_of_analysis():
    """The rules above can fail: a lazy import of analysis inside a core function is found."""
    source = "def f():\n    from analysis import report\n"
    found = _imports("precompute.x", ast.parse(source), {"analysis.report"}, {CORE})
    assert {i.target.split(".")[0] for i in found} & {ANALYSIS}


def test_extension_imports_itself_relatively(extension):
    absolute = {name: sorted(i.target for i in imports if not i.relative and i.target.split(".")[0] in {CORE, ADDON})
                for name, imports in extension.items()}
    absolute = {name: targets for name, targets in absolute.items() if targets}
    assert not absolute, f"absolute imports of the extension's own packages (break inside Blender): {absolute}"


def test_imports_resolve_relative_and_function_level_imports():
    source = ("from ..precompute import tables\nfrom ..precompute.texgrid import TexelGrid\n"
              "from . import material as skin\nimport chebdiff_addon.nodes\n"
              "def f():\n    from .table_images import tables_record\n")
    known = {"precompute.tables", "precompute.texgrid", "chebdiff_addon.material", "chebdiff_addon.table_images",
             "chebdiff_addon.nodes"}
    assert _imports("chebdiff_addon.x", ast.parse(source), known, {CORE, ADDON}) == {
        Import("precompute.tables", True), Import("precompute.texgrid", True),
        Import("chebdiff_addon.material", True), Import("chebdiff_addon.table_images", True),
        Import("chebdiff_addon.nodes", False)}
    inside_init = _imports(ADDON, ast.parse("from .bake import batch\n"), {"chebdiff_addon.bake.batch"}, {ADDON})
    assert inside_init == {Import("chebdiff_addon.bake.batch", True)}


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize("folder", ["studies", ANALYSIS])
def test_studies_and_analysis_stay_out_of_the_extension(folder):
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text(encoding="utf-8"))
    assert f"/{folder}/" in manifest["build"]["paths_exclude_pattern"]
    build = ast.parse((ROOT / "scripts" / "build_extension.py").read_text(encoding="utf-8"))
    staged = next(node.value for node in build.body if isinstance(node, ast.Assign)
                  and any(getattr(t, "id", "") == "STAGED" for t in node.targets))
    names = {getattr(elt, "value", getattr(elt, "id", None)) for elt in staged.elts}
    assert "precompute" in names and folder not in names


# --------------------------------------------------------------------------- the data contract

def _contract_entries() -> dict[str, object]:
    """Every constant of contract.py by the name the document uses: ``NAME``, or ``NAME["key"]``
    for each entry of a dict. contract.py is executed without its imports, which may only bring
    in modules of ``precompute`` (it must not import bpy or the rest of the add-on)."""
    tree = ast.parse(CONTRACT.read_text(encoding="utf-8"), str(CONTRACT))
    namespace, body = {}, []
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.module == "__future__":
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            assert isinstance(node, ast.ImportFrom) and node.level == 2 and node.module == CORE, \
                f"contract.py may import only modules of precompute, not line {node.lineno}"
            for alias in node.names:
                namespace[alias.asname or alias.name] = importlib.import_module(f"{CORE}.{alias.name}")
        else:
            body.append(node)
    exec(compile(ast.Module(body=body, type_ignores=[]), str(CONTRACT), "exec"), namespace)
    entries = {}
    for name, value in namespace.items():
        if not re.fullmatch(r"[A-Z][A-Z0-9_]*", name):
            continue
        if isinstance(value, dict):
            entries.update({f'{name}["{key}"]': item for key, item in value.items()})
        else:
            entries[name] = value
    return entries


def _contract_section() -> str:
    text = ARCHITECTURE.read_text(encoding="utf-8")
    assert text.count(CONTRACT_SECTION + "\n") == 1, f"docs/ARCHITECTURE.md needs one '{CONTRACT_SECTION}' section"
    section = text.split(CONTRACT_SECTION + "\n", 1)[1]
    return re.split(r"^## ", section, flags=re.MULTILINE)[0]


def _documented_entries(section: str) -> dict[str, object]:
    """The section's table rows whose first cell is a `NAME` or `NAME["key"]`: name → its `value` cell."""
    documented = {}
    for line in section.splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if len(cells) < 2 or not re.fullmatch(r'`[A-Z][A-Z0-9_]*(\["\w+"\])?`', cells[0]):
            continue
        name = cells[0].strip("`")
        assert name not in documented, f"{name} is listed twice in the data contract"
        documented[name] = ast.literal_eval(cells[1].strip("`"))
    return documented


def test_data_contract_document_matches_contract_module():
    entries, documented = _contract_entries(), _documented_entries(_contract_section())
    assert len(entries) > 20
    missing = sorted(set(entries) - set(documented))
    assert not missing, f"in chebdiff_addon/contract.py but not in ARCHITECTURE.md's data contract: {missing}"
    unknown = sorted(set(documented) - set(entries))
    assert not unknown, f"in ARCHITECTURE.md's data contract but not in chebdiff_addon/contract.py: {unknown}"
    wrong = {name: (documented[name], entries[name]) for name in entries if documented[name] != entries[name]}
    assert not wrong, f"values in ARCHITECTURE.md (document, code) differ from contract.py: {wrong}"


def test_viewport_draws_as_many_lights_as_the_group_evaluates():
    assert _contract_entries()["MAX_LIGHTS"] == importlib.import_module(f"{CORE}.glsl").MAX_LIGHTS


@pytest.mark.parametrize("package", [CORE, ADDON, ANALYSIS])
def test_layout_lists_every_module(package):
    """ARCHITECTURE.md's layout names every file of the package under the package's own entry."""
    layout = ARCHITECTURE.read_text(encoding="utf-8").split("## Layout\n", 1)[1].split("\n## ", 1)[0]
    entry = re.search(rf"^- `{package}/`.*?(?=^- |\Z)", layout, flags=re.MULTILINE | re.DOTALL)
    assert entry is not None, f"docs/ARCHITECTURE.md's layout has no entry for {package}/"
    missing = []
    for path in sorted((ROOT / package).rglob("*.py")):
        folder = path.parent.relative_to(ROOT / package)
        text = entry.group(0)
        if folder.parts:  # a room's modules under the room's own item: "  - `room/` ..." and its nested items
            room = re.search(rf"^  - `{folder.as_posix()}/`.*?(?=^  - |\Z)", text, flags=re.MULTILINE | re.DOTALL)
            text = room.group(0) if room else ""
        if f"`{path.name}`" not in text:
            missing.append(path.relative_to(ROOT / package).as_posix())
    assert not missing, f"{package}/ files missing from docs/ARCHITECTURE.md's layout: {missing}"


def test_documents_name_only_existing_contract_constants():
    """A ``contract.NAME`` anywhere in the documents or the code names a constant that exists."""
    names = {name.split("[")[0] for name in _contract_entries()}
    paths = [ARCHITECTURE, ROOT / "README.md", *sorted((ROOT / ADDON).rglob("*.py"))]
    stale = sorted({f"{path.relative_to(ROOT)}: contract.{name}" for path in paths
                    for name in re.findall(r"\bcontract\.([A-Z][A-Z0-9_]*)", path.read_text(encoding="utf-8"))
                    if name not in names})
    assert not stale, f"references to constants contract.py does not define: {stale}"
