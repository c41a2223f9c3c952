"""The compiler as a wheel, not the checkout: built offline from a copy of
the sources, installed into a directory of its own, it checks a model that
uses the standard library from a directory outside the checkout (the
grammar and dsl/std travel inside the package)."""
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import nmc

REPO = Path(__file__).resolve().parents[2]


def test_an_installed_wheel_carries_the_language(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(REPO / "compiler", src / "compiler",
                    ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    shutil.copytree(REPO / "dsl", src / "dsl")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(tmp_path / "dist"),
                    str(src / "compiler")], check=True, capture_output=True, cwd=tmp_path)
    (wheel,) = (tmp_path / "dist").glob(f"nmc-{nmc.__version__}-*.whl")  # pyproject reads nmc's
    names = zipfile.ZipFile(wheel).namelist()
    assert "nmc/dsl/nm.lark" in names and "nmc/dsl/std/he2001.nm" in names
    subprocess.run([*pip, "install", "--no-deps", "--no-index", "--target", str(tmp_path / "site"),
                    str(wheel)], check=True, capture_output=True)
    shutil.rmtree(src)  # nothing of the sources left to fall back on
    work = tmp_path / "elsewhere"
    work.mkdir()
    (work / "m.nm").write_text("model m\nuse std.he2001\nsp = spindle()\nsp.length <- 1 mm\nsp.velocity <- 0 m/s\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    run = lambda *a: subprocess.run([sys.executable, *a], capture_output=True, text=True, cwd=work,  # noqa: E731
                                    env=env)
    where = run("-c", "import nmc, nmc.parse, nmc.elaborate; print(nmc.__file__, nmc.parse.GRAMMAR, "
                      "nmc.elaborate.STD_DIR)")
    assert where.returncode == 0, where.stderr
    assert all(p.startswith(str(tmp_path / "site")) for p in where.stdout.split()), where.stdout
    checked = run("-m", "nmc", "check", "m.nm")
    assert checked.returncode == 0, checked.stderr
    assert checked.stdout.startswith("m.nm: ok: model m")
    assert run("-m", "nmc", "--version").stdout == f"nmc {nmc.__version__}\n"
