"""Run a sweep: validate, expand, skip what ``--resume`` finds done, run, report.

Cases run one after another in this process by default (so that timings are
not disturbed), or on a Dask cluster (:mod:`grainsim.study.cluster`).  Rows are
appended to ``results.csv`` as each case finishes.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from .cases import (
    Case,
    GridVariant,
    SweepOptions,
    check_memory,
    check_particle_memory,
    expand_cases,
    grid_variants,
    validate_options,
)
from .errors import CaseFailedError, ContactMismatchError
from .measure import run_case
from .results import append_rows, parse_row, read_rows

__all__ = ["OPTIONS_FILE", "RESULTS_FILE", "CaseFailedError", "ContactMismatchError",
           "SweepResult", "prepare", "run_sweep"]

RESULTS_FILE = "results.csv"
OPTIONS_FILE = "sweep.json"


@dataclass
class SweepResult:
    """Outcome of :func:`run_sweep`.

    Attributes
    ----------
    out : Path
        The output folder.
    rows : list of dict
        Parsed rows of the sweep's cases (all, including resumed ones).
    ran : list of str
        Ids of the cases run by this call (not those skipped by resume).
    skipped : list of str
        Ids of the cases found finished and skipped.
    mismatches : list of dict
        Rows whose contacts differ from their reference grid's.
    """

    out: Path
    rows: list[dict]
    ran: list[str]
    skipped: list[str]
    mismatches: list[dict]


def prepare(options: SweepOptions) -> tuple[list[Case], list[GridVariant]]:
    """Validate ``options`` and expand them; raises ``ValueError`` before any case runs."""
    validate_options(options)
    check_particle_memory(options)
    cases = expand_cases(options)
    variants = grid_variants(options)
    check_memory(cases, variants)
    return cases, variants


def _finished(rows: list[dict], labels: list[str]) -> set[str]:
    """Case ids with a matching row for every grid label."""
    seen: dict[str, set[str]] = {}
    for row in rows:
        if row["contacts_match"] == "True":
            seen.setdefault(row["case_id"], set()).add(row["grid_label"])
    return {case_id for case_id, have in seen.items() if have >= set(labels)}


def run_sweep(options: SweepOptions, out: Path | str, *, resume: bool = False,
              scheduler: str | None = None, progress: bool = True,
              report: bool = True,
              run: Callable[[Case, list[GridVariant], int], list[dict]] = run_case
              ) -> SweepResult:
    """Run every case of a sweep and write ``results.csv``, ``report.md`` and plots.

    Parameters
    ----------
    options : SweepOptions
    out : path
        Output folder; created if missing.  It must not hold a ``results.csv``
        unless ``resume`` is True.
    resume : bool
        Keep the finished cases of ``out/results.csv`` and run only the others.
    scheduler : str, optional
        Address of a Dask distributed scheduler; cases then run on its workers.
    progress : bool
        Show a progress bar (case count, ETA) on stderr.
    report : bool
        Write ``report.md`` and the plots at the end.
    run : callable
        Runs one case (default :func:`~grainsim.study.measure.run_case`).

    Raises
    ------
    ValueError
        On a bad option, before any case runs.
    ContactMismatchError
        When grids disagree on a case's contacts; the rows (with
        ``contacts_match=False``) and the report are written first.
    CaseFailedError
        When a case could not run on the cluster; finished rows are kept.
    """
    cases, variants = prepare(options)
    out = Path(out)
    results = out / RESULTS_FILE
    if results.exists() and results.stat().st_size and not resume:
        raise ValueError(f"{results} exists: pass --resume to continue that sweep, or choose "
                         f"another --out folder")
    out.mkdir(parents=True, exist_ok=True)
    labels = [v.label for v in variants]
    sweep_ids = {c.case_id for c in cases}
    kept = read_rows(results, repair=True) if resume else []
    done = _finished(kept, labels) & sweep_ids
    stale = [row for row in kept if row["case_id"] not in done and row["case_id"] in sweep_ids]
    if stale:  # rows of cases that will run again (mismatch, or a grid added since)
        results.unlink()
        append_rows(results, [row for row in kept if row not in stale])
    (out / OPTIONS_FILE).write_text(options.to_json() + "\n")
    pending = [c for c in cases if c.case_id not in done]
    ran: list[str] = []
    mismatches: list[dict] = []
    bar = tqdm(total=len(cases), initial=len(cases) - len(pending), unit="case",
               desc="grainsim compare", disable=not progress, file=sys.stderr,
               dynamic_ncols=True)

    def record(case: Case, rows: list[dict]) -> bool:
        append_rows(results, rows)
        ran.append(case.case_id)
        bad = [row for row in rows if not row["contacts_match"]]
        mismatches.extend(bad)
        bar.set_postfix_str(f"{case.distribution}, {case.reading} reading, "
                            f"rmax/rmin {case.ratio:.3g}")
        bar.update(1)
        return not bad

    try:
        if scheduler is None:
            for case in pending:
                if not record(case, run(case, variants, options.threads)):
                    break
        else:
            from .cluster import run_on_cluster

            run_on_cluster(scheduler, pending, variants, options.threads, record, run)
    finally:
        bar.close()
    rows = [parse_row(row) for row in read_rows(results) if row["case_id"] in sweep_ids]
    result = SweepResult(out, rows, ran, sorted(done), mismatches)
    if report:
        from .report import write_report

        write_report(result, options, scheduler=scheduler)
    if mismatches:
        first = mismatches[0]
        raise ContactMismatchError(
            f"grid {first['grid_label']!r} found different contacts from "
            f"{first['reference_grid']!r} ({first['mismatched_pairs']} pairs differ) in case "
            f"{first['case_id']} ({first['distribution']}, rmin={first['rmin_m']:g} m, "
            f"rmax={first['rmax_m']:g} m); see {results}")
    return result

