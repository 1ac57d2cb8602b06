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


# layer order of DESIGN.md, bottom to top: the folder tree is the layering. A package may import
# only its own level or below. cli sits on top: it dispatches to every command, the ROS bringup
# included (which starts the nodes as processes); the ROS nodes never import it.
LAYERS = ["errors", "elementwise", "checks", "control", "vision", "sim", "report", "experiments", "ros", "cli"]
CORE = {"errors", "elementwise", "checks", "control", "vision", "sim"}


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "errors"  # snpd/__init__ holds only the version


def test_every_module_sits_in_a_layer():
    top = {p.stem if p.is_file() else p.name for p in SRC.iterdir() if p.name != "__pycache__" and p.name != "__init__.py"}
    assert top == set(LAYERS), f"top-level modules and packages {sorted(top)} against the layers {LAYERS}"


def test_import_layering():
    for py in SRC.rglob("*.py"):
        rel = py.relative_to(SRC.parent).with_suffix("")
        mod = ".".join(rel.parts)
        own = _layer(mod)
        for node in ast.walk(ast.parse(py.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names if node.module == "snpd"]
            for name in names:
                if own in CORE:
                    assert not name.startswith(("matplotlib", "rclpy")), f"{mod} imports {name}"
                if name.startswith("snpd.") or name == "snpd":
                    dep = _layer(name) if name != "snpd" else "errors"
                    assert LAYERS.index(dep) <= LAYERS.index(own), f"{mod} imports {name} from above"


def test_setup_py_is_readable_by_colcon():
    # colcon's ament_python build runs setup.py up to its configuration and reads the result back
    # with ast.literal_eval; a SpecifierSet (pyproject's requires-python) made that fail
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from setuptools import setup  # noqa: F401  (setuptools' distutils)\n"
        "from distutils.core import run_setup\n"
        "dist = run_setup('setup.py', script_args=('--dry-run',), stop_after='config')\n"
        "skip = ('cmdclass', 'distclass', 'ext_modules', 'metadata')\n"
        "data = {k: v for k, v in dist.__dict__.items() if not k.startswith('_') and not callable(v)"
        " and k not in skip and k not in dist.display_option_names}\n"
        "data['metadata'] = {k: v for k, v in dist.metadata.__dict__.items() if k not in ('license_files', 'provides_extras')}\n"
        "sys.stdout.write(repr(data))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    data = ast.literal_eval(out.stdout)
    assert data["metadata"]["name"] == "snpd" and data["python_requires"] == ">=3.11"
    assert ("share/snpd", ["package.xml"]) in data["data_files"]
