"""The seed table of research/ppo/README.md: trained policies scored on the board's scenarios.

``python -m mcabench.algorithms.ppo.research.seed_scores POLICY.npz ... --out scores.csv``
scores each policy with :func:`~..board_scores.score_policy` on the unseen DLC, the harsher
validation manoeuvres and the five lane changes of the board, and writes one row per policy
and scenario (lane changes: the mean over seeds 0-4). ``--guard`` runs them behind the
board's sway guard, as the ``ppo`` row does; ``--reference-limit envelope`` with the
reference clipped to the policy's training envelope (``PPOConfig.reference_limit``).

Which seed ships is decided on validation episodes of the training MDP (``--select``) and on
the harsh validation manoeuvres (``--harsh-eligible`` below, the filter of
``selection.choose_seed``'s ``eligible``); the DLC and the board's lane changes this table
reports choose nothing. ``--validation N`` instead scores each policy on N validation
episodes of the ``lane-change-random`` distribution behind the board's guard: the mean board
J and the share of steps whose tilt rate is over the threshold, the figures the shipping
rules compare. The tables it wrote are in research/ppo/seed-scores/.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path

from ..board_scores import (
    METRICS,
    SCENARIOS,
    harsh_eligible,
    score_policy,
    validation_scores,
    washout_harsh_rmse,
)


def main(argv: Sequence[str] | None = None) -> int:
    """Score the policies named on the command line; print the table, write ``--out``."""
    parser = argparse.ArgumentParser(
        prog="python -m mcabench.algorithms.ppo.research.seed_scores",
        description="Score PPO policy files on the DLC, ISO 3888-2, the slalom, the lane changes.",
    )
    parser.add_argument("policies", nargs="+", type=Path, help="policy .npz files")
    parser.add_argument("--out", type=Path, default=None, help="CSV to write")
    names = [name for name, _ in SCENARIOS]
    parser.add_argument(
        "--scenarios",
        type=lambda text: text.split(","),
        default=names,
        help=f"comma-separated subset of {','.join(names)} (default: all)",
    )
    parser.add_argument(
        "--validation", type=int, default=None, metavar="N",
        help="score on the first N validation episodes instead (mean J, tilt share)",
    )  # fmt: skip
    parser.add_argument(
        "--guard",
        action="store_true",
        help="run behind the board's sway guard, as the ppo row does (--validation always does)",
    )
    parser.add_argument(
        "--harsh-eligible",
        action="store_true",
        help="print whether each policy is below classical-washout on ISO 3888-2 and the "
        "slalom behind the guard (the seed choice's filter)",
    )
    parser.add_argument(
        "--reference-limit",
        choices=("none", "envelope"),
        default="none",
        help="clip the reference the policy sees to its training envelope (PPOConfig)",
    )
    args = parser.parse_args(argv)
    if args.validation is not None:
        if args.validation < 1:
            parser.error("--validation needs at least 1 episode")
        for path in args.policies:
            print(validation_scores(path, args.validation, args.reference_limit))
        return 0
    if args.harsh_eligible:
        washout = washout_harsh_rmse()
        print("classical-washout", washout)
        for path in args.policies:
            eligible, rows = harsh_eligible(path, washout, reference_limit=args.reference_limit)
            rmse = {r["scenario"]: r["sensed_f_y_rmse"] for r in rows}
            print(path, "eligible" if eligible else "not eligible", rmse)
        return 0
    unknown = sorted(set(args.scenarios) - set(names))
    if unknown:
        parser.error(f"unknown scenarios {unknown}; choose from {names}")
    rows = [
        row
        for path in args.policies
        for row in score_policy(path, None, args.scenarios, args.guard, args.reference_limit)
    ]
    fields = ["policy", "scenario", "status", *METRICS]
    writer = csv.DictWriter(sys.stdout, fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w", newline="") as fh:
            out = csv.DictWriter(fh, fields)
            out.writeheader()
            out.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
