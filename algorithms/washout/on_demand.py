"""Tuning on demand: a tuned-on-test washout meets a run with no tuned file of its own.

The run is tuned inside the row, exactly as ``mcabench tune`` would tune it (same search,
same settings, one BLAS thread), and the file is written to the per-user cache
(:func:`~.tuned_files.cache_dir`), named after the run and its content hash, where the next
run on the same data finds it. A board row's cache is read-only (docs/security.md: only
offline steps write it), so there the file goes to the row's own scratch folder and is
gone with the row: ``mcabench tune`` on the same data keeps it for the boards after.
Nothing is written into the installed package.

Each axis pair is tuned on its own: the run's pair view (:func:`~.problem.pair_view`), that
pair's vestibular model and tilt-rate limit. On a combined run each pair's instance tunes
its own pair, so the two pairs' files are tuned separately, each on its own channel's J.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from mcabench.algorithms.washout.problem import pair_view
from mcabench.algorithms.washout.space import SearchSpace
from mcabench.algorithms.washout.tuned_files import (
    TunedParameters,
    cache_dir,
    load_tuned,
    tuned_document,
    tuned_file_name,
    write_tuned,
)
from mcabench.algorithms.washout.tuning import (
    TuneJob,
    TuneSettings,
    default_settings,
    tune_isolated,
)
from mcabench.types import CueingSetup, Scenario


def cache_file_name(run: Scenario, setup: CueingSetup) -> str:
    """``<tuned file name>-<first 12 hex digits of the content hash>.json``: two files of
    the same name but other data never share a cache entry. The hash is that of the pair
    view of ``setup.axis_pair`` (a lateral run's own hash); a run that carries several
    pairs has the pair in the name (``lane-change-braking-longitudinal-<hash>.json``)."""
    pair = setup.axis_pair
    stem = tuned_file_name(
        run.name,
        seed=run.seed,
        tuned_on="test",
        vestibular=setup.vestibular.name,
        dt=setup.dt,
        pair=pair if len(run.axis_pairs) > 1 else None,
    ).removesuffix(".json")
    return f"{stem}-{pair_view(run, pair).content_hash()[:12]}.json"


def tune_and_cache(
    setup: CueingSetup,
    *,
    space: SearchSpace,
    algorithm: str,
    command: str,
    settings: TuneSettings | None = None,
) -> TunedParameters:
    """Tune the washout over ``space`` (on ``setup.axis_pair``: its tilt-rate limit) on the
    pair view of ``setup.run`` and cache the file; the file, read.

    Progress goes to stderr. ``command`` is the ``mcabench tune`` command that makes the
    same file, recorded in it.

    Raises
    ------
    ValueError
        If the setup carries no run.
    TuningError
        If no parameter set keeps the platform inside the workspace.
    """
    run = setup.run
    if run is None:
        raise ValueError(f"{algorithm}: the setup carries no data of this run to tune on")
    # lateral rows keep the words they always had
    of_pair = f" ({setup.axis_pair} pair)" if setup.axis_pair != "lateral" else ""
    job = TuneJob(
        runs=(run,),
        vestibular=setup.vestibular.name,
        dt=setup.dt,
        settings=settings or default_settings(space),
        workspace=setup.workspace,
        g=setup.g,
        space=space,
        label=f"{algorithm}: tuning {run.name or '(unnamed)'}{of_pair}",
        show_progress=True,
        axis_pair=setup.axis_pair,
    )
    folder = cache_dir(space.name)
    path = folder / cache_file_name(run, setup)
    view_hash = pair_view(run, setup.axis_pair).content_hash()
    print(
        f"{algorithm}: no tuned parameters for {run.name or 'this run'}{of_pair} "
        f"(content hash {view_hash[:12]}): tuning them now, cached in {folder}",
        file=sys.stderr,
        flush=True,
    )
    result = tune_isolated(job)
    doc = tuned_document(
        result, job.problem(), tuned_on="test", algorithm=algorithm, command=command
    )
    try:
        return load_tuned(write_tuned(Path(path), doc))
    except PermissionError:  # a board row: its cache is read-only
        print(
            f"{algorithm}: the cache is read-only in a board row; `{command}` keeps the "
            "tuned parameters for the next board",
            file=sys.stderr,
            flush=True,
        )
        return load_tuned(write_tuned(Path(tempfile.gettempdir()) / path.name, doc))


__all__ = ["cache_file_name", "tune_and_cache"]
