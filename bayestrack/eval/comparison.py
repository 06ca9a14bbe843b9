"""Comparing methods on recordings: every (recording, method, seed) run, scored.

Each run is one call of :func:`execute_run`, a plain function of a :class:`RunSpec`,
so the same runs execute in-process (``serial=True``) or on a Dask cluster (a
``LocalCluster`` on 127.0.0.1 by default, or an existing scheduler) and give the same
numbers: a run's random generator comes from a ``numpy.random.SeedSequence`` built
from the recording name, the method name and the seed index alone, never from the
order in which runs are scheduled.

Results are written as runs complete: each run's tables under ``out/runs/<rec>/``
and ``table.csv`` / ``table.md`` rewritten after every completion, so an interrupted
comparison keeps every finished run.  A run that raises is a row with status
``error`` and its message; the others go on.  The figures are drawn at the end.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
import traceback
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from bayestrack.errors import UsageError
from bayestrack.eval.counts import counts_from_tracks, evaluate_counts
from bayestrack.eval.mot import evaluate_detections, evaluate_tracks
from bayestrack.io import load_recording, parse_frames, write_table
from bayestrack.io.sidecar import atomic_write_text
from bayestrack.settings import largest_count

__all__ = ["RunSpec", "run_seed_sequence", "execute_run", "compare", "TABLE_COLUMNS",
           "METRIC_COLUMNS", "write_tables", "rows_to_tracks", "rows_to_counts"]

# The metric columns of table.csv, in order (lower-case names as evaluate prints them).
METRIC_COLUMNS = ("mota", "motp", "idf1", "hota", "num_switches", "num_false_positives",
                  "num_misses", "precision", "recall", "exact_count_rate", "count_mae",
                  "mean_p_true", "count_ece", "ellipse_coverage_50", "ellipse_coverage_90",
                  # recall by height band and the height error (issue 19)
                  "recall_height_lt_1.3", "recall_height_1.3_1.6", "recall_height_1.6_1.9",
                  "recall_height_ge_1.9", "height_error_median")
TABLE_COLUMNS = ("recording", "method", "seed", "status", *METRIC_COLUMNS, "num_frames",
                 "seconds_per_frame", "model", "result", "error", "settings")
_TRACK_EXTRAS = ("sxx", "sxy", "syy", "score", "height", "sh")


@dataclass(frozen=True)
class RunSpec:
    """One run of a comparison: a method on a recording with one seed index.

    Parameters
    ----------
    path : str
        The recording's folder.
    name : str
        The recording's name in the outputs.
    method : str
        A registered method name.
    seed : int
        Seed index; the run's seed is :func:`run_seed_sequence` of it.
    people : int, optional
        Known, fixed number of people (default: estimated).
    frames : str, optional
        ``A:B`` frame range (default: all).
    threshold : float, optional
        Largest ground distance of a match when scoring, metres.
    settings : bayestrack.settings.Settings, optional
        The resolved settings (default: the method's defaults).
    """

    path: str
    name: str
    method: str
    seed: int
    people: int | None = None
    frames: str | None = None
    threshold: float = 0.5
    settings: object = None

    @property
    def stem(self) -> str:
        """File name stem of the run's tables, ``<method>-seed<k>`` (str)."""
        return f"{self.method}-seed{self.seed}"


def _stable_int(text: str) -> int:
    # Python's hash() of a str changes between processes; a digest does not.
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


def run_seed_sequence(recording: str, method: str, seed: int) -> np.random.SeedSequence:
    """The seed of one run, from (recording name, method, seed index) only.

    The same triple gives the same seed in every process and on every worker.

    Parameters
    ----------
    recording : str
        The recording's name.
    method : str
        The method's name.
    seed : int
        The seed index.

    Returns
    -------
    numpy.random.SeedSequence
        The run's seed.
    """
    return np.random.SeedSequence([_stable_int(recording), _stable_int(method), int(seed)])


def rows_to_tracks(frame_rows: Iterable[tuple[int, list[dict]]]) -> pd.DataFrame:
    """Collect a method's track stream into a track table.

    Parameters
    ----------
    frame_rows : iterable of (int, list of dict)
        ``(frame, rows)`` pairs; each row has ``id, x, y`` and optionally
        ``sxx, sxy, syy, score``.

    Returns
    -------
    pandas.DataFrame
        Columns ``frame, id, x, y`` and each optional column every row has.
    """
    records = [{"frame": int(f), **r} for f, rows in frame_rows for r in rows]
    cols = ["frame", "id", "x", "y"]
    if records:
        cols += [c for c in _TRACK_EXTRAS if all(c in r for r in records)]
    df = pd.DataFrame(records, columns=cols)
    return df.astype({"frame": np.int64, "id": np.int64, "x": float, "y": float})


def rows_to_detections(frame_rows) -> pd.DataFrame:
    """Collect a method's detection stream into a detection table.

    Parameters
    ----------
    frame_rows : iterable of (int, list of dict)
        ``(frame, rows)`` pairs; each row has ``x, y`` and optionally ``score``, ``height``.

    Returns
    -------
    pandas.DataFrame
        Columns ``frame, x, y, score, height`` (score 1 and height NaN where a row has
        none).
    """
    records = [{"frame": int(f), "x": r["x"], "y": r["y"], "score": r.get("score", 1.0),
                "height": r.get("height", np.nan)} for f, rows in frame_rows for r in rows]
    df = pd.DataFrame(records, columns=["frame", "x", "y", "score", "height"])
    return df.astype({"frame": np.int64, "x": float, "y": float, "score": float})


def rows_to_counts(frame_rows) -> pd.DataFrame:
    """Collect a method's count stream into a count table.

    Parameters
    ----------
    frame_rows : iterable of (int, dict or list of dict)
        ``(frame, row)`` pairs; a row has ``n`` and optionally ``p``, the posterior
        probabilities of 0, 1, ... people.

    Returns
    -------
    pandas.DataFrame
        Columns ``frame, n`` and, when any row has a posterior, ``p0, ..., pK``.
    """
    frames, ns, ps = [], [], []
    for f, rows in frame_rows:
        row = rows[0] if isinstance(rows, list) else rows
        frames.append(int(f))
        ns.append(int(row["n"]))
        p = row.get("p")
        ps.append(None if p is None else np.asarray(p, dtype=float).ravel())
    df = pd.DataFrame({"frame": np.array(frames, dtype=np.int64),
                       "n": np.array(ns, dtype=np.int64)})
    if any(p is not None for p in ps):
        K = max(len(p) for p in ps if p is not None)
        prob = np.zeros((len(ps), K))
        for i, p in enumerate(ps):
            if p is None:  # a frame without a posterior: all mass on its point estimate
                if ns[i] < K:
                    prob[i, ns[i]] = 1.0
            else:
                prob[i, :len(p)] = p
        for k in range(K):
            df[f"p{k}"] = prob[:, k]
    return df


def settings_columns(method, settings) -> dict:
    """The table's view of a run's settings: ``model``, the model settings where they
    differ from :class:`~bayestrack.models.ModelSpec`'s defaults (``key=value``, so
    the table shows when two engines did not share one posterior), and ``settings``,
    all of them as JSON."""
    from bayestrack.models.spec import ModelSpec
    from bayestrack.settings import changed_settings

    model = ""
    if settings.model is not None:
        changed = changed_settings(settings.model, ModelSpec())
        model = " ".join(f"{k}={v}" for k, v in changed.items())
    return {"model": model, "settings": json.dumps(settings.as_dict())}


def method_settings(methods: dict, assignments=(), moving: bool = False) -> dict:
    """The resolved :class:`~bayestrack.settings.Settings` of each method (name ->
    :class:`~bayestrack.methods.Method`) with ``(key, value)`` ``assignments``: each
    applies to the methods that have the key, and a key no method has is an error;
    ``moving``: for a moving rig's recording (the methods' moving-rig defaults)."""
    from bayestrack.settings import has_setting

    assignments = list(assignments)
    defaults = {name: method.default_settings(moving) for name, method in methods.items()}
    for key, _ in assignments:
        if not any(has_setting(base, key) for base in defaults.values()):
            raise UsageError(f"unknown setting (not one of {', '.join(methods)})", field=key)
    return {name: method.settings([(k, v) for k, v in assignments
                                   if has_setting(defaults[name], k)], moving=moving)
            for name, method in methods.items()}


def execute_run(spec: RunSpec, method=None) -> tuple[dict, dict[str, pd.DataFrame]]:
    """Run and score one run of a comparison.

    Never raises for a failing method: the row then has status ``error`` and the
    message.

    Parameters
    ----------
    spec : RunSpec
        The run.
    method : bayestrack.methods.Method, optional
        The method to run (default: looked up by ``spec.method``).

    Returns
    -------
    row : dict
        The run's row of the comparison table (status, timings, metrics).
    tables : dict of str to pandas.DataFrame
        The result tables by kind (``tracks``, ``detections``, ``counts``).
    """
    from bayestrack.methods import count_row, get_method

    row = {"recording": spec.name, "method": spec.method, "seed": spec.seed,
           "status": "ok", "error": ""}
    tables: dict[str, pd.DataFrame] = {}
    try:
        rec = load_recording(spec.path)
        frames = parse_frames(spec.frames, rec.frames)
        if not frames:
            raise UsageError(f"no frames of {rec.path} in {spec.frames!r}", field="--frames")
        method = method if method is not None else get_method(spec.method)
        settings = spec.settings if spec.settings is not None else \
            method.default_settings(rec.moving)
        row.update(settings_columns(method, settings))
        track_ss, _ = run_seed_sequence(spec.name, spec.method, spec.seed).spawn(2)
        t0 = time.perf_counter()
        # one run of the engine gives every table: one posterior, one answer
        detect_only = not method.can("track") and method.can("detect")
        estimates = list(method.estimates(rec, frames, spec.people,
                                          np.random.default_rng(track_ss), settings,
                                          detect=detect_only, in_view=method.can("count")))
        if detect_only:
            tables["detections"] = rows_to_detections((f, e.detect_rows())
                                                      for f, e in estimates)
        else:
            tables["tracks"] = rows_to_tracks((f, e.track_rows()) for f, e in estimates)
        if method.can("count"):
            tables["counts"] = rows_to_counts((f, [count_row(e)]) for f, e in estimates)
        elapsed = time.perf_counter() - t0
        row["num_frames"] = len(frames)
        row["seconds_per_frame"] = elapsed / len(frames)
        metrics: dict = {}
        gt = rec.ground_truth()
        if gt is not None and "tracks" in tables:
            metrics.update(evaluate_tracks(gt, tables["tracks"], spec.threshold, frames))
        elif gt is not None and "detections" in tables:
            metrics.update(evaluate_detections(gt, tables["detections"], spec.threshold,
                                               frames))
        gt_counts = rec.ground_truth_counts()
        if gt_counts is not None:
            counts = tables.get("counts")
            if counts is None and "tracks" in tables:
                counts = counts_from_tracks(tables["tracks"], frames)
            if counts is not None:
                metrics.update(evaluate_counts(gt_counts, counts, frames=frames))
        row.update({k: metrics[k] for k in METRIC_COLUMNS if k in metrics})
    except Exception as exc:  # a failing run is a row of the table, not the end
        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        row["traceback"] = traceback.format_exc()
    return row, tables


# -- tables -------------------------------------------------------------------------

def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, (float, np.floating)):
        return f"{value:.4g}"
    return str(value)


def _markdown(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(_fmt(r[c]).replace("|", "/") for c in cols) + " |")
    return "\n".join(lines) + "\n"


def _summary(table: pd.DataFrame) -> pd.DataFrame:
    """Mean of every metric over the seeds of each (recording, method)."""
    ok = table[table["status"] == "ok"]
    cols = [c for c in (*METRIC_COLUMNS, "seconds_per_frame") if c in ok.columns]
    g = ok.groupby(["recording", "method"], sort=True)
    out = g[cols].mean(numeric_only=True)
    out.insert(0, "runs", g.size())
    return out.reset_index()


def write_tables(table: pd.DataFrame, out: Path) -> None:
    """Write the comparison table as ``table.csv`` and ``table.md``.

    Each file is replaced atomically, so a reader never sees half a table.

    Parameters
    ----------
    table : pandas.DataFrame
        One row per run.
    out : pathlib.Path
        The comparison's folder.

    Returns
    -------
    None
    """
    out = Path(out)
    table = table.sort_values(["recording", "method", "seed"], kind="stable")
    table = table.reindex(columns=[*TABLE_COLUMNS, *(c for c in table.columns
                                                     if c not in TABLE_COLUMNS)])
    shown = table.dropna(axis=1, how="all")
    write_table(table, out / "table.csv")
    md = ["# Comparison", "", "## Runs", "",
          _markdown(shown.drop(columns=["result", "settings"], errors="ignore"))]
    if (table["seed"] > 0).any() and (table["status"] == "ok").any():
        summary = _summary(table).dropna(axis=1, how="all")
        md += ["## Mean over seeds", "", _markdown(summary)]
    atomic_write_text(out / "table.md", "\n".join(md))


# -- orchestration ------------------------------------------------------------------

def _labels(paths: list[Path]) -> list[str]:
    """Unique output names for the recordings (the folder name, numbered if repeated)."""
    names, seen = [], {}
    for p in paths:
        base = p.resolve().name or "recording"
        seen[base] = seen.get(base, 0) + 1
        names.append(base if seen[base] == 1 else f"{base}-{seen[base]}")
    return names


def _run_serial(specs, methods):
    for spec in specs:
        yield spec, execute_run(spec, methods[spec.method])


def _run_dask(specs, methods, scheduler: str | None, workers: int, processes: bool):
    from distributed import as_completed

    from bayestrack.cluster import dask_client, on_one_thread

    with dask_client(scheduler, workers, processes) as client:
        # The Method goes with the run, so a worker process need not have registered it
        # (its functions travel by reference to their module, imported there).
        futures = {client.submit(on_one_thread, execute_run, s, methods[s.method], pure=False,
                                 key=f"run-{s.name}-{s.stem}-{i}"): s
                   for i, s in enumerate(specs)}
        for fut in as_completed(futures):
            spec = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:  # the worker itself died or could not unpickle
                result = ({"recording": spec.name, "method": spec.method, "seed": spec.seed,
                           "status": "error", "error": f"{type(exc).__name__}: {exc}"}, {})
            yield spec, result


def compare(recordings: list[str | Path], methods: list[str], out: str | Path, seeds: int = 1,
            people: int | None = None, frames: str | None = None, threshold: float = 0.5,
            scheduler: str | None = None, serial: bool = False, workers: int = 2,
            processes: bool = True, progress: Callable | None = None,
            plots: bool = True, assignments=()) -> pd.DataFrame:
    """Run every method on every recording with ``seeds`` seeds, score the runs and
    write ``out/table.csv``, ``out/table.md``, ``out/runs/<rec>/<method>-seed<k>.csv``
    (tracks, or detections/counts for methods without tracks; counts of a method that
    also tracks go to ``...-seed<k>.counts.csv``) and the figures under ``out/plots``.

    ``scheduler`` is the address of a running Dask scheduler; without it a
    LocalCluster on 127.0.0.1 with ``workers`` workers (processes, or threads in this
    process with ``processes=False``, which also sees methods registered at run
    time); ``serial`` runs everything here.  ``progress`` wraps the iterable of
    completed runs (e.g. :func:`bayestrack.cli.common.progress`).

    Parameters
    ----------
    recordings : list of str or pathlib.Path
        Recording folders.
    methods : list of str
        Registered method names.
    out : str or pathlib.Path
        Output folder.
    seeds : int, optional
        Runs per method and recording, seed indices ``0 .. seeds - 1``.
    people : int, optional
        Known, fixed number of people (default: estimated).
    frames : str, optional
        ``A:B`` frame range (default: all).
    threshold : float, optional
        Largest ground distance of a match, metres.
    scheduler : str, optional
        Address of a running Dask scheduler.
    serial : bool, optional
        Run everything in this process.
    workers : int, optional
        Workers of the local cluster.
    processes : bool, optional
        Local workers are processes (else threads of this process).
    progress : callable, optional
        Wraps the iterable of completed runs.
    plots : bool, optional
        Draw the figures.
    assignments : iterable of (str, object), optional
        ``(dotted key, value)`` settings (``--config``, ``--set``), each applied to the
        methods that have it (:func:`method_settings`); the table's ``model`` and
        ``settings`` columns show what each run used.

    Returns
    -------
    pandas.DataFrame
        The comparison table, one row per run.

    Raises
    ------
    bayestrack.errors.UsageError
        On no recordings or methods, fewer than one seed or worker, or a
        non-positive threshold.
    """
    from bayestrack.methods import get_method

    paths = [Path(r) for r in recordings]
    if not paths:
        raise UsageError("no recordings given", field="REC")
    if not methods:
        raise UsageError("no methods given", field="--methods")
    if int(seeds) < 1:
        raise UsageError(f"--seeds must be at least 1, got {seeds}", field="--seeds")
    if workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}", field="--workers")
    if threshold <= 0:
        raise UsageError(f"--threshold must be positive, got {threshold}", field="--threshold")
    registered = {m: get_method(m) for m in methods}
    resolved = method_settings(registered, assignments)
    on_robot = method_settings(registered, assignments, moving=True)
    if people is not None:
        if people < 0:
            raise UsageError(f"must not be negative, got {people}", field="--people")
        for name, settings in resolved.items():
            cap = largest_count(settings)
            if people > cap:
                raise UsageError(f"{people} exceeds {name}'s largest count max_people = "
                                 f"{cap}", field="--people")
    names = _labels(paths)
    selected, moving = {}, {}
    for p, name in zip(paths, names):  # fail early on a recording that cannot be opened
        rec = load_recording(p)
        moving[name] = rec.moving
        selected[name] = parse_frames(frames, rec.frames)
        if not selected[name]:
            raise UsageError(f"no frames of {p} in {frames!r}", field="--frames")
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    specs = [RunSpec(str(p), n, m, k, people, frames, float(threshold),
                     (on_robot if moving[n] else resolved)[m])
             for p, n in zip(paths, names) for m in methods for k in range(int(seeds))]

    runs = (_run_serial(specs, registered) if serial
            else _run_dask(specs, registered, scheduler, workers, processes))
    if progress is not None:
        runs = progress(runs, total=len(specs), desc="compare", unit="run")
    rows, kept = [], {}
    for spec, (row, tables) in runs:
        row = dict(row)
        folder = out / "runs" / spec.name
        tb = row.pop("traceback", None)
        if tb:  # the table has the one-line message; the whole story goes beside the run
            folder.mkdir(parents=True, exist_ok=True)
            atomic_write_text(folder / f"{spec.stem}.error.txt", tb)
        main = next((k for k in ("tracks", "detections", "counts") if k in tables), None)
        for kind, df in tables.items():
            suffix = ".csv" if kind == main else f".{kind}.csv"
            path = write_table(df, folder / f"{spec.stem}{suffix}")
            if kind == main:
                row["result"] = str(path.relative_to(out))
        rows.append(row)
        if spec.seed == 0 and tables and row["status"] == "ok":
            kept[(spec.name, spec.method)] = tables
        write_tables(pd.DataFrame(rows), out)
    table = pd.DataFrame(rows).sort_values(["recording", "method", "seed"], kind="stable")
    table = table.reset_index(drop=True)
    if plots:
        try:
            _draw(out, paths, names, selected, methods, kept, table)
        except Exception as exc:  # figures are a bonus; the table is the result
            warnings.warn(f"figures not drawn: {type(exc).__name__}: {exc}", stacklevel=2)
    return table


def _draw(out: Path, paths, names, frames, methods, kept, table) -> None:
    from bayestrack import plots

    folder = out / "plots"
    folder.mkdir(parents=True, exist_ok=True)
    for path, name in zip(paths, names):
        rec = load_recording(path)
        gt = rec.ground_truth()
        tracks = {m: kept[(name, m)]["tracks"] for m in methods
                  if "tracks" in kept.get((name, m), {})}
        if tracks or gt is not None:
            plots.plot_trajectories(gt, tracks, area=rec.rig.area,
                                    path=folder / f"trajectories-{name}.png",
                                    title=f"{name}: top view (seed 0)")
        counts = {}
        for m in methods:
            t = kept.get((name, m), {})
            if "counts" in t:
                counts[m] = t["counts"]
            elif "tracks" in t:
                counts[m] = counts_from_tracks(t["tracks"], frames[name])
        plots.plot_counts(rec.ground_truth_counts(), counts,
                          path=folder / f"counts-{name}.png", title=f"{name}: count over time")
    plots.plot_accuracy_vs_time(table, path=folder / "accuracy-vs-time.png")

