"""docs/architecture.md stays true: every module of vsim is named in one layer of its table, and imports only
the vsim layers that row allows (absolute and relative imports, of modules and of packages, __init__ files too)."""
import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "vsim"
TOP = {"vsim/__init__.py", "vsim/__main__.py"}  # sets MUJOCO_GL and registers the envs (the page says so); runs the CLI


def layer_table() -> list[tuple[int, list[str], set[str], set[int]]]:
    """(layer, module paths, bare module names, layers it may import) per row of the page's table."""
    rows = []
    for line in (ROOT / "docs" / "architecture.md").read_text().splitlines():
        match = re.match(r"\| (\d+)\. [^|]+\| (.+) \| (.+) \|$", line)
        if not match:
            continue
        layer, cells, allowed = int(match[1]), match[2], match[3]
        quoted = re.findall(r"`([^`]*)`", cells)
        modules = [name for name in quoted if name.startswith("vsim/")]
        names = {name for name in quoted if re.fullmatch(r"[a-z_0-9]+", name)}
        may = set(range(1, layer + 1)) if allowed == "everything" else {layer}
        for first, last in re.findall(r"(\d+)(?:-(\d+))?", allowed):
            may |= set(range(int(first), int(last or first) + 1))
        rows.append((layer, modules, names, may))
    return rows


def layer_of(path: str, table) -> int | None:
    """The layer of a module path: the row naming the file, or the row naming its folder and the module in it
    (a folder's __init__ by the folder alone); an __init__ that imports nothing of vsim is a bare package, layer 1."""
    for layer, modules, _, _ in table:
        if path in modules:
            return layer
    stem = Path(path).stem
    for layer, modules, names, _ in table:
        for module in modules:
            if module.endswith("/") and path.startswith(module) and "/" not in path[len(module):]:
                if stem == "__init__" or stem in names:
                    return layer
    if stem == "__init__" and not vsim_imports(ROOT / path):
        return 1
    return None


def resolved(name: str) -> str | None:
    """The vsim file a dotted name is (a module, or a package's __init__), None for an attribute."""
    base = PACKAGE.parent / name.replace(".", "/")
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.exists():
            return str(candidate.relative_to(ROOT))
    return None


def vsim_imports(source: Path) -> set[str]:
    """The vsim files ``source`` imports."""
    package = source.relative_to(ROOT).with_suffix("").parts[:-1]
    names = set()
    for node in ast.walk(ast.parse(source.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(package[: len(package) - node.level + 1]) if node.level else ""
            module = ".".join(part for part in (base, node.module or "") if part)
            names.add(module)
            names |= {f"{module}.{alias.name}" for alias in node.names}
    files = {resolved(name) for name in names if name == "vsim" or name.startswith("vsim.")}
    return files - {None, str(source.relative_to(ROOT))}


def layer_errors(table) -> list[str]:
    allowed = {layer: may for layer, _, _, may in table}
    wrong = []
    for source in sorted(PACKAGE.rglob("*.py")):
        path = str(source.relative_to(ROOT))
        if path in TOP:
            continue
        layer = layer_of(path, table)
        if layer is None:
            wrong.append(f"{path} is in no layer of docs/architecture.md (its row names neither it nor it in its folder)")
            continue
        for imported_path in sorted(vsim_imports(source)):
            imported = layer_of(imported_path, table)
            if imported_path not in TOP and imported not in allowed[layer]:
                wrong.append(f"{path} (layer {layer}) imports {imported_path} (layer {imported})")
    return wrong


def test_every_module_has_a_layer_and_imports_only_the_layers_below():
    table = layer_table()
    assert len(table) == 8
    assert not layer_errors(table), "\n".join(layer_errors(table))


def test_the_check_sees_package_relative_and_init_imports(tmp_path, monkeypatch):
    """An upward import of a package, a relative one and one in an __init__ are each found (a reviewer added
    all three to vsim/measurement.py and the earlier check passed)."""
    table = layer_table()
    measurement = (PACKAGE / "measurement.py").read_text()
    for upward in ("import vsim.envs\n", "from .run import runner\n", "from vsim.controllers import Command\n"):
        monkeypatch.setattr(Path, "read_text", lambda self, _text=measurement + upward, _real=Path.read_text: (
            _text if self == PACKAGE / "measurement.py" else _real(self)))
        assert any(error.startswith("vsim/measurement.py (layer 2) imports") for error in layer_errors(table)), upward
    monkeypatch.undo()
    init = (PACKAGE / "vision" / "__init__.py").read_text()
    monkeypatch.setattr(Path, "read_text", lambda self, _real=Path.read_text: (
        init + "from vsim.run import runner\n" if self == PACKAGE / "vision" / "__init__.py" else _real(self)))
    assert any(error.startswith("vsim/vision/__init__.py (layer 4) imports vsim/run/runner.py") for error in layer_errors(table))
