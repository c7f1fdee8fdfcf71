"""The folder mapping of DESIGN.md: algorithms/ and scenarios/ import as mcabench.* from a wheel."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MAX_SHIPPED_POLICIES = 8
"""The most ``.npz`` policies the installed package may carry (the research ones stay in
research/ppo/policy/)."""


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
    policy = "mcabench/algorithms/ppo/policy/ppo-lateral-speeds-seed31"
    assert f"{policy}.npz" in names and f"{policy}-validation.csv" in names
    # only what the board's rows load: no seed-score table, no policy kept for research
    assert not [n for n in names if Path(n).name.startswith("seed-scores")]
    assert len([n for n in names if n.endswith(".npz")]) <= MAX_SHIPPED_POLICIES
    assert not any(n.startswith("research/") for n in names)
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
        # every PPO row loads its policy from the wheel; --select's scoring imports from it
        "[make_algorithm(i) for i in ('ppo', 'ppo-paper', 'ppo-preview', 'ppo-sensed')];"
        "import mcabench.algorithms.ppo.board_scores, mcabench.algorithms.ppo.research;"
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


def _package_data(package: str) -> list[Path]:
    """The files pyproject.toml's package-data globs of ``package`` match in the source tree."""
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    setuptools = pyproject["tool"]["setuptools"]
    folder = ROOT / setuptools["package-dir"][package]
    return sorted({f for g in setuptools["package-data"][package] for f in folder.glob(g)})


def test_the_package_data_is_what_the_board_loads() -> None:
    """The algorithms' package data holds no seed-score table and no policy beyond those the
    registered rows load (``policy.SHIPPED_POLICIES``), at most eight."""
    from mcabench.algorithms.ppo.policy import SHIPPED_POLICIES
    from mcabench.registry import algorithm_entries, make_algorithm

    files = _package_data("mcabench.algorithms")
    assert not [f for f in files if f.name.startswith("seed-scores")]
    policies = {f for f in files if f.suffix == ".npz"}
    assert policies == set(SHIPPED_POLICIES)
    assert len(policies) <= MAX_SHIPPED_POLICIES
    loaded = set()
    for entry in algorithm_entries().values():
        if not (entry.builtin and entry.id.startswith("ppo")):
            continue
        config = make_algorithm(entry.id).config
        loaded.add(config.policy_path("lateral"))
        if config.longitudinal_policy:
            loaded.add(config.policy_path("longitudinal"))
    assert loaded == set(SHIPPED_POLICIES)
