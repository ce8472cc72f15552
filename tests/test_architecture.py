"""The layering of docs/architecture.md, checked on the source: data flows target → kinematics → joints → bus → port,
and the emulator behind the port imports nothing above it (so it and dynamixel_sdk check each other on the wire).

Each package module may import only the pantilt modules its layer allows; a new module must be placed in a layer
here, so a newcomer's misplaced import fails with the rule it breaks.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "pantilt"

# module prefix -> pantilt modules (prefixes) it may import. Checked longest prefix first.
ALLOWED: dict[str, tuple[str, ...]] = {
    # The exception tree; it re-exports the wire enums of the protocol's constants (which import nothing).
    "pantilt.errors": ("pantilt.protocol.constants",),
    # Every wire constant, defined once: imports nothing of pantilt.
    "pantilt.protocol.constants": (),
    # The neutral codec and framer, shared by the driver and the emulator: only the errors below it.
    "pantilt.protocol": ("pantilt.errors", "pantilt.protocol"),
    # The shared checks of numbers (finite reals, 3-vectors): usable by every layer, so they import only the errors.
    "pantilt._validate": ("pantilt.errors",),
    # One notion of time for the controller, the emulator and the runner.
    "pantilt.clock": ("pantilt.errors",),
    "pantilt.quaternion": ("pantilt.errors", "pantilt._validate"),
    "pantilt.camera": ("pantilt.errors", "pantilt._validate", "pantilt.quaternion"),
    # geometry.py (the scalar solve) and batch.py (the vectorised sequence, built on geometry).
    "pantilt.kinematics": ("pantilt.errors", "pantilt._validate", "pantilt.quaternion", "pantilt.kinematics"),
    "pantilt.targets": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.quaternion",
        "pantilt.kinematics",
        "pantilt.vision.detection",
    ),
    # The camera's image: intrinsics, detections (below the targets: one parser reads every stream line) and the
    # tracker (which makes targets). Never the controller or the CLI: they use it.
    "pantilt.vision": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.quaternion",
        "pantilt.kinematics",
        "pantilt.targets",
        "pantilt.vision",
    ),
    "pantilt.vision.detection": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.quaternion",
        "pantilt.kinematics",
        "pantilt.vision.intrinsics",
    ),
    "pantilt.vision.intrinsics": ("pantilt.errors", "pantilt._validate"),
    "pantilt.models": ("pantilt.errors", "pantilt._validate", "pantilt.models"),
    "pantilt.joint": ("pantilt.errors", "pantilt._validate", "pantilt.models"),
    # The emulator: the wire protocol and servo behaviour, from the spec. Never the bus, the controller or the SDK.
    "pantilt.sim": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.clock",
        "pantilt.models",
        "pantilt.protocol",
        "pantilt.sim",
    ),
    # The driver layer: the SDK and the shared codec (stuffing fixes); never the emulator.
    "pantilt.bus": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.models",
        "pantilt.protocol",
        "pantilt.bus",
        "pantilt.clock",
    ),
    # MockBus builds on the emulator's servo model and its rules of who hears and who answers (nothing else of it).
    "pantilt.bus.mock": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.models",
        "pantilt.protocol",
        "pantilt.bus",
        "pantilt.clock",
        "pantilt.sim.servo",
        "pantilt.sim.rules",
    ),
    "pantilt.config": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.models",
        "pantilt.joint",
        "pantilt.kinematics",
        "pantilt.quaternion",
        "pantilt.targets",
        "pantilt.config",
        "pantilt.protocol.constants",
        "pantilt.vision.intrinsics",
    ),
    # The validation also reads a dxlsim:// port with the emulator's own URL parser (imported lazily, for such a
    # port only): an unknown option is refused when the config loads, naming the file and bus.port.
    "pantilt.config.parse": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.models",
        "pantilt.joint",
        "pantilt.kinematics",
        "pantilt.quaternion",
        "pantilt.targets",
        "pantilt.config",
        "pantilt.protocol.constants",
        "pantilt.vision.intrinsics",
        "pantilt.sim.urlhandler",
        "pantilt.sim.network",
    ),
    # TOML text in and out, and the in-place editor: nothing about rigs.
    "pantilt.config.toml_edit": ("pantilt.errors", "pantilt._validate"),
    "pantilt.controller": (
        "pantilt.controller",
        "pantilt.protocol.constants",
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.clock",
        "pantilt.quaternion",
        "pantilt.kinematics",
        "pantilt.targets",
        "pantilt.models",
        "pantilt.joint",
        "pantilt.bus",
        "pantilt.config",
    ),
    # The script model and runner: targets played on a controller (sim is play on the emulated rig).
    "pantilt.scenario": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.quaternion",  # a scripted vehicle's attitude
        "pantilt.targets",
        "pantilt.controller",
        "pantilt.config",
        "pantilt.kinematics",
        "pantilt.scenario",
        "pantilt.vision",
    ),
    # Keyframed sections as joint-space paths: pure planning on the geometry, nothing that moves a rig.
    "pantilt.scenario.paths": ("pantilt.kinematics",),
    # The MAVLink gimbal endpoint: on top of the controller (its public setpoint API), beside the CLI.
    "pantilt.mavlink": (
        "pantilt.errors",
        "pantilt._validate",
        "pantilt.clock",
        "pantilt.quaternion",
        "pantilt.kinematics",
        "pantilt.targets",
        "pantilt.controller",
        "pantilt.config",
        "pantilt.mavlink",
    ),
    "pantilt.cli": ("pantilt",),  # the top: builds a controller (or an emulator) and calls it
    "pantilt.__main__": ("pantilt.cli",),
    "pantilt": ("pantilt.errors", "pantilt._validate"),  # __init__: eager imports only; the rest is lazy (PEP 562)
}

FORBIDDEN_EXTERNAL = {"pantilt.sim": {"dynamixel_sdk", "dynamixel_easy_sdk"}, "": {"scipy"}}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: list[tuple[int, str]] = []
    in_type_checking: set[int] = set()
    for node in ast.walk(tree):
        # `if TYPE_CHECKING:` imports are for annotations only (the package's lazy exports): no runtime dependency.
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            in_type_checking.update(id(n) for n in ast.walk(node))
    for node in ast.walk(tree):
        if id(node) in in_type_checking:
            continue
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


def _rule(module: str) -> tuple[str, tuple[str, ...]]:
    for prefix in sorted(ALLOWED, key=len, reverse=True):
        if module == prefix or module.startswith(prefix + "."):
            return prefix, ALLOWED[prefix]
    raise AssertionError(f"{module} is in no layer of tests/test_architecture.py: place it there")


MODULES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_imports_follow_the_layers(path: Path) -> None:
    module = _module_name(path)
    layer, allowed = _rule(module)
    bad = []
    for line, imported in _imports(path):
        top = imported.split(".")[0]
        for prefix, names in FORBIDDEN_EXTERNAL.items():
            if (not prefix or module.startswith(prefix)) and top in names:
                bad.append(f"line {line}: {imported} (never imported by {prefix or 'the package'})")
        if top != "pantilt" or imported == module:
            continue
        if module == "pantilt" and imported == "pantilt":
            continue
        if not any(imported == a or imported.startswith(a + ".") for a in allowed):
            bad.append(f"line {line}: {imported} (layer {layer} may import {', '.join(allowed) or 'nothing'})")
    assert not bad, f"{module} breaks the layering:\n  " + "\n  ".join(bad)


def test_nothing_but_the_cli_imports_the_cli_or_the_controller_from_below() -> None:
    offenders = []
    for path in MODULES:
        module = _module_name(path)
        for line, imported in _imports(path):
            if imported.startswith("pantilt.cli") and not module.startswith(("pantilt.cli", "pantilt.__main__")):
                offenders.append(f"{module} line {line}: {imported}")
    assert offenders == []


def test_the_driver_never_imports_the_emulator() -> None:
    """The driver talks to any port; the emulator sits behind one (``dxlsim://``) and must stay replaceable by a real
    bus: ``pantilt.bus.dynamixel`` shares only the codec with it (pantilt.protocol)."""
    path = PACKAGE / "bus" / "dynamixel.py"
    found = [f"line {line}: {name}" for line, name in _imports(path) if name.startswith("pantilt.sim")]
    assert found == []
    assert any(name.startswith("pantilt.protocol") for _, name in _imports(path))


def test_the_protocol_constants_import_nothing_and_the_codec_only_the_errors() -> None:
    for path in sorted((PACKAGE / "protocol").glob("*.py")):
        names = {name for _, name in _imports(path) if name.split(".")[0] == "pantilt"}
        if path.name == "constants.py":
            assert names == set(), path
        else:
            assert all(n == "pantilt.errors" or n.startswith("pantilt.protocol") for n in names), (path, names)


def test_every_layer_rule_names_a_real_module() -> None:
    names = {_module_name(p) for p in MODULES}
    for prefix in ALLOWED:
        assert any(n == prefix or n.startswith(prefix + ".") for n in names), prefix


def _module_level_imports(path: Path) -> list[str]:
    """The pantilt modules ``path`` imports when it loads: top-level statements (and their ``if``/``try``
    blocks), not inside a function (a lazy import), not under ``if TYPE_CHECKING:``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: list[str] = []

    def visit(nodes: list[ast.stmt]) -> None:
        for node in nodes:
            if isinstance(node, ast.Import):
                found.extend(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.append(node.module)
            elif isinstance(node, ast.If):
                if getattr(node.test, "id", None) != "TYPE_CHECKING":
                    visit(node.body)
                visit(node.orelse)
            elif isinstance(node, ast.Try):
                visit(node.body)
                for handler in node.handlers:
                    visit(handler.body)
                visit(node.orelse)
                visit(node.finalbody)

    visit(tree.body)
    return [name for name in found if name.split(".")[0] == "pantilt"]


def test_no_import_cycles_when_modules_load() -> None:
    """Module-level imports form no cycle (Tarjan's strongly connected components over the package's modules). A
    lazy import inside a function is how a lower room asks a higher one at run time (the config model asks its
    parser to validate a changed copy); at load time the arrows point one way."""
    names = {_module_name(p) for p in MODULES}
    graph: dict[str, set[str]] = {}
    for path in MODULES:
        module = _module_name(path)
        deps = set()
        for imported in _module_level_imports(path):
            parts = imported.split(".")
            while parts and ".".join(parts) not in names:
                parts.pop()  # "from pantilt.x import name": the module pantilt.x
            target = ".".join(parts)
            if parts and target != module:
                deps.add(target)
        graph[module] = deps
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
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
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    assert cycles == [], f"import cycles at load time: {cycles}"


def test_nothing_imports_the_cli_and_the_controller_imports_neither_cli_nor_scenario() -> None:
    offenders = []
    for path in MODULES:
        module = _module_name(path)
        for line, imported in _imports(path):
            if imported.startswith("pantilt.cli") and not module.startswith(("pantilt.cli", "pantilt.__main__")):
                offenders.append(f"{module} line {line}: {imported}")
            if module.startswith("pantilt.controller") and imported.startswith(("pantilt.scenario", "pantilt.mavlink")):
                offenders.append(f"{module} line {line}: {imported} (the controller sits below them)")
    assert offenders == []
