"""The core must stay pure: no I/O, clocks, threads or global randomness (DESIGN: one brain)."""

import ast
from pathlib import Path

import swarmctl.core

FORBIDDEN = {
    "pymavlink",
    "zenoh",
    "socket",
    "time",
    "threading",
    "asyncio",
    "subprocess",
    "random",
    "os",
    "multiprocessing",
    "selectors",
    "datetime",
}
CORE = Path(swarmctl.core.__file__).parent


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_no_core_module_imports_io_clocks_threads_or_global_random():
    files = sorted(CORE.glob("*.py"))
    assert len(files) >= 10
    offenders = {f.name: sorted(_imports(f) & FORBIDDEN) for f in files if _imports(f) & FORBIDDEN}
    assert offenders == {}


def test_core_never_touches_numpys_global_random_state():
    for f in CORE.glob("*.py"):
        assert "np.random" not in f.read_text(), f.name


def test_only_the_adapters_import_pymavlink_or_zenoh_on_the_controller_side():
    root = CORE.parent
    users = {str(f.relative_to(root)) for f in root.rglob("*.py") if _imports(f) & {"pymavlink", "zenoh"}}
    assert users == {"runtime/mavlink_link.py", "runtime/zenoh_link.py"}
