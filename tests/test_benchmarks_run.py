"""benchmarks/run.py writes docs/benchmarks.md and its sections all or nothing (issue 11: a benchmark
that failed on its imports used to leave a page without its section, 170 lines gone)."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = [("a.py", "benchmarks_a.md"), ("b.py", "benchmarks_b.md"), ("c.py", "benchmarks_c.md")]


def load_run_module():
    spec = importlib.util.spec_from_file_location("benchmarks_run", ROOT / "benchmarks" / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def old_docs(docs: Path) -> dict[str, str]:
    docs.mkdir()
    pages = {"benchmarks.md": "# Benchmarks\n\nold a\n\nold b\n\nold c\n"}
    pages.update({section: f"old {section[11]}\n" for _, section in SCRIPTS})
    for name, text in pages.items():
        (docs / name).write_text(text)
    return pages


def contents(docs: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in docs.iterdir()}


def fake(fails: set[str], ran: list[str]):
    def run(script: str, out: Path) -> bool:
        ran.append(script)
        if script in fails:
            return False
        out.write_text(f"new {script[0]}\n")
        return True
    return run


def test_a_failing_script_writes_nothing(tmp_path):
    docs = tmp_path / "docs"
    before = old_docs(docs)
    ran: list[str] = []
    failed = load_run_module().run_all(SCRIPTS, fake({"b.py"}, ran), docs)
    assert failed == ["b.py"]
    assert ran == ["a.py", "b.py"]  # stops at the failure: c would be measured for nothing
    assert contents(docs) == before  # not even a's new section, and no temporary folder left


def test_all_succeed_replaces_every_section_and_the_page(tmp_path):
    docs = tmp_path / "docs"
    old_docs(docs)
    assert load_run_module().run_all(SCRIPTS, fake(set(), []), docs) == []
    after = contents(docs)
    assert after["benchmarks_b.md"] == "new b\n"
    page = after["benchmarks.md"]
    assert page.startswith("# Benchmarks\n") and "new a\n\nnew b\n\nnew c\n" in page and "old" not in page
    assert sorted(after) == ["benchmarks.md", "benchmarks_a.md", "benchmarks_b.md", "benchmarks_c.md"]


def test_only_joins_the_new_section_with_the_others_last_ones(tmp_path):
    docs = tmp_path / "docs"
    old_docs(docs)
    ran: list[str] = []
    assert load_run_module().run_all(SCRIPTS, fake(set(), ran), docs, only="b.py") == []
    assert ran == ["b.py"]
    assert "old a\n\nnew b\n\nold c\n" in (docs / "benchmarks.md").read_text()


def test_a_script_that_writes_no_section_counts_as_failed(tmp_path):
    docs = tmp_path / "docs"
    before = old_docs(docs)
    failed = load_run_module().run_all(SCRIPTS, lambda script, out: True, docs)
    assert failed == ["a.py"]
    assert contents(docs) == before


FAKE_SCRIPT = """import sys
from pathlib import Path
{body}
out = sys.argv[sys.argv.index("--out") + 1] if "--out" in sys.argv else Path(__file__).resolve().parents[1] / "docs" / "{section}"
Path(out).write_text("new {name}\\n")
"""


def test_run_py_with_a_script_failing_on_its_imports_leaves_docs_as_they_were(tmp_path):
    # run.py as `PYTHONPATH=src python benchmarks/run.py` runs it, in a copy of the layout with
    # stand-in scripts: perception.py fails on its imports as it did outside the venv
    (tmp_path / "benchmarks").mkdir()
    shutil.copy(ROOT / "benchmarks" / "run.py", tmp_path / "benchmarks" / "run.py")
    docs = tmp_path / "docs"
    docs.mkdir()
    sections = {"core.py": "benchmarks_core.md", "perception.py": "benchmarks_perception.md", "twin.py": "benchmarks_twin.md"}
    for script, section in sections.items():
        body = "import a_module_that_is_not_installed" if script == "perception.py" else ""
        (tmp_path / "benchmarks" / script).write_text(FAKE_SCRIPT.format(body=body, section=section, name=script))
        (docs / section).write_text("old section\n" * 50)
    (docs / "benchmarks.md").write_text("# Benchmarks\n" + "old section\n" * 150)
    before = contents(docs)
    proc = subprocess.run([sys.executable, str(tmp_path / "benchmarks" / "run.py")], cwd=tmp_path,
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 1
    assert contents(docs) == before
    assert "perception.py failed: nothing written" in proc.stderr


def test_the_readmes_speed_numbers_are_on_the_benchmark_pages():
    # the README quotes the measured numbers by hand: each must be one that benchmarks/run.py wrote
    import re

    readme = (ROOT / "README.md").read_text()
    speed = readme[readme.index("\n## Speed\n"):]
    speed = speed[:speed.index("\n## ", 1)]
    measured = re.findall(r"(?<![\w.,])\d{1,3}(?:,\d{3})+(?:\.\d+)?(?![\w])|(?<![\w.,])\d+\.\d+(?![\w])", speed)
    assert len(measured) >= 20, speed
    pages = "\n".join(p.read_text() for p in sorted((ROOT / "docs").glob("benchmarks*.md")))
    for n in measured:
        assert re.search(rf"(?<![\d.,]){re.escape(n)}(?![\d])", pages), f"README's {n} is on no docs/benchmarks*.md page"
