"""Pieces the subcommands share: opening a recording, selecting frames, progress."""
from __future__ import annotations

import sys
from collections.abc import Iterable

from bayestrack.io import Recording, load_recording, parse_frames
from bayestrack.errors import UsageError

__all__ = ["open_recording", "command_recording", "selected_frames", "progress", "add_frames_arg"]


def open_recording(path: str, odometry: str | None = None) -> Recording:
    """Open the recording a command was given (see :func:`bayestrack.io.load_recording`).

    Parameters
    ----------
    path : str
        The recording's folder.
    odometry : str, optional
        The ``--odometry`` table.

    Returns
    -------
    bayestrack.io.Recording
        The recording.
    """
    return load_recording(path, odometry=odometry)


def command_recording(args) -> Recording:
    """The recording of a command line (``args.recording``, ``args.odometry``), opened
    once: choosing a method's defaults needs to know whether the rig moves before the
    command itself runs, and a recording's checks read every file's header.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    bayestrack.io.Recording
        The recording (kept as ``args.opened_recording``).
    """
    rec = getattr(args, "opened_recording", None)
    if rec is None:
        rec = open_recording(args.recording, getattr(args, "odometry", None))
        args.opened_recording = rec
    return rec


def add_frames_arg(parser) -> None:
    """Add the ``--frames A:B`` option.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        A sub-command's parser.
    """
    parser.add_argument("--frames", metavar="A:B", default=None,
                        help="frame indices A to B inclusive (default: all)")


def selected_frames(rec: Recording, spec: str | None) -> list[int]:
    """The frames of ``--frames`` present in the recording; refuses an empty selection.

    Parameters
    ----------
    rec : bayestrack.io.Recording
        The recording.
    spec : str or None
        The ``--frames`` value.

    Returns
    -------
    list of int
        The frames, at least one.

    Raises
    ------
    bayestrack.errors.UsageError
        If no frame of the recording is selected.
    """
    frames = parse_frames(spec, rec.frames)
    if not frames:
        raise UsageError(f"no frames of {rec.path} in {spec!r} "
                         f"(it has {rec.frames[0]}..{rec.frames[-1]})", field="--frames")
    return frames


def progress(iterable: Iterable, total: int | None = None, desc: str = "", unit: str = "frame"):
    """A tqdm bar on a terminal, nothing otherwise (logs and CI stay clean).

    Parameters
    ----------
    iterable : iterable
        What to iterate over.
    total : int, optional
        Its length, when ``iterable`` has none.
    desc : str, optional
        The bar's label.
    unit : str, optional
        The name of one item.

    Returns
    -------
    iterable
        The items of ``iterable``, wrapped in the bar.
    """
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=not sys.stderr.isatty(),
                leave=False)
