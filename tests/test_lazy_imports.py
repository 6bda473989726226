"""The commands that only read the store start without PyTorch, and import scipy, matplotlib and
OpenCV only where they draw or decode; the method registry names methods without their code.

Each command runs in a fresh interpreter (``helpers.cli.modules_after``) on a small synthetic store
(``benchmark.perf.fixtures.synthetic_store``), and the modules it imported are checked.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from helpers.cli import modules_after

from scrbench.benchmark.perf.fixtures import synthetic_store
from scrbench.methods.catalog import BUILTIN_METHODS

#: Loaded by none of the store-reading commands.
NEVER = {"torch"}
#: Loaded only by commands that draw (matplotlib) or decode images (cv2) or quaternions (scipy).
HEAVY = {"torch", "scipy", "matplotlib", "cv2"}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("lazy")
    # two seeds of (method, scene): compare's seed part of the bootstrap runs too
    return synthetic_store(root / "store.sqlite", 16, 30, n_scenes=2, scene_root=root / "scenes").path


def _check(args, cwd, allowed=frozenset()):
    status, modules, err = modules_after(args, cwd)
    assert status in (0, 1), err  # compare exits 1 on regressions
    assert not (modules & (HEAVY - set(allowed))), (args, sorted(modules & HEAVY))
    assert not any(m.startswith(("scrbench.methods.ace", "scrbench.methods.egfs")) for m in modules), args
    return modules


@pytest.mark.parametrize("command", [
    ["--version"],
    ["runs"],
    ["runs", "--json", "--method", "ace"],
    ["tables"],
    ["claims"],
    ["history", "--method", "ace"],
    ["export", "out.csv"],
    ["export", "out.parquet", "--method", "egfs"],
])
def test_store_reading_commands_import_nothing_heavy(command, store, tmp_path):
    args = command if command == ["--version"] else [*command, "--store", str(store)]
    if command[0] == "tables":
        args += ["--out", str(tmp_path)]
    _check(args, tmp_path)


def test_compare_imports_nothing_heavy(store, tmp_path):
    """Two stores, several seeds per (method, scene): the bootstrap's t quantile needs no scipy."""
    _check(["compare", str(store), str(store), "--resamples", "1000"], tmp_path)


def test_drawing_commands_load_matplotlib_not_torch(store, tmp_path):
    """``history --out`` and ``report --html`` draw (matplotlib) and make thumbnails (cv2): still no
    PyTorch, nor any method's code."""
    modules = _check(["history", "--method", "ace", "--out", str(tmp_path / "h.svg"), "--store", str(store)],
                     tmp_path, allowed={"matplotlib"})
    assert "matplotlib" in modules  # it did draw
    modules = _check(["report", "--html", str(tmp_path / "site"), "--store", str(store)], tmp_path,
                     allowed={"matplotlib", "cv2"})
    assert (tmp_path / "site" / "index.html").is_file()


def test_score_decodes_without_torch(tmp_path):
    """``score`` reads quaternions (scipy's Rotation) but never loads PyTorch or a method."""
    from scrbench.datasets.ace_layout import write_ace_frame

    K = np.array([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]])
    image = np.full((24, 32, 3), 128, np.uint8)
    scene = tmp_path / "tiny"
    for i in range(3):
        write_ace_frame(scene, "train", f"map{i}", image, K, np.eye(4))
        write_ace_frame(scene, "test", f"q{i}", image, K, np.eye(4))
    poses = tmp_path / "poses.txt"
    poses.write_text("".join(f"q{i} 1 0 0 0 0 0 0.{i}\n" for i in range(3)))
    _check(["score", "--scene", str(scene), "--poses", str(poses), "--store", str(tmp_path / "s.sqlite")],
           tmp_path, allowed={"scipy"})


def test_registry_names_methods_without_their_code():
    """Names, origins and families come from the catalog; building ``ace`` imports ACE's module and
    not EGFS's (fresh interpreter: this one has imported everything already)."""
    probe = (
        "import sys\n"
        "from scrbench.methods.registry import METHODS, declared_methods, method_family, create_method\n"
        "names = declared_methods()\n"
        "assert METHODS.origin('egfs-dual') == 'builtin' and method_family('egfs-dual') == 'ensemble'\n"
        "assert 'torch' not in sys.modules and 'scrbench.methods.ace' not in sys.modules, sorted(sys.modules)\n"
        "create_method('ace', 'quick')\n"
        "assert 'scrbench.methods.ace' in sys.modules and 'scrbench.methods.egfs' not in sys.modules\n"
        "print(len(names))\n"
    )
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) == len(BUILTIN_METHODS)


#: The method families' code: what building or running a method loads, and listing one must not.
METHOD_CODE = ("scrbench.methods.ace.method", "scrbench.methods.egfs.method", "scrbench.methods.egfs.expanders",
               "scrbench.methods.common")


@pytest.mark.parametrize("command", [["methods"], ["methods", "--json"], ["suites"], ["suites", "--json"]])
def test_listings_import_no_method_code(command, tmp_path):
    """``scrbench methods`` and ``suites`` list names, origins, families and the suites' profiles from the
    catalog and the family packages' field declarations: no PyTorch, OpenCV or SciPy, and no module of a
    method's code (issue 37: they took 3.4 s idle, importing every method to name it)."""
    status, modules, err = modules_after(command, tmp_path)
    assert status == 0, err
    assert not modules & HEAVY, sorted(modules & HEAVY)
    loaded = sorted(m for m in modules if m.startswith(METHOD_CODE))
    assert not loaded, loaded
    # the family packages were imported (they register the names and declare the profile fields)
    assert {"scrbench.methods.ace", "scrbench.methods.egfs"} <= modules


def test_catalog_is_what_the_modules_register():
    """The catalog names exactly the built-in methods the family modules register, in their order,
    with the family each one's factory builds."""
    from scrbench.methods.registry import METHODS, create_method
    from scrbench.registry import BUILTIN

    METHODS.load()
    builtin = [name for name, origin in METHODS.origins().items() if origin == BUILTIN]
    assert sorted(builtin) == sorted(BUILTIN_METHODS)
    assert [n for n in METHODS.names() if n in BUILTIN_METHODS] == list(BUILTIN_METHODS)
    for name, entry in BUILTIN_METHODS.items():
        assert create_method(name, "quick").family == entry.family, name


def test_lazy_registry_entry_must_be_registered_by_its_module():
    """A catalog entry whose module does not register it is a one-line error, not a KeyError."""
    from scrbench.errors import ScrbenchError
    from scrbench.registry import Registry

    reg: Registry[int] = Registry("thing", lazy={"ghost": "scrbench.errors"})
    assert reg.declared() == {"ghost": "builtin"}
    with pytest.raises(ScrbenchError, match="did not register it"):
        reg.get("ghost")


def test_t_quantile_matches_scipy():
    from scipy import stats

    from scrbench.benchmark.scoring.bootstrap import t_quantile

    for df in (1, 2, 3, 4, 5, 9, 30, 100):
        for q in (0.5, 0.8, 0.95, 0.975, 0.995):
            assert t_quantile(q, df) == pytest.approx(stats.t.ppf(q, df), rel=1e-10, abs=1e-12)
    with pytest.raises(ValueError):
        t_quantile(0.975, 0)


@pytest.mark.parametrize("command", [["--version"], ["runs"], ["runs", "--method", "ace,egfs", "--status", "done"]])
def test_listing_loads_neither_pandas_nor_numpy(command, store, tmp_path):
    """The text listing reads the store with sqlite3 alone: pandas' import (0.5-0.9 CPU s) would be
    most of ``scrbench runs``'s start-up (docs/performance.md)."""
    args = command if command == ["--version"] else [*command, "--store", str(store)]
    modules = _check(args, tmp_path)
    assert not modules & {"pandas", "numpy"}, sorted(modules & {"pandas", "numpy"})
