"""The settings arguments of the commands that run a method: ``--config FILE.yaml``
and repeatable ``--set KEY=VALUE`` (see :mod:`bayestrack.settings`)."""
from __future__ import annotations

from bayestrack.settings import parse_assignment, read_config_file

__all__ = ["add_settings_args", "assignments", "resolve_settings"]


def add_settings_args(parser) -> None:
    """Add ``--config FILE.yaml`` and the repeatable ``--set KEY=VALUE`` options.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        A sub-command's parser.
    """
    parser.add_argument("--config", metavar="FILE.yaml", default=None,
                        help="settings file (the YAML of `bayestrack config --method M`, "
                             "or any part of it)")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                        dest="settings",
                        help="one setting by dotted key, after --config (repeatable), "
                             "e.g. model.prior.beta=0.01 or engine.n_chains=4")


def assignments(args) -> list[tuple[str, object]]:
    """The ``(key, value)`` pairs of ``--config`` then ``--set``, in the order they
    apply (later ones win).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    list of tuple of (str, object)
        The settings' ``(dotted key, value)`` pairs.
    """
    pairs = read_config_file(args.config) if getattr(args, "config", None) else []
    return pairs + [parse_assignment(text) for text in getattr(args, "settings", [])]


def resolve_settings(args, method):
    """The run's :class:`~bayestrack.settings.Settings` for ``method``; also kept as
    ``args.resolved_settings`` (a JSON-able dict) for the result's sidecar, and the
    pairs as ``args.method_options`` (dotted key -> value, later ones winning), which
    the method's functions take as keyword options.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (given the attributes above).
    method : bayestrack.methods.Method
        The method the settings are for.

    Returns
    -------
    bayestrack.settings.Settings
        The resolved model and engine settings.
    """
    pairs = assignments(args)
    settings = method.settings(pairs, moving=_moving(args))
    args.resolved_settings = settings.as_dict()
    args.method_options = dict(pairs)
    return settings


def _moving(args) -> bool:
    """Whether the command's recording is a moving rig (a method's model defaults
    differ there); a recording that does not open is the command's own error to
    report, later."""
    from bayestrack.cli.common import command_recording
    from bayestrack.errors import BayestrackError

    if not getattr(args, "recording", None):
        return False
    try:
        return command_recording(args).moving
    except (BayestrackError, OSError):
        return False
