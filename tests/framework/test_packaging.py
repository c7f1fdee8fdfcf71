"""The folder mapping of DESIGN.md: algorithms/ and scenarios/ import as mcabench.* from a wheel."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _clean_source(dest: Path) -> Path:
    """The files a wheel is built from, without a checkout's build/ and *.egg-info/ (whose
    stale file lists would hide a package missing from pyproject.toml)."""
    skip = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    for name in ("mcabench", "algorithms", "scenarios"):
        shutil.copytree(ROOT / name, dest / name, ignore=skip)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, dest / name)
    return dest


def test_wheel_installs_the_mapped_packages(tmp_path: Path) -> None:
    wheels = tmp_path / "wheels"
    source = _clean_source(tmp_path / "source")
    subprocess.run(
        [
            sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
            "--no-build-isolation", "--wheel-dir", str(wheels), str(source),
        ],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    (wheel,) = wheels.glob("mcabench-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "mcabench/algorithms/washout/classical.py" in names
    assert "mcabench/scenarios/iso3888.py" in names
    assert "mcabench/py.typed" in names
    # the shipped PPO policy and the validation scores its record points to
    policy = "mcabench/algorithms/ppo/policy/ppo-lateral-jtilt-seed3"
    assert f"{policy}.npz" in names and f"{policy}-validation.csv" in names
    assert not any(n.startswith(("algorithms/", "scenarios/")) for n in names)
    # Every source package is in the wheel (pyproject.toml lists them one by one).
    for folder, prefix in (("mcabench", "mcabench"), ("algorithms", "mcabench/algorithms"),
                           ("scenarios", "mcabench/scenarios")):  # fmt: skip
        for init in (ROOT / folder).rglob("__init__.py"):
            inside = init.relative_to(ROOT / folder).as_posix()
            assert f"{prefix}/{inside}" in names, f"the wheel lacks {prefix}/{inside}"
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    # Import from the unpacked wheel only, from a folder without the source tree.
    code = (
        "import mcabench, mcabench.algorithms.washout, mcabench.scenarios.iso3888, sys;"
        "import mcabench.board, mcabench.sandbox, mcabench.algorithms.mpc;"
        "from mcabench.registry import make_algorithm, scenario_generator;"
        "assert mcabench.__file__.startswith(sys.argv[1]), mcabench.__file__;"
        "make_algorithm('classical-washout');"
        "print(scenario_generator('iso3888-1-dlc').generate(seed=0, dt=0.012).n_steps)"
    )
    out = subprocess.run(
        [sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(site)!r}); {code}",
         str(site)],
        capture_output=True, text=True, cwd=tmp_path, check=False, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert int(out.stdout) > 1000


def test_editable_install_maps_the_same_packages() -> None:
    import mcabench.algorithms
    import mcabench.scenarios

    assert Path(mcabench.algorithms.__file__).parent == ROOT / "algorithms"
    assert Path(mcabench.scenarios.__file__).parent == ROOT / "scenarios"
