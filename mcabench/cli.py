"""The ``mcabench`` command: run a board, list what is registered, check an algorithm, plot.

Exit status: 0 success; 1 a board with failed rows, or a failed check; 2 a usage error
(unknown id, bad scenario file, bad option), with one line on stderr and no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from mcabench import __version__
from mcabench.runner import RunResult
from mcabench.types import PreviewMode, Scenario
from mcabench.constants import DEFAULT_DT

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

OFFLINE_STEPS = {
    "tune": "optimise an algorithm's parameters offline",
    "train": "train an algorithm's policy offline",
}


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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    from mcabench.vestibular import DEFAULT_PRESET, PRESETS

    parser = argparse.ArgumentParser(
        prog="mcabench", description="Benchmark motion cueing algorithms on equal terms."
    )
    parser.add_argument("--version", action="version", version=f"mcabench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a leaderboard and write results")
    p.add_argument("--algorithms", type=_csv, help="comma-separated ids (default: all built-ins)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenarios", type=_csv, help="comma-separated ids (default: all built-ins)")
    src.add_argument(
        "--scenario-file",
        action="append",
        metavar="F.csv",
        help="a CSV with columns t,f_y,omega_x in SI units (repeatable)",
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
        help="parallel worker processes (default: the cores of this machine)",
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
    p.add_argument("--dt", type=_positive_float, default=DEFAULT_DT, help="step length, s")
    p.add_argument(
        "--vestibular",
        choices=sorted(PRESETS),
        default=DEFAULT_PRESET,
        help=f"vestibular model preset (default {DEFAULT_PRESET})",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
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

    sub.add_parser("list", help="list registered algorithms and scenarios")

    p = sub.add_parser("check", help="run the conformance checks on an algorithm")
    p.add_argument("id", help="algorithm id")

    p = sub.add_parser("plot", help="redraw the figures of a board folder")
    p.add_argument("dir", type=Path, help="folder holding results.json")

    p = sub.add_parser(
        "gate", help="fail when step() got slower than in a base revision (CI timing gate)"
    )
    p.add_argument("--base", default="HEAD~1", help="base git revision (default HEAD~1)")
    p.add_argument("--base-dir", type=Path, help="a source tree to use as the base instead")
    p.add_argument("--head-dir", type=Path, help="the tree to judge (default: this checkout)")
    p.add_argument("--rounds", type=_positive_int, default=3, help="interleaved rounds")
    p.add_argument(
        "--threshold", type=_positive_float, default=0.25, help="allowed median growth (0.25)"
    )
    p.add_argument("--algorithms", type=_csv, help="only these algorithm ids")
    p.add_argument("--out", type=Path, help="benchmark JSON folder (default .benchmarks/gate)")

    for name, what in OFFLINE_STEPS.items():
        p = sub.add_parser(name, help=f"{what} (for algorithms that have this step)")
        p.add_argument("id", help="algorithm id")
        p.add_argument("args", nargs=argparse.REMAINDER, help=f"options of the {name} step")
    return parser


def _require_known(kind: str, ids: Sequence[str], known: Sequence[str]) -> None:
    unknown = [i for i in ids if i not in known]
    if unknown:
        raise UsageError(
            f"unknown {kind} {', '.join(map(repr, unknown))}; registered: {', '.join(known)} "
            "(see `mcabench list`)"
        )


STEAL_WARNING = 0.02
"""Hypervisor steal share above which ``mcabench run`` warns that latency is not clean."""


def cmd_run(args: argparse.Namespace) -> int:
    """``mcabench run``."""
    from mcabench import registry
    from mcabench.board import build_matrix, run_matrix
    from mcabench.results import cpu_times, format_table, steal_share, write_board, write_results
    from mcabench.runner import RunConfig
    from mcabench.scenario_file import ScenarioFileError, load_scenario_file
    from mcabench.workers import Limits

    algorithms_known = registry.algorithm_entries()
    scenarios_known = registry.scenario_entries()
    algorithms = args.algorithms or [e.id for e in algorithms_known.values() if e.builtin]
    _require_known("algorithm", algorithms, list(algorithms_known))
    scenarios: list[str | Scenario]
    if args.scenario_file:
        scenarios = []
        for path in args.scenario_file:
            try:
                sc = load_scenario_file(path, dt=args.dt)
            except ScenarioFileError as exc:
                raise UsageError(str(exc)) from None
            if sc.provenance.get("note"):
                print(f"{path}: {sc.provenance['note']}", file=sys.stderr)
            scenarios.append(sc)
    else:
        ids = args.scenarios or [e.id for e in scenarios_known.values() if e.builtin]
        _require_known("scenario", ids, list(scenarios_known))
        scenarios = list(ids)

    config = RunConfig(dt=args.dt, vestibular=args.vestibular)
    tasks = build_matrix(
        algorithms, scenarios, seeds=args.seeds, previews=args.preview, config=config
    )
    cached = {} if args.force else _finished_rows(args.out)
    start = time.perf_counter()
    host_start = cpu_times()
    finished: dict[int, RunResult] = {}

    def record(index: int, row: RunResult) -> None:
        finished[index] = row
        reused = " (reused)" if row.key in cached and cached[row.key] is row else ""
        j = f", J {row.metrics['tuning_cost']:.4f}" if row.metrics else ""
        print(
            f"[{len(finished)}/{len(tasks)}] {row.algorithm} on {row.scenario} seed {row.seed} "
            f"preview {row.preview}: {row.status}{j}{reused}",
            file=sys.stderr,
        )
        # Incremental: whatever happens next, the finished rows are on disk.
        done = [finished[i] for i in sorted(finished)]
        write_results(args.out, done, config, complete=False, host_since=host_start)

    if args.ray_address and args.executor != "ray":
        raise UsageError("--ray-address needs --executor ray")
    if args.executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise UsageError(
                "--executor ray needs Ray: pip install -c constraints.txt -e '.[ray]'"
            ) from None
    limits = Limits(timeout_s=args.run_timeout, memory_mb=args.run_memory)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        with _signals_as_interrupts():
            rows = run_matrix(
                tasks, jobs=args.jobs, executor=args.executor, ray_address=args.ray_address,
                limits=limits, out=args.out, cached=cached, on_result=record,
            )  # fmt: skip
    except BoardInterrupted as exc:
        done = [finished[i] for i in sorted(finished)]
        write_board(
            args.out, done, config, complete=False, interrupted=exc.name, host_since=host_start
        )
        print(
            f"mcabench: interrupted by {exc.name}: {len(done)} of {len(tasks)} rows saved in "
            f"{args.out / 'results.json'}; run the same command again to resume",
            file=sys.stderr,
        )
        return 128 + exc.signum
    write_board(args.out, rows, config, host_since=host_start)
    print(format_table(rows))
    steal = steal_share(host_start, cpu_times())
    if steal is not None and steal > STEAL_WARNING and any(r.key not in cached for r in rows):
        print(
            f"\nnote: the hypervisor took {100 * steal:.0f}% of this machine's CPU time during "
            "the board (steal): wall latency and deadline misses include its stalls; compare "
            "step_cpu_us, or run again on a quieter host",
            file=sys.stderr,
        )
    if not args.no_plots:
        from mcabench.plotting import plot_board

        plot_board(args.out)
    elapsed = time.perf_counter() - start
    reused = sum(1 for r in rows if r.key in cached)
    print(
        f"\nwrote {args.out / 'results.json'} and leaderboard.md in {elapsed:.1f} s"
        + (f" ({reused} finished rows reused; --force reruns them)" if reused else "")
    )
    failed = [r for r in rows if r.status == "failed"]
    if failed:
        logs = sorted({str(args.out / r.log) for r in failed if r.log})
        print(
            f"{len(failed)} of {len(rows)} runs failed"
            + (f"; logs: {', '.join(logs)}" if logs else ""),
            file=sys.stderr,
        )
        return EXIT_FAILED
    return EXIT_OK


class BoardInterrupted(Exception):
    """SIGINT or SIGTERM arrived while a board was running."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.name = signal.Signals(signum).name


@contextlib.contextmanager
def _signals_as_interrupts() -> Iterator[None]:
    def handler(signum: int, frame: object) -> None:
        raise BoardInterrupted(signum)

    saved = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


def _finished_rows(out: Path) -> dict[str, RunResult]:
    """Rows of an earlier board in ``out`` that can be reused: finished, keyed, with data."""
    from mcabench.results import read_results, trajectory_path

    try:
        doc = read_results(out)
    except (OSError, ValueError):
        return {}
    rows = {}
    for run in doc.get("runs", []):
        row = RunResult.from_json(run)
        if row.key and row.status in ("ok", "violated") and trajectory_path(out, row).exists():
            rows[row.key] = row
    return rows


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
    """``mcabench tune ID ...`` / ``mcabench train ID ...``: the algorithm's own offline step.

    An algorithm class offers one by defining a static or class method ``tune_main(argv)`` or
    ``train_main(argv)`` that parses ``argv`` itself and returns an exit status.
    """
    from mcabench import registry

    _require_known("algorithm", [args.id], list(registry.algorithm_entries()))
    try:
        cls = registry.algorithm_class(args.id)
    except registry.RegistryError as exc:
        raise UsageError(str(exc)) from None
    hook = getattr(cls, f"{args.command}_main", None)
    if hook is None:
        raise UsageError(f"algorithm {args.id!r} has no {args.command} step")
    return int(hook(list(args.args)))


COMMANDS = {
    "run": cmd_run,
    "list": cmd_list,
    "check": cmd_check,
    "plot": cmd_plot,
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


if __name__ == "__main__":
    sys.exit(main())
