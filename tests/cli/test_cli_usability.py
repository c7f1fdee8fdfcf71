"""What a newcomer meets on the command line: help, messages, pipes, defaults."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mcabench.arguments import build_parser
from mcabench.cli import main

MCABENCH = [sys.executable, "-m", "mcabench"]


def test_list_into_a_closed_pipe_ends_quietly() -> None:
    shell = f"{' '.join(MCABENCH)} list | head -1"
    out = subprocess.run(shell, shell=True, capture_output=True, text=True, check=False)
    assert out.stdout == "algorithms:\n"
    assert "Traceback" not in out.stderr and "BrokenPipe" not in out.stderr, out.stderr


def test_list_prints_plain_text(capsys: Any) -> None:
    assert main(["list"]) == 0
    text = capsys.readouterr().out
    assert "ppo-guarded" in text
    for markup in (":class:", "``", ":mod:", "`"):
        assert markup not in text, markup


@pytest.mark.parametrize(
    ("argv", "suggestion"),
    [
        (["run", "--algorithms", "clasical-washout"], "did you mean 'classical-washout'"),
        (["run", "--scenarios", "iso3888-dlc"], "did you mean 'iso3888-1-dlc'"),
        (["check", "no-moton"], "did you mean 'no-motion'"),
    ],
)
def test_unknown_ids_suggest_the_closest(argv: list[str], suggestion: str, capsys: Any) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and suggestion in err, err


def _help(command: str) -> str:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    text: str = sub.choices[command].format_help()  # type: ignore[attr-defined]
    return " ".join(text.split())


@pytest.mark.parametrize("command", ["run", "list", "check", "plot", "report", "gate"])
def test_every_subcommand_shows_examples(command: str) -> None:
    assert f"examples: mcabench {command}" in _help(command)


def test_help_states_defaults_and_units() -> None:
    run_help, gate_help = _help("run"), _help("gate")
    assert "step length, s (default 0.012;" in run_help
    assert "runs of each tree per algorithm, alternating (default 6;" in gate_help
    assert "relative to the base (default 0.25: 25% slower fails;" in gate_help


def _drive(path: Path, amplitude: float) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    t = np.arange(400) * 0.012
    lines = [f"{ti:.3f},{amplitude * np.sin(2 * ti):.6f},0.0" for ti in t]
    path.write_text("t,f_y,omega_x\n" + "\n".join(lines) + "\n")
    return path


def test_ids_and_files_on_one_board_and_the_files_it_wrote(tmp_path: Path, capsys: Any) -> None:
    a = _drive(tmp_path / "a" / "drive.csv", 1.0)
    b = _drive(tmp_path / "b" / "drive.csv", 2.0)
    out = tmp_path / "board"
    argv = ["run", "--algorithms", "no-motion", "--scenarios", "iso3888-1-dlc",
            "--scenario-file", str(a), "--scenario-file", str(b), "--out", str(out),
            "--jobs", "2"]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads((out / "results.json").read_text())
    assert sorted(r["scenario"] for r in doc["runs"]) == ["a-drive", "b-drive", "iso3888-1-dlc"]
    assert all(r["status"] == "ok" for r in doc["runs"])
    printed = capsys.readouterr().out
    for png in (out / "plots").glob("*.png"):
        assert str(png) in printed  # the final lines name every file written
    assert str(out / "results.json") in printed and str(out / "leaderboard.md") in printed


def test_plot_defaults_to_the_default_board_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["plot"]) == 2
    assert "out: no results.json here" in capsys.readouterr().err
    assert main(["run", "--algorithms", "no-motion", "--scenarios", "iso3888-1-dlc",
                 "--no-plots", "--no-report"]) == 0  # fmt: skip
    assert not (tmp_path / "out" / "plots").exists()
    capsys.readouterr()
    assert main(["plot"]) == 0
    assert (tmp_path / "out" / "plots" / "iso3888-1-dlc-sensed.png").is_file()


def test_a_board_of_other_settings_in_out_is_a_usage_error(tmp_path: Path, capsys: Any) -> None:
    base = ["run", "--algorithms", "no-motion", "--scenarios", "iso3888-1-dlc", "--out",
            str(tmp_path), "--no-plots", "--no-report"]  # fmt: skip
    assert main(base) == 0
    assert main([*base, "--dt", "0.024"]) == 2
    assert "holds a board with other settings (dt)" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--seeds", "1000000000"],
        ["run", "--seeds", "0"],
        ["run", "--dt", "1e-6"],
        ["run", "--dt", "1e-9"],
        ["run", "--dt", "1e308"],
        ["run", "--dt", "nan"],
        ["run", "--jobs", "100000"],
        ["run", "--run-timeout", "inf"],
        ["run", "--run-memory", "1"],
        ["gate", "--pairs", "0"],
        ["gate", "--threshold", "-1"],
        ["run", "--no-such-option"],
    ],
)
def test_out_of_bounds_values_are_one_line_and_exit_2(argv: list[str], capsys: Any) -> None:
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    out, err = capsys.readouterr()
    assert len(err.strip().splitlines()) == 1, err
    assert out == ""


def test_run_help_states_the_bounds() -> None:
    text = _help("run")
    for bound in ("at most 1000", "0.001 to 0.1", "1 to 256", "1 to 86400", "64 to 1048576"):
        assert bound in text, bound


@pytest.fixture(scope="module")
def listing() -> str:
    out = subprocess.run([*MCABENCH, "list"], capture_output=True, text=True, check=True)
    return out.stdout


def _entry(listing: str, name: str) -> tuple[str, str]:
    """The line of ``name`` in ``mcabench list`` and its description (the wrapped lines)."""
    lines = listing.splitlines()
    i = next(i for i, line in enumerate(lines) if line.startswith(f"  {name} "))
    text = []
    for line in lines[i + 1 :]:
        if not line.startswith("      "):
            break
        text.append(line.strip())
    return lines[i], " ".join(text)


def test_list_marks_the_default_board_the_pairs_and_the_offline_steps(listing: str) -> None:
    from mcabench import registry

    for entry in [*registry.algorithm_entries().values(), *registry.scenario_entries().values()]:
        head, _ = _entry(listing, entry.id)
        board = head.split()[1]
        assert board == ("default" if entry.default else "named"), head
    assert "lateral, longitudinal" in _entry(listing, "classical-washout")[0]
    ppo_paper = _entry(listing, "ppo-paper")[0]
    assert "lateral" in ppo_paper and "longitudinal" not in ppo_paper
    assert "offers: mcabench tune" in _entry(listing, "optimised-washout")[0]
    assert "offers: mcabench train" in _entry(listing, "ppo")[0]
    assert "offers" not in _entry(listing, "mpc")[0]


def test_list_descriptions_are_whole_sentences_without_class_names(listing: str) -> None:
    from mcabench import registry
    from mcabench.cli import LIST_WIDTH

    for name in [*registry.algorithm_entries(), *registry.scenario_entries()]:
        _, text = _entry(listing, name)
        assert text.endswith("."), (name, text)
    assert _entry(listing, "ppo-paper")[1] == (
        "As ppo, with the policy of the paper's MDP as printed: the reproduction, kept beside "
        "what mcabench improves; no guard, as the paper's agent."
    )
    for cls in map(registry.algorithm_class, registry.algorithm_entries()):
        if not cls.__name__.isupper():  # "MPC" is also the family's name
            assert cls.__name__ not in listing, cls.__name__
    for line in listing.splitlines():
        if line.startswith("      "):
            assert len(line) <= LIST_WIDTH, line


def test_list_names_the_reproductions(listing: str) -> None:
    from mcabench.reproduce import known_reproductions

    assert "reproductions (mcabench reproduce NAME):" in listing
    for name in known_reproductions():
        head, _ = _entry(listing, name)
        assert " against " in head and "claims" in head, head


def test_help_says_what_the_default_board_is_and_what_exists(capsys: Any) -> None:
    from mcabench.registry import default_ids
    from mcabench.reproduce import known_reproductions

    run_help = _help("run")
    assert f"default: the default board's {len(default_ids('algorithm'))} algorithms" in run_help
    assert f"default: the default board's {len(default_ids('scenario'))} scenarios" in run_help
    assert "all built-ins" not in run_help
    assert "ID[name=value,...]" in run_help and "--variants F.toml" in run_help
    reproduce_help = _help("reproduce")
    for name in known_reproductions():
        assert name in reproduce_help


@pytest.mark.parametrize(
    ("step", "offers", "not_offered"),
    [
        ("tune", ["optimised-washout", "optimised-washout-train"], ["ppo", "classical-washout"]),
        ("train", ["ppo", "ppo-paper"], ["optimised-washout", "mpc"]),
    ],
)
def test_offline_help_lists_the_algorithms_that_declare_the_step(
    step: str, offers: list[str], not_offered: list[str], capsys: Any
) -> None:
    with pytest.raises(SystemExit) as stop:
        main([step, "--help"])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    listed = text.split(f"algorithms with a {step} step:\n", 1)[1].split("\n\n", 1)[0]
    names = [line.split()[0] for line in listed.splitlines()]
    assert all(a in names for a in offers) and not any(a in names for a in not_offered), names


def test_reproduce_prints_how_many_claims_hold(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any
) -> None:
    import mcabench.reproduce as reproduce

    def fake(name: str, out: Path) -> Path:
        out.mkdir(parents=True)
        claims = [{"holds": h} for h in (True, True, True, False, False, None)]
        (out / "reproduction.json").write_text(json.dumps({"name": name, "claims": claims}))
        (out / "reproduction.md").write_text("# report\n")
        return out / "reproduction.md"

    monkeypatch.setattr(reproduce, "run_reproduction", fake)
    assert main(["reproduce", "scheidel2024", "--out", str(tmp_path / "r")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "scheidel2024: 3 of 6 claims hold here (1 could not be checked)"
    assert str(tmp_path / "r" / "reproduction.md") in lines[1]
