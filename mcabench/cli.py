"""The ``mcabench`` command: parses options, calls the library, prints what it returns.

Exit status: 0 success; 1 a board with failed rows, or a failed check; 2 a usage error
(unknown id, bad scenario file, bad option), with one line on stderr and no traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from mcabench.constants import DEFAULT_DT
from mcabench.offline import OFFLINE_STEPS
from mcabench.runner import RunResult
from mcabench.types import PreviewMode, Scenario
from mcabench.version import __version__

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

EXAMPLES = {
    "run": """examples:
  mcabench run                                       the default board into out/
  mcabench run --algorithms classical-washout,no-motion --scenarios iso3888-1-dlc
  mcabench run --scenarios iso3888-1-dlc --scenario-file my-drive.csv
  mcabench run --seeds 10 --jobs 2 --out board       lane changes over 10 seeds
  mcabench run --force --out results --jobs 1        rerun every row, one at a time""",
    "list": """examples:
  mcabench list
  mcabench list | grep plugin""",
    "check": """examples:
  mcabench check classical-washout
  mcabench check my-plugin-id""",
    "plot": """examples:
  mcabench plot                 redraw the figures of out/
  mcabench plot board""",
    "report": """examples:
  mcabench report               rebuild out/report.html
  mcabench report results""",
    "reproduce": """examples:
  mcabench reproduce scheidel2024
  mcabench reproduce scheidel2024 --out repro""",
    "gate": """examples:
  mcabench gate                           this checkout against HEAD~1
  mcabench gate --base main --rounds 5 --algorithms mpc""",
    "tune": """examples:
  mcabench tune optimised-washout --help""",
    "train": """examples:
  mcabench train ppo --help""",
}
"""The examples shown at the end of each subcommand's ``--help``."""


class UsageError(Exception):
    """A mistake on the command line: reported in one line, exit status 2."""


def _csv(value: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list")
    return items


def _previews(value: str) -> list[PreviewMode]:
    modes = _csv(value)
    for m in modes:
        if m not in ("oracle", "hold"):
            raise argparse.ArgumentTypeError(f"preview must be oracle or hold, got {m!r}")
    return modes  # type: ignore[return-value]


def _positive_int(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value!r}")
    return n


def _positive_float(value: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {value!r}") from None
    if not x > 0 or x == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {value!r}")
    return x


def _subparser(sub: argparse._SubParsersAction, name: str, help: str) -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = sub.add_parser(
        name,
        help=help,
        description=help[0].upper() + help[1:] + ".",
        epilog=EXAMPLES.get(name),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    return parser


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    from mcabench.vestibular import DEFAULT_PRESET, PRESETS

    parser = argparse.ArgumentParser(
        prog="mcabench", description="Benchmark motion cueing algorithms on equal terms."
    )
    parser.add_argument("--version", action="version", version=f"mcabench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = _subparser(sub, "run", "run a leaderboard and write results")
    p.add_argument("--algorithms", type=_csv, help="comma-separated ids (default: all built-ins)")
    p.add_argument(
        "--scenarios",
        type=_csv,
        help="comma-separated ids (default: all built-ins, unless --scenario-file is given)",
    )
    p.add_argument(
        "--scenario-file",
        action="append",
        metavar="F.csv",
        help="a CSV with columns t,f_y,omega_x in SI units (repeatable; combines with "
        "--scenarios)",
    )
    p.add_argument(
        "--seeds",
        type=_positive_int,
        default=5,
        help="seeds per seeded scenario, 0..N-1 (default 5); deterministic ones run once",
    )
    p.add_argument(
        "--preview",
        type=_previews,
        default=["oracle", "hold"],
        help="oracle, hold or oracle,hold: the future reference given to algorithms that ask "
        "for it (default: oracle,hold, one row each)",
    )
    p.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    p.add_argument(
        "--jobs",
        type=_positive_int,
        default=os.cpu_count() or 1,
        help=f"parallel worker processes (default: the cores of this machine, "
        f"{os.cpu_count() or 1})",
    )
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="run rows in local worker processes (default) or as Ray tasks (extra `ray`)",
    )
    p.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="join this Ray cluster instead of starting a local instance (--executor ray)",
    )
    p.add_argument(
        "--dt",
        type=_positive_float,
        default=DEFAULT_DT,
        metavar="SECONDS",
        help=f"step length, s (default {DEFAULT_DT})",
    )
    p.add_argument(
        "--vestibular",
        choices=sorted(PRESETS),
        default=DEFAULT_PRESET,
        help=f"vestibular model preset (default {DEFAULT_PRESET})",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    p.add_argument(
        "--run-timeout",
        type=_positive_float,
        default=300.0,
        metavar="SECONDS",
        help="wall time one row may take before it is stopped and marked failed (default 300)",
    )
    p.add_argument(
        "--run-memory",
        type=_positive_float,
        default=4096.0,
        metavar="MIB",
        help="resident memory one row may use before it is stopped (default 4096)",
    )
    p.add_argument(
        "--force", action="store_true", help="rerun rows that the --out folder already holds"
    )
    p.add_argument(
        "--replace",
        action="store_true",
        help="drop the rows of an earlier board in --out instead of merging with them",
    )

    _subparser(sub, "list", "list registered algorithms and scenarios")

    p = _subparser(sub, "check", "run the conformance checks on an algorithm")
    p.add_argument("id", help="algorithm id")

    p = _subparser(sub, "plot", "redraw the figures of a board folder")
    p.add_argument(
        "dir", type=Path, nargs="?", default=Path("out"), help="board folder (default: out)"
    )

    p = _subparser(sub, "report", "rebuild report.html of a board folder")
    p.add_argument(
        "dir", type=Path, nargs="?", default=Path("out"), help="board folder (default: out)"
    )

    p = _subparser(sub, "reproduce", "rerun a published comparison and check its claims")
    p.add_argument("name", help="the reproduction, e.g. scheidel2024")
    p.add_argument(
        "--out", type=Path, help="folder for reproduction.md and .json (default: repro-NAME)"
    )

    p = _subparser(
        sub, "gate", "fail when step() got slower than in a base revision (CI timing gate)"
    )
    p.add_argument("--base", default="HEAD~1", help="base git revision (default HEAD~1)")
    p.add_argument("--base-dir", type=Path, help="a source tree to use as the base instead")
    p.add_argument("--head-dir", type=Path, help="the tree to judge (default: this checkout)")
    p.add_argument(
        "--rounds", type=_positive_int, default=3, help="interleaved rounds (default 3)"
    )
    p.add_argument(
        "--threshold",
        type=_positive_float,
        default=0.25,
        help="allowed growth of the median step time, relative to the base "
        "(default 0.25: 25%% slower fails)",
    )
    p.add_argument("--algorithms", type=_csv, help="only these algorithm ids")
    p.add_argument("--out", type=Path, help="benchmark JSON folder (default .benchmarks/gate)")

    for name, what in OFFLINE_STEPS.items():
        p = _subparser(sub, name, f"{what} (for algorithms that have this step)")
        p.add_argument("id", help="algorithm id")
        p.add_argument("args", nargs=argparse.REMAINDER, help=f"options of the {name} step")
    return parser


def _require_known(kind: str, ids: Sequence[str], known: Sequence[str]) -> None:
    from mcabench.registry import suggest

    unknown = [i for i in ids if i not in known]
    if unknown:
        named = ", ".join(f"{i!r}{suggest(i, known)}" for i in unknown)
        raise UsageError(f"unknown {kind} {named}; `mcabench list` shows them all")


def _scenarios(args: argparse.Namespace) -> list[str | Scenario]:
    from mcabench import registry
    from mcabench.scenario_file import ScenarioFileError, load_scenario_files

    ids = args.scenarios
    if ids is None and not args.scenario_file:
        ids = registry.default_ids("scenario")
    _require_known("scenario", ids or [], list(registry.scenario_entries()))
    scenarios: list[str | Scenario] = list(ids or [])
    if args.scenario_file:
        try:
            files = load_scenario_files(args.scenario_file, dt=args.dt)
        except ScenarioFileError as exc:
            raise UsageError(str(exc)) from None
        for path, sc in zip(args.scenario_file, files, strict=True):
            if sc.provenance.get("note"):
                print(f"{path}: {sc.provenance['note']}", file=sys.stderr)
        scenarios += files
    return scenarios


def _print_row(done: int, total: int, row: RunResult, reused: bool) -> None:
    j = f", J {row.metrics['tuning_cost']:.4f}" if row.metrics else ""
    print(
        f"[{done}/{total}] {row.algorithm} on {row.scenario} seed {row.seed} "
        f"preview {row.preview}: {row.status}{j}{' (reused)' if reused else ''}",
        file=sys.stderr,
    )


def cmd_run(args: argparse.Namespace) -> int:
    """``mcabench run``: parse, call :func:`mcabench.run_board`, print what it returns."""
    from mcabench import registry
    from mcabench.board import BoardError, interrupted_exit_status, run_board
    from mcabench.executors import Limits
    from mcabench.runner import RunConfig

    algorithms = args.algorithms or registry.default_ids("algorithm")
    _require_known("algorithm", algorithms, list(registry.algorithm_entries()))
    scenarios = _scenarios(args)
    if args.ray_address and args.executor != "ray":
        raise UsageError("--ray-address needs --executor ray")
    if args.executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise UsageError(
                "--executor ray needs Ray: pip install -c constraints.txt -e '.[ray]'"
            ) from None
    try:
        board = run_board(
            algorithms, scenarios, seeds=args.seeds, previews=args.preview,
            config=RunConfig(dt=args.dt, vestibular=args.vestibular), out=args.out,
            resume=not args.force, merge=not args.replace,
            executor="ray" if args.executor == "ray" else "process", jobs=args.jobs,
            limits=Limits(timeout_s=args.run_timeout, memory_mb=args.run_memory),
            ray_address=args.ray_address, plots=not args.no_plots,
            report=not args.no_report, on_row=_print_row,
        )  # fmt: skip
    except BoardError as exc:
        raise UsageError(str(exc)) from None
    if board.interrupted:
        print(
            f"mcabench: interrupted by {board.interrupted}: {len(board.rows)} rows saved in "
            f"{args.out / 'results.json'}; run the same command again to resume",
            file=sys.stderr,
        )
        return interrupted_exit_status(board)
    print(board.table())
    if board.steal_warning:
        print(
            f"\nnote: the hypervisor took {100 * (board.steal_share or 0):.0f}% of this "
            "machine's CPU time during the board (steal): wall latency and deadline misses "
            "include its stalls; compare step_cpu_us, or run again on a quieter host",
            file=sys.stderr,
        )
    print(f"\nwrote in {board.elapsed_s:.1f} s:")
    for path in board.files:
        print(f"  {path}")
    notes = []
    if board.reused:
        notes.append(f"{board.reused} finished rows reused (--force reruns them)")
    if board.kept:
        notes.append(f"{board.kept} rows of the earlier board kept (--replace drops them)")
    if notes:
        print("; ".join(notes))
    if board.failed:
        logs = sorted({str(args.out / r.log) for r in board.failed if r.log})
        print(
            f"{len(board.failed)} of {len(board.rows)} runs failed"
            + (f"; logs: {', '.join(logs)}" if logs else ""),
            file=sys.stderr,
        )
        return EXIT_FAILED
    return EXIT_OK


def cmd_list(args: argparse.Namespace) -> int:
    """``mcabench list``."""
    from mcabench import registry

    for title, entries in (
        ("algorithms", registry.algorithm_entries()),
        ("scenarios", registry.scenario_entries()),
    ):
        print(f"{title}:")
        width = max((len(e) for e in entries), default=0)
        for entry in entries.values():
            status, text = registry.entry_status(entry)
            mark = "" if status == "ok" else "BROKEN: "
            print(f"  {entry.id:<{width}}  [{entry.origin}]  {mark}{text}")
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    """``mcabench check ID``."""
    from mcabench import registry
    from mcabench.checks import check_algorithm

    _require_known("algorithm", [args.id], list(registry.algorithm_entries()))
    try:
        cls = registry.algorithm_class(args.id)
    except registry.RegistryError as exc:
        raise UsageError(str(exc)) from None
    results = check_algorithm(cls)
    for r in results:
        print(f"  {'PASS' if r.passed else 'FAIL'}  {r.name}: {r.message}")
    failed = sum(not r.passed for r in results)
    print(f"{args.id}: {len(results) - failed} passed, {failed} failed")
    return EXIT_OK if failed == 0 else EXIT_FAILED


def cmd_plot(args: argparse.Namespace) -> int:
    """``mcabench plot DIR``."""
    from mcabench.plotting import plot_board

    if not (args.dir / "results.json").is_file():
        raise UsageError(f"{args.dir}: no results.json here; run `mcabench run --out {args.dir}`")
    for path in plot_board(args.dir):
        print(path)
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    """``mcabench report [DIR]``."""
    from mcabench.html_report import write_report

    if not (args.dir / "results.json").is_file():
        raise UsageError(f"{args.dir}: no results.json here; run `mcabench run --out {args.dir}`")
    print(write_report(args.dir))
    return EXIT_OK


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``mcabench reproduce NAME``."""
    from mcabench.reproduce import REPRODUCTIONS, run_reproduction

    if args.name not in REPRODUCTIONS:
        _require_known("reproduction", [args.name], list(REPRODUCTIONS))
    out = args.out or Path(f"repro-{args.name}")
    print(run_reproduction(args.name, out))
    return EXIT_OK


def cmd_gate(args: argparse.Namespace) -> int:
    """``mcabench gate``: the timing-regression gate."""
    import tempfile

    from mcabench.gate import compare, export_revision, format_verdicts, repo_root

    head = args.head_dir or repo_root()
    with tempfile.TemporaryDirectory(prefix="mcabench-base-") as tmp:
        base: Path | None = args.base_dir
        if base is None:
            base = Path(tmp) / "base"
            if not export_revision(head, args.base, base):
                print(f"no base revision {args.base}: only the 12 ms cycle is checked")
                base = None
        verdicts = compare(
            base, head, rounds=args.rounds, threshold=args.threshold,
            algorithms=args.algorithms, out=args.out,
        )  # fmt: skip
    if not verdicts:
        print("mcabench: the benchmark suite produced no results", file=sys.stderr)
        return EXIT_FAILED
    print(format_verdicts(verdicts))
    failed = [v.algorithm for v in verdicts if not v.passed]
    print(f"gate: {len(verdicts) - len(failed)} passed, {len(failed)} failed")
    return EXIT_FAILED if failed else EXIT_OK


def cmd_offline(args: argparse.Namespace) -> int:
    """``mcabench tune ID ...`` / ``mcabench train ID ...``: the algorithm's own offline step,
    as its class declares it in ``offline_commands`` (:mod:`mcabench.offline`)."""
    from mcabench import registry
    from mcabench.offline import find_command

    _require_known("algorithm", [args.id], list(registry.algorithm_entries()))
    try:
        cls = registry.algorithm_class(args.id)
    except registry.RegistryError as exc:
        raise UsageError(str(exc)) from None
    command = find_command(cls.offline_commands, args.command)
    if command is None:
        offers = ", ".join(c.step for c in cls.offline_commands) or "no offline step"
        raise UsageError(f"algorithm {args.id!r} has no {args.command} step (it offers {offers})")
    return command(list(args.args))


COMMANDS = {
    "run": cmd_run,
    "list": cmd_list,
    "check": cmd_check,
    "plot": cmd_plot,
    "report": cmd_report,
    "reproduce": cmd_reproduce,
    "gate": cmd_gate,
    "tune": cmd_offline,
    "train": cmd_offline,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mcabench`` command; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except UsageError as exc:
        print(f"mcabench: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("mcabench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`mcabench list | head -1`): not an error of ours. Point
        # stdout at /dev/null so that the interpreter's final flush does not raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
