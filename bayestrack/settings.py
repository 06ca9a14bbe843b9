"""Settings of a run: the model spec and the engine's configuration, by dotted key.

A run's settings are a tree of frozen dataclasses, :class:`Settings`: ``model`` is a
:class:`~bayestrack.models.spec.ModelSpec` (``model.shape``, ``model.observation``,
``model.prior``) and ``engine`` the method's configuration dataclass (nested
dataclasses are sub-keys: ``engine.dogleg.initial_radius`` of the map method).  Keys
are the dataclasses' own field names, read from the classes, so a field added to any
of them is a setting at once.

Values come, in this order, from the dataclasses' defaults, the method's declared
model defaults (:attr:`bayestrack.methods.Method.model_defaults`), a YAML file
(``--config``, nested mappings or dotted keys) and ``--set KEY=VALUE`` pairs (the
value read as YAML).  Every value is checked against its field's annotation, and the
class's own checks run on the result; an unknown key, an ambiguous one or a bad value
is a :class:`~bayestrack.errors.UsageError` naming the key.

A key may leave out intermediate levels when what remains names one field only
(``engine.max_iterations`` for ``engine.map.dogleg.max_iterations`` of the ensemble
method).
"""
from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import yaml

from bayestrack.errors import BayestrackError, UsageError

__all__ = ["Settings", "largest_count", "parse_assignment", "read_config_file", "apply_settings",
           "has_setting", "changed_settings", "settings_dict", "settings_yaml",
           "setting_paths", "flatten"]


@dataclass(frozen=True)
class Settings:
    """The fully resolved settings of a run.

    Parameters
    ----------
    model : bayestrack.models.spec.ModelSpec or None
        The :class:`~bayestrack.models.spec.ModelSpec`, or ``None`` for a method without
        a scene model (``pointcloud``).
    engine : dataclass
        The method's configuration dataclass.
    """

    model: object = None
    engine: object = None

    def as_dict(self) -> dict:
        """Plain, JSON- and YAML-able nested dict of every setting."""
        return settings_dict(self)


def largest_count(settings: "Settings | Mapping") -> int:
    """The largest number of people a run's scene prior allows (``max_people``).

    A known count above it has zero prior probability, so ``--people`` is checked
    against it; a method without a scene model gets :class:`ScenePrior`'s default.

    Parameters
    ----------
    settings : Settings or Mapping
        Resolved settings, or their :meth:`Settings.as_dict` form.

    Returns
    -------
    int
    """
    from bayestrack.models.priors import ScenePrior

    if isinstance(settings, Mapping):
        prior = (settings.get("model") or {}).get("prior") or {}
        return int(prior.get("max_people", ScenePrior.max_people))
    model = getattr(settings, "model", None)
    return int(model.prior.max_people) if model is not None else ScenePrior.max_people


# -- reading keys and values ---------------------------------------------------------
def parse_assignment(text: str) -> tuple[str, object]:
    """``"KEY=VALUE"`` as ``(key, value)`` with the value read by ``yaml.safe_load``
    (``0.01`` a float, ``true`` a bool, ``null`` None, ``[4, 4, 4]`` a list).

    Parameters
    ----------
    text : str
        ``KEY=VALUE`` as given to ``--set``.

    Returns
    -------
    key : str
        The dotted key.
    value : object
        The parsed value.

    Raises
    ------
    bayestrack.errors.UsageError
        If there is no ``=`` or the value is not YAML.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UsageError(f"expected KEY=VALUE, got {text!r}", field="--set")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise UsageError(f"value {raw!r} is not YAML: {exc}".splitlines()[0],
                         field=key) from None
    return key, value


def flatten(tree: Mapping, prefix: str = "") -> list[tuple[str, object]]:
    """``(dotted key, value)`` of every leaf of a nested mapping, in order.

    Parameters
    ----------
    tree : Mapping
        A nested mapping.
    prefix : str, optional
        Prepended to every key.

    Returns
    -------
    list of tuple of (str, object)
        The leaves (an empty mapping is a leaf).
    """
    out = []
    for key, value in tree.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out += flatten(value, dotted + ".")
        else:
            out.append((dotted, value))
    return out


def read_config_file(path: str | Path) -> list[tuple[str, object]]:
    """The ``(dotted key, value)`` pairs of a YAML settings file (``--config``).

    Parameters
    ----------
    path : str or pathlib.Path
        The YAML file.

    Returns
    -------
    list of tuple of (str, object)
        The settings, in the file's order.

    Raises
    ------
    bayestrack.errors.UsageError
        If the file cannot be read or is not a mapping.
    """
    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise UsageError(f"cannot read: {exc.strerror}", path=path, field="--config") from None
    except yaml.YAMLError as exc:
        raise UsageError(f"not YAML: {exc}".splitlines()[0], path=path) from None
    if tree is None:
        return []
    if not isinstance(tree, Mapping):
        raise UsageError("expected a mapping of settings (model: ..., engine: ...)",
                         path=path)
    return flatten(tree)


# -- the tree of dataclasses ---------------------------------------------------------
def _fields(obj) -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(obj) if f.init]


def _is_node(value) -> bool:
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


def setting_paths(obj, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every key (as a tuple of names) of a tree of dataclasses: its fields, and the
    fields of the dataclasses they hold.

    Parameters
    ----------
    obj : dataclass
        The settings tree.
    prefix : tuple of str, optional
        Prepended to every key (used by the recursion).

    Returns
    -------
    list of tuple of str
        The keys, depth first in field order.
    """
    out = []
    for f in _fields(obj):
        path = prefix + (f.name,)
        out.append(path)
        value = getattr(obj, f.name)
        if _is_node(value):
            out += setting_paths(value, path)
    return out


def _plain(value):
    if _is_node(value):
        return {f.name: _plain(getattr(value, f.name)) for f in _fields(value)}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    try:  # numpy scalars
        return value.item()
    except AttributeError:
        return repr(value)


def settings_dict(obj) -> dict:
    """A tree of dataclasses as plain nested dicts (JSON- and YAML-able).

    Parameters
    ----------
    obj : dataclass or object
        The tree (any value: leaves are returned as plain values).

    Returns
    -------
    dict
        The nested mapping of field names to values.
    """
    return _plain(obj)


def settings_yaml(obj, header: str = "") -> str:
    """The YAML of :func:`settings_dict`, readable back with ``--config``.

    Parameters
    ----------
    obj : dataclass
        The settings tree.
    header : str, optional
        Text written above as ``#`` comment lines.

    Returns
    -------
    str
        The YAML text.
    """
    text = yaml.safe_dump(settings_dict(obj), sort_keys=False, default_flow_style=False)
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    return "\n".join(lines + [text.rstrip()]) + "\n"


def _resolve_key(root, key: str) -> tuple[str, ...]:
    """The full path of ``key`` in the tree ``root``: the path itself if it exists,
    else the one path that ends with the key's remaining names."""
    names = tuple(p for p in key.split("."))
    if not all(names):
        raise UsageError("empty name in the key", field=key)
    node, i = root, 0
    while i < len(names) and _is_node(node) and names[i] in {f.name for f in _fields(node)}:
        node = getattr(node, names[i])
        i += 1
    if i == len(names):
        return names
    if not _is_node(node):
        if node is None and i == 1:
            raise UsageError(f"this method has no {names[0]} settings", field=key)
        raise UsageError(f"{'.'.join(names[:i])} has no sub-settings", field=key)
    rest = names[i:]
    found = [names[:i] + p for p in setting_paths(node) if p[-len(rest):] == rest]
    if len(found) == 1:
        return found[0]
    where = ".".join(names[:i]) or "the settings"
    if not found:
        known = ", ".join(f.name for f in _fields(node))
        raise UsageError(f"unknown setting (the keys of {where}: {known})", field=key)
    raise UsageError(f"ambiguous setting, one of {', '.join('.'.join(p) for p in found)}",
                     field=key)


def _hints(cls) -> dict:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # an annotation that does not evaluate: fall back to the defaults
        return {}


def _allowed(hint) -> tuple | None:
    if hint is None:
        return None
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return typing.get_args(hint)
    return (hint,)


def _coerce_one(kind, current, value, key: str):
    """``value`` as a value of type ``kind``, or raise ``TypeError``."""
    origin = typing.get_origin(kind) or kind
    if kind is type(None):
        if value is None:
            return None
    elif origin is bool:
        if isinstance(value, bool):
            return value
    elif origin is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif origin is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif origin is str:
        if isinstance(value, str):
            return value
    elif origin is tuple:
        if isinstance(value, (list, tuple)):
            args = [a for a in typing.get_args(kind) if a is not Ellipsis]
            out = []
            for k, v in enumerate(value):
                a = args[min(k, len(args) - 1)] if args else None
                out.append(v if a is None else _coerce_one(a, None, v, key))
            return tuple(out)
    elif isinstance(origin, type):
        if isinstance(value, origin):
            return value
        if isinstance(value, Mapping) and _is_node(current) and isinstance(current, origin):
            for k, v in value.items():
                current = _assign(current, tuple(str(k).split(".")), v, f"{key}.{k}")
            return current
    raise TypeError


def _coerce(owner, name: str, value, key: str):
    current = getattr(owner, name)
    kinds = _allowed(_hints(type(owner)).get(name))
    if kinds is None or (kinds == (object,) and current is not None):
        # no usable annotation: the default's type (a default of None allows anything)
        kinds = (object,) if current is None else (type(current),)
    for kind in kinds:
        try:
            return _coerce_one(kind, current, value, key)
        except TypeError:
            continue
    shown = " or ".join(getattr(k, "__name__", str(k)).replace("NoneType", "null")
                        for k in kinds)
    raise UsageError(f"expected {shown}, got {value!r}", field=key)


def _assign(node, path: tuple[str, ...], value, key: str):
    """``node`` (a dataclass) with the field at ``path`` set to ``value``."""
    name = path[0]
    if len(path) == 1:
        new = _coerce(node, name, value, key)
    else:
        new = _assign(getattr(node, name), path[1:], value, key)
    try:
        return dataclasses.replace(node, **{name: new})
    except BayestrackError as exc:
        raise UsageError(exc.reason, field=key) from None
    except (TypeError, ValueError) as exc:
        raise UsageError(str(exc), field=key) from None


def has_setting(root, key: str) -> bool:
    """Whether ``key`` names one setting of the tree ``root`` (see the module
    docstring), so that :func:`apply_settings` would take it.

    Parameters
    ----------
    root : dataclass
        The settings tree.
    key : str
        A dotted key.

    Returns
    -------
    bool
        Whether the key names a setting.
    """
    try:
        _resolve_key(root, key)
    except UsageError:
        return False
    return True


def changed_settings(settings, reference) -> dict:
    """``{dotted key: value}`` of the leaves of ``settings`` that differ from
    ``reference`` (both trees of dataclasses or plain dicts).

    Parameters
    ----------
    settings, reference : dataclass or dict
        The trees to compare.

    Returns
    -------
    dict of str to object
        The settings that differ, with their values in ``settings``.
    """
    ref = dict(flatten(settings_dict(reference)))
    return {k: v for k, v in flatten(settings_dict(settings)) if ref.get(k, object()) != v}


def apply_settings(root, assignments: Iterable[tuple[str, object]]):
    """``root`` (a tree of frozen dataclasses) with each ``(key, value)`` applied in
    order (later ones win); see the module docstring for keys and values.

    Parameters
    ----------
    root : dataclass
        The settings tree.
    assignments : iterable of tuple of (str, object)
        ``(dotted key, value)`` pairs.

    Returns
    -------
    dataclass
        A new tree (``root`` is not modified).

    Raises
    ------
    bayestrack.errors.UsageError
        If a key names no setting or a value has the wrong type.
    """
    for key, value in assignments:
        path = _resolve_key(root, key)
        root = _assign(root, path, value, key)
    return root
