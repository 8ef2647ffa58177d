"""The layering the README's Architecture section promises, checked on the source."""

from __future__ import annotations

import ast
import pathlib

SRC = pathlib.Path(__file__).resolve().parent.parent / "src"
PACKAGES = ("ftc_core", "ftc_ros", "ftc_sim", "ftc_controller", "ftc_supervisor", "ftc_compose")


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for pkg in PACKAGES:
        root = SRC / pkg
        for f in (root / pkg).rglob("*.py"):
            rel = f.relative_to(root).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _imports(name: str, path: pathlib.Path, known: set[str]) -> set[str]:
    """Every ftc module this one imports, at the top or inside a function."""
    tree = ast.parse(path.read_text())
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            cands = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            cands = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for c in cands:
            while c and c not in known:
                c = c.rsplit(".", 1)[0] if "." in c else ""
            if c and c != name:
                found.add(c)
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {m: _imports(m, p, known) for m, p in mods.items()}


def test_no_import_circle_anywhere():
    g = _graph()
    # a package's __init__ re-exporting its own modules is not a circle
    def edges(m):
        return {d for d in g[m] if not (m.startswith(d + ".") and d in g)}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in edges(m):
            if state.get(d) == 1:
                raise AssertionError("import circle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in g:
        if m not in state:
            visit(m)


def test_core_is_ros_free_and_nodes_do_not_import_the_offline_runner():
    g = _graph()
    for m, deps in g.items():
        if m.startswith("ftc_core"):
            assert not any(d.startswith(("ftc_ros", "ftc_sim", "ftc_controller",
                                         "ftc_supervisor")) for d in deps), (m, deps)
            text = _modules()[m].read_text()
            assert "import rclpy" not in text and "from rclpy" not in text, m
        if m.split(".")[0] in ("ftc_sim", "ftc_controller", "ftc_supervisor"):
            assert "ftc_core.scenario" not in deps, (m, deps)


def test_no_node_knows_it_may_be_composed():
    """ftc_compose builds the nodes; nothing else imports it (a node runs the same alone)."""
    for m, deps in _graph().items():
        if not m.startswith("ftc_compose"):
            assert not any(d.startswith("ftc_compose") for d in deps), (m, deps)


def test_the_core_configs_take_their_defaults_from_the_parameter_table():
    """One source of defaults: a ControllerConfig (and its phase-2 and filter configs) made
    with no arguments but the scenario's is what the default parameters build."""
    import dataclasses

    from ftc_core import build
    from ftc_core.controller import ControllerConfig
    from ftc_core.params import Params
    built = build.controller_config(Params.defaults())
    scenario = {"q0", "q_nominal_goal", "p_desired", "settle_at", "deadline", "driving_joint",
                "velocity_std", "hold_dither", "estimator"}
    own = ControllerConfig(q0=built.q0, q_nominal_goal=built.q_nominal_goal,
                           p_desired=built.p_desired)
    for f in dataclasses.fields(ControllerConfig):
        if f.name not in scenario:
            assert getattr(own, f.name) == getattr(built, f.name), f.name
    est = dataclasses.replace(built.estimator, position_std=0.0, velocity_std=0.0)
    assert est == type(est)()
