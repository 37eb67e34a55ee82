"""The layer contract: package arrows run one way, the core and the protocol stay pure, only the
adapters import pymavlink or zenoh, and nobody imports another package's private names.

    swarmctl.protocol, swarmctl.geo      (standard library only)
        ^
    swarmctl.config                      (+ protocol, geo)
        ^
    swarmctl.core                        (+ numpy; no I/O, clocks, threads, global RNG)
        ^
    swarmctl.runtime                     (+ core; pymavlink only in mavlink_link, zenoh only in zenoh_link)
        ^
    swarmctl.cli                         (robot commands; simulator commands plug in by entry point)
        ^                         ^
    simulated_vehicles            gcs    (either may use swarmctl's public modules; never each other)
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIRST_PARTY = ("swarmctl", "simulated_vehicles", "gcs")
STDLIB = set(sys.stdlib_module_names)
IO_MODULES = {"socket", "time", "threading", "asyncio", "subprocess", "random", "os", "multiprocessing",
              "selectors", "select", "datetime", "signal", "io", "shutil", "tempfile"}  # fmt: skip

# package prefix -> (first-party packages it may import, third-party packages it may import)
ALLOWED: dict[str, tuple[set[str], set[str]]] = {
    "swarmctl.protocol": (set(), {"orjson"}),  # a parser, no I/O: state messages are decoded by the hundred
    "swarmctl.geo": (set(), set()),
    "swarmctl.netutil": (set(), set()),
    "swarmctl.lifeline": (set(), set()),  # process plumbing: the standard library's ctypes alone
    "swarmctl.sessions": ({"swarmctl.protocol"}, set()),
    "swarmctl.private_files": (set(), set()),
    "swarmctl.credentials": ({"swarmctl.protocol", "swarmctl.private_files"}, set()),
    "swarmctl.tls": ({"swarmctl.private_files"}, {"cryptography"}),
    "swarmctl.secrets_dir": ({"swarmctl.protocol", "swarmctl.private_files", "swarmctl.credentials", "swarmctl.tls",
                              "swarmctl.runtime.mavlink_signing"}, set()),
    "swarmctl.config": ({"swarmctl.protocol", "swarmctl.geo"}, set()),
    "swarmctl.core": ({"swarmctl.protocol", "swarmctl.config", "swarmctl.core.separation_jit",
                       "swarmctl.core.rng_jit", "swarmctl.core.division_jit", "swarmctl.core.avoid_jit",
                       "swarmctl.core.roam_jit", "swarmctl.core.perception_jit",
                       "swarmctl.core.hearing_jit", "swarmctl.core.search_jit"}, {"numpy"}),
    # the compiled stages: imported only when the batch engine asks for them (a robot never loads numba)
    "swarmctl.core.jit_numpy": (set(), {"numpy", "numba"}),
    "swarmctl.core.separation_jit": ({"swarmctl.core.jit_numpy"}, {"numpy", "numba"}),
    "swarmctl.core.rng_jit": ({"swarmctl.core.jit_numpy"}, {"numpy", "numba"}),
    "swarmctl.core.division_jit": (
        {"swarmctl.protocol", "swarmctl.core.jit_numpy", "swarmctl.core.rng_jit"},
        {"numpy", "numba"},
    ),
    "swarmctl.core.avoid_jit": ({"swarmctl.protocol", "swarmctl.core.jit_numpy"}, {"numpy", "numba"}),
    "swarmctl.core.roam_jit": ({"swarmctl.protocol", "swarmctl.core.jit_numpy", "swarmctl.core.spiral"},
                               {"numpy", "numba"}),
    "swarmctl.core.perception_jit": ({"swarmctl.core.jit_numpy"}, {"numpy", "numba"}),
    "swarmctl.core.hearing_jit": ({"swarmctl.core.jit_numpy"}, {"numpy", "numba"}),
    "swarmctl.core.search_jit": (
        {"swarmctl.core.jit_numpy", "swarmctl.core.perception_jit", "swarmctl.core.rng_jit"}, {"numpy", "numba"}
    ),
    "swarmctl.runtime": ({"swarmctl.protocol", "swarmctl.config", "swarmctl.core", "swarmctl.geo",
                          "swarmctl.private_files", "swarmctl.credentials", "swarmctl.lifeline"},
                         {"numpy", "pymavlink", "zenoh"}),
    "swarmctl.cliutil": ({"swarmctl.config"}, set()),
    "swarmctl.cli": ({"swarmctl.cliutil", "swarmctl.config", "swarmctl.protocol", "swarmctl.runtime",
                      "swarmctl.credentials", "swarmctl.secrets_dir", "swarmctl.lifeline"}, set()),
    "simulated_vehicles": ({"swarmctl"}, {"numpy", "numba", "pymavlink", "scipy", "matplotlib", "tqdm", "dask"}),
    "gcs": ({"swarmctl.protocol", "swarmctl.geo", "swarmctl.cliutil", "swarmctl.sessions", "swarmctl.credentials",
             "swarmctl.runtime.zenoh_link", "swarmctl.runtime.mavlink_signing", "swarmctl.runtime.mavlink_frames",
             "swarmctl.lifeline"},
            {"pymavlink", "zenoh", "rich", "matplotlib", "aiohttp"}),
}  # fmt: skip
# Modules that must not do I/O or read clocks: the core, the protocol, and the sans-IO robot.
PURE = ("swarmctl.protocol", "swarmctl.core", "swarmctl.config", "swarmctl.runtime.machine",
        "swarmctl.runtime.events", "swarmctl.runtime.neighbours", "swarmctl.runtime.clock")  # fmt: skip
ADAPTERS = {
    "pymavlink": {
        "swarmctl.runtime.mavlink_link",
        "swarmctl.runtime.mavlink_signing",
        "swarmctl.runtime.mavlink_frames",
    },
    "zenoh": {"swarmctl.runtime.zenoh_link"},
}


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    target: str  # fully resolved module imported from
    names: tuple[str, ...]  # names imported from it ("" for `import x`)
    line: int


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> list[Import]:
    mod = _module_name(path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [Import(mod, a.name, ("",), node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append(Import(mod, target, tuple(a.name for a in node.names), node.lineno))
    return out


def _sources() -> list[Path]:
    return sorted(p for pkg in FIRST_PARTY for p in (ROOT / pkg).rglob("*.py"))


ALL_IMPORTS = [imp for path in _sources() for imp in _imports(path)]


def _rule(module: str) -> tuple[set[str], set[str]]:
    best = max((k for k in ALLOWED if module == k or module.startswith(k + ".")), key=len, default=None)
    assert best is not None, f"{module} belongs to no layer: add it to ALLOWED"
    return ALLOWED[best]


def _within(target: str, prefixes: set[str]) -> bool:
    return any(target == p or target.startswith(p + ".") for p in prefixes)


def _top(name: str) -> str:
    return name.split(".")[0]


def test_the_scan_sees_every_package():
    mods = {i.module for i in ALL_IMPORTS}
    for must in ("swarmctl.core.controller", "swarmctl.runtime.machine", "simulated_vehicles.batch.engine",
                 "gcs.cli", "swarmctl.protocol.state"):  # fmt: skip
        assert must in mods


def wrong_way(imports: list[Import]) -> list[str]:
    """Every import the layer rules do not allow."""
    wrong = []
    for imp in imports:
        first, third = _rule(imp.module)
        same_layer = _top(imp.target) == _top(imp.module) and _rule(imp.target) is _rule(imp.module)
        if _top(imp.target) in FIRST_PARTY:
            if not same_layer and not _within(imp.target, first):
                wrong.append(f"{imp.module}:{imp.line} imports {imp.target}")
        elif _top(imp.target) not in STDLIB and _top(imp.target) not in third:
            wrong.append(f"{imp.module}:{imp.line} imports third-party {imp.target}")
    return wrong


def test_package_arrows_run_one_way():
    assert wrong_way(ALL_IMPORTS) == []


@pytest.mark.parametrize(
    "module, target",
    [
        ("swarmctl.core.controller", "simulated_vehicles.world"),  # the brain may not know the world
        ("swarmctl.runtime.robot", "simulated_vehicles.launch"),
        ("swarmctl.cli", "simulated_vehicles.commands"),
        ("swarmctl.protocol.state", "numpy"),  # the protocol is standard library only
        ("swarmctl.core.kalman", "zenoh"),
        ("simulated_vehicles.host", "gcs.model"),  # neither side of the top imports the other
        ("gcs.cli", "simulated_vehicles.world"),
        ("gcs.model", "swarmctl.core.state"),  # the ground station reads the protocol, not the core
    ],
)
def test_the_contract_catches_a_wrong_way_import(module, target):
    """The checker itself can fail: the same scan, with one injected wrong-way import."""
    assert wrong_way([*ALL_IMPORTS, Import(module, target, ("x",), 1)]) == [
        f"{module}:1 imports " + (f"third-party {target}" if target.split(".")[0] not in FIRST_PARTY else target)
    ]


def test_nobody_imports_another_modules_private_names():
    private = [
        f"{i.module}:{i.line} takes {n} from {i.target}"
        for i in ALL_IMPORTS
        for n in i.names
        if n.startswith("_") and not n.startswith("__") and _top(i.target) in FIRST_PARTY
    ]
    private += [f"{i.module}:{i.line} imports {i.target}" for i in ALL_IMPORTS
                if any(part.startswith("_") and not part.startswith("__") for part in i.target.split("."))
                and _top(i.target) in FIRST_PARTY]  # fmt: skip
    assert private == []


@pytest.mark.parametrize("prefix", PURE)
def test_pure_layers_import_no_io_clock_thread_or_process_module(prefix):
    offenders = [f"{i.module}:{i.line} imports {i.target}" for i in ALL_IMPORTS
                 if _within(i.module, {prefix}) and _top(i.target) in IO_MODULES]  # fmt: skip
    assert offenders == []


def test_the_core_never_touches_numpys_global_random_state():
    for f in (ROOT / "swarmctl" / "core").rglob("*.py"):
        assert "np.random" not in f.read_text(), f.name


def test_only_the_adapters_import_pymavlink_or_zenoh_on_the_robot_side():
    for lib, allowed in ADAPTERS.items():
        users = {i.module for i in ALL_IMPORTS if _top(i.target) == lib and i.module.startswith("swarmctl.")}
        assert users == allowed, lib
