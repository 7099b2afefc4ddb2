"""The library's shape (issue 43): stages as subpackages that import only the stages before them,
no import circle, the simulation on the data format alone, light imports, short functions."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# the stages in the order they may import one another; the modules at gazegoal/'s top (the package
# itself, cli, logs, view, export) span stages and are checked for circles only
STAGES = ("constants", "data", "envs", "segmentation", "goals", "training", "study")


def modules() -> dict[str, Path]:
    """Every module of the package by its dotted name, envs/ as gazegoal.envs (its installed name)."""
    found = {}
    for base, package in ((ROOT / "gazegoal", "gazegoal"), (ROOT / "envs", "gazegoal.envs")):
        for path in base.rglob("*.py"):
            parts = path.relative_to(base).with_suffix("").parts
            if parts[0] == "envs":  # a link to envs/ in a checkout: read once, as gazegoal.envs
                continue
            name = ".".join((package, *parts)).removesuffix(".__init__")
            found[name] = path
    return found


MODULES = modules()


def imports(name: str) -> tuple[set[str], set[str]]:
    """The gazegoal modules ``name`` imports as it loads, and those it imports inside functions."""
    package = name if MODULES[name].name == "__init__.py" else name.rpartition(".")[0]
    at_load, later = set(), set()

    def targets(node) -> list[str]:
        if isinstance(node, ast.Import):
            return [a.name for a in node.names]
        base = node.module or ""
        if node.level:
            base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
        return [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]

    def visit(node, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                (later if in_function else at_load).update(t for t in targets(child) if t.startswith("gazegoal"))
            visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)))

    visit(ast.parse(MODULES[name].read_text()), False)
    return at_load - {name}, later - {name}


def stage(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else "gazegoal"


def circle(graph: dict[str, set[str]]) -> list[str]:
    """One circle of ``graph``, or [] when it has none."""
    done, path = set(), []

    def walk(node) -> list[str]:
        if node in path:
            return path[path.index(node):] + [node]
        if node in done:
            return []
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if found := walk(nxt):
                return found
        path.pop()
        done.add(node)
        return []

    for node in sorted(graph):
        if found := walk(node):
            return found
    return []


def test_no_import_circle_between_modules_nor_stages():
    loaded = {name: imports(name)[0] for name in MODULES}
    assert circle(loaded) == [], "modules that import each other as they load"
    stages: dict[str, set[str]] = {}
    for name in MODULES:
        for target in set.union(*imports(name)):
            if stage(target) != stage(name):
                stages.setdefault(stage(name), set()).add(stage(target))
    assert circle(stages) == [], "stages that import each other (lazy imports included)"


def test_each_stage_imports_only_the_stages_before_it():
    for name in MODULES:
        if stage(name) not in STAGES:
            continue
        for target in set.union(*imports(name)):
            if stage(target) in STAGES:
                assert STAGES.index(stage(target)) <= STAGES.index(stage(name)), f"{name} imports {target}"
        if stage(name) == "envs":  # the simulation writes the format and reads the shared facts, nothing more
            assert all(stage(t) in ("constants", "data", "envs") for t in set.union(*imports(name))), name


def test_no_function_over_80_lines():
    for path in [*ROOT.glob("gazegoal/**/*.py"), *ROOT.glob("envs/*.py"), *ROOT.glob("train/*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert node.end_lineno - node.lineno < 80, f"{path.relative_to(ROOT)}: {node.name}"


def test_the_study_scripts_are_thin():
    """compare.py, report.py and expert_regions.py hold their flags and a main that calls
    gazegoal.study (issue 43, item 6): one dataclass of arguments, their parsing, no logic of their own."""
    for script in ("compare.py", "report.py", "expert_regions.py"):
        tree = ast.parse((ROOT / "train" / script).read_text())
        classes = [node.name for node in tree.body if isinstance(node, ast.ClassDef)]
        functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
        assert len(classes) == 1 and functions <= {"parse", "parse_args", "main"}, (script, classes, functions)


@pytest.mark.parametrize("code, absent", [
    ("import gazegoal.segmentation.segment", ("h5py", "torch")),
    ("import gazegoal.training.config", ("robosuite", "mujoco", "torch")),
    ("import gazegoal.goals.schemes", ("robosuite", "torch")),
    ("sys.argv = ['report.py', '--help']; runpy.run_path('train/report.py', run_name='__main__')",
     ("torch", "robosuite")),
    ("import gazegoal.study; gazegoal.study.write_pages, gazegoal.study.load_episode_rows", ("torch", "robosuite")),
    *((f"sys.argv = ['{script}', '--help']; runpy.run_path('train/{script}', run_name='__main__')",
       ("torch", "robosuite", "mujoco")) for script in ("bc.py", "compare.py")),
])
def test_light_imports(code, absent):
    """In a fresh process: the segmenter without h5py, a config without the simulator, the report
    (its --help, and the study's pages from Python) and the training scripts' --help without torch."""
    probe = (f"import runpy, sys\nsys.path.insert(0, 'train')\ntry:\n    {code}\nexcept SystemExit:\n    pass\n"
             f"print(sorted(set({absent!r}) & set(sys.modules)))")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, check=False)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().splitlines()[-1] == "[]", f"{code} loads {result.stdout}"
