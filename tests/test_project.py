"""Project-level checks: the README's commands, CI, and the import layering of DESIGN.md."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "snpd"


def readme_commands():
    return re.findall(r"```bash\n(.+?)\n```", (ROOT / "README.md").read_text())


def test_readme_begins_with_two_commands_and_ci_runs_the_test_one():
    text = (ROOT / "README.md").read_text()
    cmds = readme_commands()
    assert text.index(cmds[0]) < text.index(cmds[1]) < text.index("## ")
    assert "snpd reproduce" in cmds[0] and "pytest" in cmds[1]
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == cmds[1]


# layer order of DESIGN.md: a module may import only modules at its own level or below
# cli sits on top: it dispatches to every command, the ROS bringup included (which starts the
# nodes as processes); the ROS nodes never import it
LAYERS = ["errors", "neuron", "baselines", "formation", "shapes", "vision", "sim", "experiment", "batch", "report", "sweep_report", "config", "reproduce", "compare", "disturbance", "sweep", "ros", "cli"]
CORE = {"neuron", "formation", "vision", "sim"}


def _layer(module: str) -> str:
    part = module.split(".")[1] if module.startswith("snpd.") else module
    return {"cli_vision": "cli", "cli_ros": "cli", "cli_compare": "cli"}.get(part, part)


def test_import_layering():
    for py in SRC.rglob("*.py"):
        rel = py.relative_to(SRC.parent).with_suffix("")
        mod = ".".join(rel.parts)
        own = _layer(mod) if mod != "snpd.__init__" else "errors"
        if own not in LAYERS:
            continue
        for node in ast.walk(ast.parse(py.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                if own in CORE:
                    assert not name.startswith(("matplotlib", "rclpy")), f"{mod} imports {name}"
                if name.startswith("snpd."):
                    dep = _layer(name)
                    assert LAYERS.index(dep) <= LAYERS.index(own), f"{mod} imports {name} from above"
