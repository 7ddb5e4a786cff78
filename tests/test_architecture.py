"""docs/architecture.md stays true: every module of vsim is in one layer of its table, and imports only
the vsim layers that row allows."""
import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "vsim"
TOP = {"vsim/__init__.py", "vsim/__main__.py"}  # sets MUJOCO_GL; runs the CLI


def layer_table() -> list[tuple[int, list[str], set[int]]]:
    """(layer, module paths, layers it may import) per row of the page's table."""
    rows = []
    for line in (ROOT / "docs" / "architecture.md").read_text().splitlines():
        match = re.match(r"\| (\d+)\. [^|]+\| (.+) \| (.+) \|$", line)
        if not match:
            continue
        layer, modules, allowed = int(match[1]), re.findall(r"`(vsim/[^`]*)`", match[2]), match[3]
        may = set(range(1, layer + 1)) if allowed == "everything" else {layer}
        for first, last in re.findall(r"(\d+)(?:-(\d+))?", allowed):
            may |= set(range(int(first), int(last or first) + 1))
        rows.append((layer, modules, may))
    return rows


def layer_of(path: str, table) -> int | None:
    """The layer of a module path: the row naming it or, failing that, the row naming its folder."""
    for exact in (True, False):
        for layer, modules, _ in table:
            if any(path == module if exact else (module.endswith("/") and path.startswith(module)) for module in modules):
                return layer
    return None


def module_path(name: str) -> str:
    candidate = PACKAGE.parent / (name.replace(".", "/") + ".py")
    return str(candidate.relative_to(ROOT)) if candidate.exists() else name.replace(".", "/") + "/__init__.py"


def vsim_imports(source: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(source.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
    return {name for name in names if name.startswith("vsim.") and (PACKAGE.parent / (name.replace(".", "/") + ".py")).exists()}


def test_every_module_has_a_layer_and_imports_only_the_layers_below():
    table = layer_table()
    assert len(table) == 8
    allowed = {layer: may for layer, _, may in table}
    wrong = []
    for source in sorted(PACKAGE.rglob("*.py")):
        path = str(source.relative_to(ROOT))
        if path in TOP or source.name == "__init__.py":
            continue
        layer = layer_of(path, table)
        assert layer is not None, f"{path} is in no layer of docs/architecture.md"
        for name in vsim_imports(source):
            imported = layer_of(module_path(name), table)
            if imported not in allowed[layer]:
                wrong.append(f"{path} (layer {layer}) imports {name} (layer {imported})")
    assert not wrong, "\n".join(wrong)
