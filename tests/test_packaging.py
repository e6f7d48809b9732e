"""The package layout: `platform/` must never shadow the standard library module."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_stdlib_platform__imported_from_repository_root__is_the_standard_library():
    out = subprocess.run(
        [sys.executable, "-c", "import platform; print(platform.system())"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    )
    assert out.stdout.strip() in {"Linux", "Darwin", "Windows"}


def test_magarro_platform__imported_from_repository_root__is_the_project_folder():
    out = subprocess.run(
        [sys.executable, "-c", "import magarro.platform.acl as a; print(a.__file__)"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    )
    assert Path(out.stdout.strip()) == ROOT / "platform" / "acl.py"


def test_pytest_collection__from_repository_root__works():
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "--co", "-q", "tests/test_packaging.py"],
        cwd=ROOT, capture_output=True, text=True,
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_every_source_folder__is_listed_as_a_package_in_pyproject():
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    packages = set(config["packages"])
    roots = {v: k for k, v in config["package-dir"].items()}
    for folder, package in roots.items():
        for path in (ROOT / folder).rglob("*.py"):
            relative = path.parent.relative_to(ROOT / folder)
            name = ".".join([package, *relative.parts]) if relative.parts else package
            assert name in packages, f"{path} lies in {name}, which pyproject.toml does not list"


def test_test_modules__have_unique_basenames():
    # pytest's default import mode puts each test folder on sys.path: equal names collide
    names = [p.name for p in (ROOT / "tests").rglob("test_*.py")]
    assert sorted({n for n in names if names.count(n) > 1}) == []


def test_layers__no_import_runs_upward():
    # platform/ knows nothing of rendering; ontology/, rules/, scenes/, render/ nothing of agents
    import ast

    forbidden = {
        "platform": ("magarro.agents", "magarro.render", "magarro.rules", "magarro.scenes"),
        "ontology": ("magarro.agents", "magarro.platform"),
        "rules": ("magarro.agents", "magarro.platform"),
        "scenes": ("magarro.agents", "magarro.platform"),  # may pick a variant (render.variant)
        "render": ("magarro.agents", "magarro.platform"),
    }
    for folder, banned in forbidden.items():
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                    [node.module or ""] if isinstance(node, ast.ImportFrom) else []
                for name in names:
                    assert not name.startswith(banned), f"{path} imports {name}"

