"""Running a registered method over a recording's frames and writing its rows.

``detect``, ``track`` and ``count`` share this, and it is the one place that makes
their output safe:

- every option is checked, and the method's own options by starting it on the first
  frame, before any output file is touched;
- rows go to ``OUT.partial``, flushed frame by frame, which replaces ``OUT`` only
  when the run finishes (:mod:`bayestrack.io.output`); ``OUT.lock`` keeps a second
  writer away;
- ``OUT.json`` records where the table came from (:mod:`bayestrack.io.sidecar`);
- a frame no camera could observe is written as unknown, not as an empty room
  (:func:`unobservable`).

``--resume`` continues ``OUT.partial`` (or extends a finished ``OUT`` to more frames)
when its sidecar matches this run.  Resuming replays the method over the frames
already written without writing them again: engines carry state from frame to frame
(tracks, chains), and a replay from the same seed is what makes the resumed table
identical to an uninterrupted run.

With ``--workers N`` or ``--scheduler ADDRESS`` the rows of a method whose frames are
independent come from chunks of frames run on Dask (:mod:`bayestrack.cli.parallel`),
written in frame order under the same rules; the table is the serial run's, so a run
may be resumed with or without workers.  Resuming skips the frames written, except
for tracks, whose identities need the earlier frames again.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from bayestrack.cli.common import add_frames_arg, command_recording, progress, selected_frames
from bayestrack.cli.options import add_settings_args
from bayestrack.cli.parallel import (ChunkJob, add_parallel_args, check_parallel,
                                     parallel_requested)
from bayestrack.errors import FrameError, UsageError
from bayestrack.io.output import (OutputLock, check_output_path, filesystem_error,
                                  partial_path)
from bayestrack.io.sidecar import (file_sha256, read_sidecar, sidecar_mismatch, sidecar_path,
                                   write_sidecar)
from bayestrack.io.tables import TableWriter
from bayestrack.methods import available_methods, get_method
from bayestrack.settings import largest_count

__all__ = ["add_method_args", "run_rows", "completed_frames", "method_options",
           "unobservable", "non_negative_int", "run_metadata"]


def non_negative_int(text: str) -> int:
    """argparse type: a whole number >= 0.

    Parameters
    ----------
    text : str
        The argument as typed.

    Returns
    -------
    int
        Its value.

    Raises
    ------
    argparse.ArgumentTypeError
        If it is not a whole number or is negative.
    """
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must not be negative, got {value}")
    return value


def add_method_args(p, default_method: str | None = None, people: bool = True) -> None:
    """Add the options every inference command shares (recording, method, frames,
    seed, output, resume, settings).

    Parameters
    ----------
    p : argparse.ArgumentParser
        A sub-command's parser.
    default_method : str, optional
        The default ``--method``; without one the option is required.
    people : bool, optional
        Offer ``--people N``.
    """
    p.add_argument("recording", metavar="REC", help="recording folder (FORMAT.md)")
    p.add_argument("--method", "-m", default=default_method, required=default_method is None,
                   help="inference method: map, batch, rjmcmc, ensemble, pf, pointcloud"
                        + (f" (default: {default_method})" if default_method else ""))
    if people:
        p.add_argument("--people", type=non_negative_int, default=None, metavar="N",
                       help="the number of people, when known and fixed")
    add_frames_arg(p)
    p.add_argument("--seed", type=non_negative_int, default=0, help="random seed (default: 0)")
    p.add_argument("--out", "-o", required=True, metavar="CSV",
                   help="output table; written to CSV.partial and moved into place when "
                        "the run finishes, with its provenance in the sidecar .json")
    p.add_argument("--odometry", default=None, metavar="CSV",
                   help="moving rig: the odometry table to use, relative to REC "
                        "(default: odometry.csv), e.g. odometry_noisy.csv")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run (CSV.partial), or extend a finished "
                        "table to more frames; only when its sidecar matches this run")
    add_settings_args(p)
    add_parallel_args(p)


def method_options(args) -> dict:
    """The options passed to the method's functions by name (``--config``/``--set``
    fill ``args.method_options``).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    dict
        Dotted key to value.
    """
    return dict(getattr(args, "method_options", None) or {})


def check_people(args) -> None:
    """``--people`` within 0..the prior's largest count (a count the prior gives zero
    probability cannot be the known count)."""
    people = getattr(args, "people", None)
    if people is None:
        return
    if people < 0:
        raise UsageError(f"must not be negative, got {people}", field="--people")
    cap = largest_count(getattr(args, "resolved_settings", None) or {})
    if people > cap:
        raise UsageError(f"{people} exceeds the prior's largest count max_people = {cap}",
                         field="--people")


def unobservable(rec, frame: int) -> bool:
    """Whether no camera delivered a single valid depth pixel for ``frame`` (every
    camera dropped out, or saw nothing): its result is unknown, not an empty room.

    Parameters
    ----------
    rec : bayestrack.io.Recording
        The recording.
    frame : int
        The frame.

    Returns
    -------
    bool
        ``True`` when no camera measured anything.
    """
    for cam in rec.rig.cameras:
        try:
            depth = rec.depth_raw(frame, cam.name)
        except FrameError:
            continue
        if np.any(depth > 0):
            return False
    return True


def completed_frames(path: Path) -> int | None:
    """The last frame of a partly written table that is certainly complete, after
    cutting a torn last line; ``None`` when there is nothing to keep.  The last frame
    present is dropped too: the run may have stopped while writing it.

    Parameters
    ----------
    path : pathlib.Path
        The partial table; it is rewritten without the rows dropped.

    Returns
    -------
    int or None
        The last complete frame.

    Raises
    ------
    bayestrack.errors.UsageError
        If the file is not a table this command wrote.
    """
    if not path.is_file() or path.stat().st_size == 0:
        return None
    lines = path.read_text().splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    if not lines or lines[0].split(",")[0].strip() != "frame":
        raise UsageError("cannot resume: not a table this command wrote", path=path)
    try:
        frames = [int(line.split(",", 1)[0]) for line in lines[1:] if line.strip()]
    except ValueError:
        raise UsageError("cannot resume: a row does not start with a frame number",
                         path=path) from None
    if not frames:
        path.write_text(lines[0])
        return None
    last = frames[-1]
    kept = [lines[0]] + [line for line, f in zip(lines[1:], frames) if f != last]
    path.write_text("".join(kept))
    earlier = [f for f in frames if f != last]
    return earlier[-1] if earlier else None


def _frames_meta(spec, frames: list[int]) -> dict:
    return {"spec": spec, "first": frames[0], "last": frames[-1], "count": len(frames),
            "list": list(frames)}


def run_metadata(args, kind: str, rec, frames: list[int]) -> dict:
    """The sidecar of this run (without the fields known only at its end).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    kind : str
        The command (``detect``, ``track``, ``count``).
    rec : bayestrack.io.Recording
        The recording.
    frames : list of int
        The frames of the run.

    Returns
    -------
    dict
        The JSON-able sidecar fields.
    """
    from bayestrack import __version__

    return {"command": kind, "method": args.method, "people": getattr(args, "people", None),
            "settings": getattr(args, "resolved_settings", None) or {},
            "frames": _frames_meta(args.frames, frames), "seed": args.seed,
            "version": __version__, "recording": str(Path(rec.path).resolve()),
            "rig_sha256": file_sha256(Path(rec.path) / "rig.yaml"),
            # A moving rig's poses are part of the input: another odometry table is
            # another run.
            "odometry": None if rec.odometry is None else {
                "path": str(rec.odometry.path.resolve()),
                "sha256": file_sha256(rec.odometry.path)}}


def _resume_point(out: Path, partial: Path, meta: dict) -> tuple[int | None, list[str] | None]:
    """Prepare ``partial`` to continue and return (last frame kept, its header), or
    ``(None, None)`` to start afresh.  Exit 2 when the table to continue came from a
    different run."""
    frames = meta["frames"]["list"]
    if partial.is_file():
        source, finished = partial, False
    elif out.is_file():
        source, finished = out, True
    else:
        sys.stderr.write(f"nothing to resume at {out}; starting afresh\n")
        return None, None
    old = read_sidecar(source)
    if old is None:
        raise UsageError(f"cannot resume: no sidecar {sidecar_path(source).name} tells where "
                         "this table came from", path=source)
    differs = sidecar_mismatch(old, meta)
    if differs:
        raise UsageError(f"cannot resume: the table came from a different run ({differs})",
                         path=source)
    old_frames = list((old.get("frames") or {}).get("list") or [])
    if finished:
        if old_frames != frames[:len(old_frames)]:
            raise UsageError("cannot resume: its frames are not the first frames of this "
                             "run (frames differ)", path=source)
        shutil.copyfile(out, partial)
        kept = old_frames[-1] if old_frames else None
    else:
        if old_frames != frames:
            raise UsageError("cannot resume: the partial table is of other frames (frames: "
                             f"{old['frames'].get('spec')!r} != {meta['frames']['spec']!r})",
                             path=source)
        kept = completed_frames(partial)
    if kept is None and partial.stat().st_size == 0:
        return None, None
    header = partial.read_text().splitlines()[0].split(",")
    return kept, header


class _Terminated(Exception):
    pass


def _on_sigterm(signum, frame):  # so that `kill` lets the run release its lock
    raise _Terminated()


def run_rows(args, kind: str, columns: list[str], rows_of: Callable[..., Iterator],
             row_filter: Callable[[dict], dict] | None = None,
             dynamic_columns: Callable[[dict], list[str]] | None = None,
             method=None, settings=None) -> int:
    """Run ``rows_of(rec, frames, rng)`` and write its rows to ``args.out`` safely (see
    the module docstring).

    Parameters
    ----------
    args : the parsed command line (``recording, method, frames, seed, out, resume``,
        optionally ``people``, ``method_options``, ``resolved_settings``).
    kind : the command (``detect``, ``track``, ``count``), also the sidecar's command.
    columns : the table's header, or empty with ``dynamic_columns``.
    rows_of : ``(rec, frames, rng) -> iterator of (frame, rows)``.
    row_filter : maps each row the method yields to the row written.
    dynamic_columns : the header from the first row, for tables whose columns depend
        on the method (counts with a posterior).
    method, settings : the :class:`~bayestrack.methods.Method` and resolved settings
        ``rows_of`` runs; with ``--workers`` or ``--scheduler`` its ``kind`` rows are
        produced on Dask instead (:mod:`bayestrack.cli.parallel`), the same rows.

    Returns
    -------
    The exit status, 0.
    """
    check_people(args)
    job = None
    if parallel_requested(args):
        if method is None:
            raise UsageError(f"{kind} cannot split its frames among workers",
                             field="--workers")
        settings = method.default_settings() if settings is None else settings
        check_parallel(args, method, kind, settings)
        job = ChunkJob.of(args, method, kind, settings)
    rec = command_recording(args)
    frames = selected_frames(rec, args.frames)
    out = check_output_path(args.out, protected=[rec.path])
    partial = partial_path(out)
    meta = run_metadata(args, kind, rec, frames)
    previous = signal.getsignal(signal.SIGTERM)
    in_main = _in_main_thread()
    try:
        if in_main:
            signal.signal(signal.SIGTERM, _on_sigterm)
        with OutputLock(out):
            return _run_locked(args, kind, columns, rows_of, row_filter, dynamic_columns,
                               rec, frames, out, partial, meta, job)
    except OSError as exc:
        raise filesystem_error(exc, partial) from None
    except _Terminated:
        sys.stderr.write(f"{kind}: terminated; the frames done are in {partial} "
                         "(--resume continues)\n")
        return 143
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)


def _in_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _run_locked(args, kind, columns, rows_of, row_filter, dynamic_columns, rec, frames,
                out, partial, meta, job=None) -> int:
    done_until, header = None, None
    if args.resume:
        done_until, header = _resume_point(out, partial, meta)
        if done_until is not None:
            sys.stderr.write(f"resuming after frame {done_until}\n")
    with contextlib.ExitStack() as stack:
        if job is None:
            rng = np.random.default_rng(args.seed)
            todo = frames
            source = ((f, rows, unobservable(rec, f)) for f, rows in rows_of(rec, frames, rng))
        else:
            source, todo = _parallel_source(stack, args, job, frames, done_until)
        return _write_rows(args, kind, columns, row_filter, dynamic_columns, rec, frames,
                           todo, source, out, partial, meta, done_until, header)


def _parallel_source(stack, args, job, frames, done_until):
    """The rows of a run split among Dask workers (:mod:`bayestrack.cli.parallel`), and
    the frames they cover.  Resuming, detections and counts skip the frames written
    (each frame stands alone); tracks replay them, as a serial run does, since the
    identities of later frames follow from the positions of earlier ones."""
    from bayestrack.cli import parallel
    from bayestrack.cluster import dask_client

    todo = frames
    if done_until is not None and job.role != "track":
        todo = [f for f in frames if f > done_until]
    client = stack.enter_context(dask_client(args.scheduler, args.workers or 1))
    source = parallel.ordered_rows(client, job, todo, args.chunk)
    if job.role == "track":
        source = parallel.relink(source, job.method.linker(job.settings))
    return source, todo


def _write_rows(args, kind, columns, row_filter, dynamic_columns, rec, frames, todo, source,
                out, partial, meta, done_until, header) -> int:
    produced = iter(progress(source, total=len(todo), desc=kind))
    # The method checks its options when it starts: run the first frame before any
    # output is touched, so a refused option leaves every file as it was.
    first = next(produced, None)
    writer = None
    # Frames written before and not run again (a resumed parallel run): still listed.
    again = set(todo)
    unknown: list[int] = [f for f in frames if f not in again and unobservable(rec, f)]
    n_rows = 0

    def items():
        if first is not None:
            yield first
        yield from produced

    def open_writer(rows):
        nonlocal header
        if header is None:
            header = columns if dynamic_columns is None else \
                dynamic_columns(rows[0] if rows else {})
        w = TableWriter(partial, header, append=done_until is not None)
        write_sidecar(partial, {**meta, "complete": False})
        return w

    try:
        for frame, rows, blind in items():
            if row_filter is not None:
                rows = [row_filter(r) for r in rows]
            if writer is None:
                writer = open_writer(rows)
            if blind:
                unknown.append(frame)
                # Counts say so with an empty n; tracks and detections have no rows,
                # and the sidecar lists the frame.
                rows = [{}] if kind == "count" else []
            if done_until is not None and frame <= done_until:
                continue
            writer.write_rows([{"frame": frame, **r} for r in rows])
            n_rows += len(rows)
        if writer is None and done_until is not None:  # every frame was written before
            writer = open_writer([])
    finally:
        if writer is not None:
            writer.close()
    if writer is None:  # no frame at all: an empty table with the static header
        writer = TableWriter(partial, columns or ["frame"])
        writer.close()
    unknown.sort()
    final = {**meta, "complete": True, "unknown_frames": unknown,
             "table": out.name, "table_sha256": file_sha256(partial)}
    write_sidecar(out, final)
    os.replace(partial, out)
    stale = sidecar_path(partial)
    if stale.exists():
        stale.unlink()
    note = f", {len(unknown)} unobservable frames written as unknown" if unknown else ""
    sys.stderr.write(f"{kind}: {len(frames)} frames, {n_rows} rows written to {out}{note}\n")
    return 0


def method_or_error(name: str, role: str):
    method = get_method(name)
    if not method.can(role):
        able = [m for m in available_methods() if get_method(m).can(role)]
        raise UsageError(f"method {name!r} cannot {role} (methods that can: "
                         f"{', '.join(able) or 'none'})", field="--method")
    return method
