"""The installed distribution has one top-level import name, ``scrbench``, and lives beside packages
called ``datasets``, ``methods`` and ``benchmark`` (Hugging Face's ``datasets`` among them) without
shadowing them or being shadowed.

The wheel is built from this checkout with the project's own build backend (no network); the
stand-in test installs it into a fresh virtual environment next to three stand-in packages of those
names and imports all four there. (The new environment reaches scrbench's dependencies through a
``.pth`` line naming this environment's site-packages, which come after its own.)
"""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import textwrap
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                            "--wheel-dir", str(out), str(REPO)], capture_output=True, text=True, timeout=600,
                           cwd=out)
    if build.returncode != 0 and "No module named" in build.stderr:
        pytest.skip(f"cannot build a wheel here: {build.stderr.strip().splitlines()[-1]}")
    assert build.returncode == 0, build.stderr[-3000:]
    (path,) = out.glob("scrbench-*.whl")
    return path


def test_the_wheel_has_one_top_level_name(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names}
    assert {t for t in top if not t.endswith(".dist-info")} == {"scrbench"}
    # the layers, their data and the published numbers all travel inside it
    for member in ("scrbench/benchmark/cli.py", "scrbench/methods/base.py", "scrbench/datasets/scene.py",
                   "scrbench/benchmark/suites/demo.toml", "scrbench/reference/cambridge.csv",
                   "scrbench/benchmark/presentation/report/assets/plots.js"):
        assert member in names, member
    for listed in [n for n in names if n.endswith(".dist-info/top_level.txt")]:
        assert zipfile.ZipFile(wheel).read(listed).decode().split() == ["scrbench"]


def test_the_wheel_holds_files_not_links(wheel):
    """The layers are links under src/scrbench (docs/README.md); the wheel must carry their files."""
    infos = zipfile.ZipFile(wheel).infolist()
    links = [i.filename for i in infos if (i.external_attr >> 16) & 0o170000 == 0o120000]
    assert not links, links
    sizes = {i.filename: i.file_size for i in infos}
    assert sizes["scrbench/benchmark/results/store.py"] == (REPO / "benchmark/results/store.py").stat().st_size


def test_the_editable_install_is_a_plain_path(tmp_path):
    """An editable install puts ``src/`` on the path (one .pth line), no import hook: a reader that
    does not run hooks (mypy, an editor) finds the same files Python imports."""
    build = subprocess.run([sys.executable, "-c", "import sys; from setuptools import build_meta as b; "
                            "print(b.build_editable(sys.argv[1]))", str(tmp_path)],
                           capture_output=True, text=True, timeout=600, cwd=REPO)
    assert build.returncode == 0, build.stderr[-3000:]
    wheel = tmp_path / build.stdout.strip().splitlines()[-1]
    names = zipfile.ZipFile(wheel).namelist()
    pth = [n for n in names if n.endswith(".pth")]
    assert len(pth) == 1 and not any("finder" in n for n in names), names
    lines = zipfile.ZipFile(wheel).read(pth[0]).decode().split()
    assert [Path(line).resolve() for line in lines] == [(REPO / "src").resolve()], lines


STAND_IN = 'WHO = "stand-in {name}"\n'


def test_scrbench_beside_stand_ins_named_like_its_folders(wheel, tmp_path):
    env_dir = tmp_path / "env"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    for name in ("datasets", "methods", "benchmark"):
        (site / name).mkdir()
        (site / name / "__init__.py").write_text(STAND_IN.format(name=name))
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", "--target",
                    str(site), str(wheel)], check=True, timeout=600)
    (site / "zz_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    check = textwrap.dedent("""
        import datasets, methods, benchmark
        assert (datasets.WHO, methods.WHO, benchmark.WHO) == (
            "stand-in datasets", "stand-in methods", "stand-in benchmark"), "a stand-in was shadowed"
        import scrbench
        from scrbench import Method, create_method
        from scrbench.benchmark.cli import main
        from scrbench.datasets.scene import Scene
        site = {site!r}
        for module in (scrbench, scrbench.datasets.scene, scrbench.methods.base, scrbench.benchmark.cli):
            assert module.__file__.startswith(site), module.__file__
        assert isinstance(create_method("ace", "quick"), Method)
        import datasets as again
        assert again.WHO == "stand-in datasets"
        print("ok", scrbench.__version__)
    """).format(site=str(site))
    out = subprocess.run([str(python), "-c", check], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.startswith("ok ")


def test_installed_package_runs_from_the_repository_root(wheel, tmp_path):
    """``python -m`` and ``python -c`` put the working directory first on sys.path; started in the
    repository root (as tox and CI start their subprocesses), the installed wheel must still be
    what ``scrbench`` names, with its three layers (no top-level folder of that name may shadow it)."""
    env_dir = tmp_path / "env"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", "--target",
                    str(site), str(wheel)], check=True, timeout=600)
    (site / "zz_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    assert not (REPO / "scrbench").exists(), "a top-level scrbench/ folder shadows the installed package"
    out = subprocess.run([str(python), "-m", "scrbench.benchmark.cli", "--version"], capture_output=True,
                         text=True, timeout=600, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    probe = "import scrbench.benchmark.perf.rss_child as m; print(m.__file__)"
    out = subprocess.run([str(python), "-c", probe], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().startswith(str(site)), out.stdout
