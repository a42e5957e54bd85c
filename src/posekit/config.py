"""Typed configuration: nested dataclasses with defaults in code, loadable from YAML.

Every command's settings are a (frozen) dataclass tree.  :func:`load_config` builds one from a
YAML file or a mapping, checking every key and type and naming the offending key path;
:func:`config_to_dict` turns it back into plain data for dumping into a results folder.

Example
-------
>>> from dataclasses import dataclass, field
>>> @dataclass(frozen=True)
... class Search:
...     backend: str = "boxing"
...     radius: float = 0.5
>>> @dataclass(frozen=True)
... class Icp:
...     max_iterations: int = 30
...     search: Search = field(default_factory=Search)
>>> load_config(Icp, {"search": {"radius": 0.3}}).search.radius
0.3
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import types
import typing
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any, TypeVar

import yaml

from posekit.errors import ConfigError

__all__ = ["commented_config", "config_to_dict", "dump_config", "field_docs", "load_config", "override"]

C = TypeVar("C")


#: A number with an exponent but no decimal point (``1e-5``, ``2E+3``): YAML 1.2 reads it as a
#: float, PyYAML (YAML 1.1) as a string.
_EXPONENT_FLOAT = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+")


def _convert(value: Any, annotation: Any, where: str) -> Any:
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if annotation is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in args:
            if option is type(None):
                continue
            try:
                return _convert(value, option, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: value {value!r} does not fit {annotation}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: expected one of {list(args)}, got {value!r}")
        return value
    if isinstance(annotation, type) and dataclasses.is_dataclass(annotation):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping of {annotation.__name__} settings, got {value!r}")
        return _build(annotation, value, where)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
            return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        items = [_convert(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return dict(value)
    if annotation is float:
        if isinstance(value, str) and _EXPONENT_FLOAT.fullmatch(value):
            return float(value)  # "1e-5": a float in YAML 1.2, a string to PyYAML's YAML 1.1 resolver
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if isinstance(annotation, type) and isinstance(value, annotation):
        return value
    raise ConfigError(f"{where}: cannot read {value!r} as {annotation}")


def _build(cls: type[C], data: Mapping[str, Any], where: str) -> C:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where or cls.__name__}: unknown setting(s) {unknown}; known: {sorted(fields)}"
        )
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _convert(value, hints[name], f"{where}.{name}" if where else name)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from exc


def read_yaml_mapping(path: str | PathLike[str], what: str = "file") -> dict[str, Any] | None:
    """The top-level mapping of a YAML file (``None`` when empty); errors name the file and line.

    Raises
    ------
    ConfigError
        The file cannot be read, is not valid YAML, or holds something other than a mapping.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc.strerror})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}{line}: invalid YAML ({getattr(exc, 'problem', exc)})") from exc
    if data is None:
        return None
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a mapping at the top level of the {what}, got {type(data).__name__}")
    return dict(data)


def load_config(cls: type[C], source: str | PathLike[str] | Mapping[str, Any] | None = None) -> C:
    """Build a config of type ``cls`` from defaults overridden by ``source``.

    Parameters
    ----------
    cls
        A dataclass type whose fields all have defaults.
    source
        ``None`` (defaults), a mapping, or the path of a YAML file holding a mapping.
    """
    if source is None:
        return cls()
    if isinstance(source, Mapping):
        return _build(cls, source, "")
    path = Path(source)
    data = read_yaml_mapping(path, "config file")
    if data is None:
        return cls()
    try:
        return _build(cls, data, "")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


def override(config: C, dotted: Mapping[str, Any]) -> C:
    """Return a copy of ``config`` with ``{"search.radius": 0.3}``-style overrides applied."""
    data = config_to_dict(config)
    for key, value in dotted.items():
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"{key}: '{part}' is not a group of settings")
            node = node[part]
        if parts[-1] not in node:
            raise ConfigError(f"{key}: unknown setting; known here: {sorted(node)}")
        node[parts[-1]] = value
    return _build(type(config), data, "")


def config_to_dict(config: Any) -> dict[str, Any]:
    """Plain nested dict (lists for tuples) of a dataclass config."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if hasattr(value, "item") and type(value).__module__ == "numpy":
            return value.item()  # numpy scalars (e.g. np.radians(...)) as plain numbers
        return value

    return plain(config)


def dump_config(config: Any) -> str:
    """YAML text of a config, loadable again by :func:`load_config`."""
    return yaml.safe_dump(config_to_dict(config), sort_keys=False)


_DOC_SECTIONS = ("Attributes", "Parameters")


def field_docs(cls: type) -> dict[str, str]:
    """The one-line description of each field of a dataclass, from its numpydoc docstring.

    Reads the ``Attributes`` (or ``Parameters``) section: a line holding a field's name, then its
    indented description, of which the first sentence is kept.  A field the docstring leaves out
    takes the comment on its line in the source (``radius: float = 0.5  # m, search radius``);
    fields with neither are left out.
    """
    lines = inspect.cleandoc(cls.__doc__ or "").splitlines()
    names = {f.name for f in dataclasses.fields(cls)}
    docs: dict[str, str] = {}
    in_section, current, text = False, "", list[str]()

    def flush() -> None:
        if current and text:
            sentence = " ".join(text).split(". ")[0].strip()
            docs[current] = sentence.rstrip(".")

    for i, line in enumerate(lines):
        stripped = line.strip()
        underline = i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}
        if underline:
            flush()
            in_section, current, text = stripped in _DOC_SECTIONS, "", []
            continue
        if not in_section or set(stripped) == {"-"}:
            continue
        name = stripped.split(":")[0].strip()
        if stripped and not line.startswith(" " * 8) and name in names:
            flush()
            current, text = name, []
        elif current and stripped:
            text.append(stripped)
    flush()
    for name, comment in _field_comments(cls).items():
        docs.setdefault(name, comment)
    return docs


def _field_comments(cls: type) -> dict[str, str]:
    """The comment on each field's line in the class's source (``name: type = value  # text``),
    for fields the docstring does not describe; empty when the source cannot be read."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    names = {f.name for f in dataclasses.fields(cls)}
    comments: dict[str, str] = {}
    for line in source.splitlines():
        head, sep, comment = line.partition("#")
        name = head.strip().split(":")[0].strip()
        text = comment.lstrip(":").strip()
        if sep and name in names and ":" in head and text and '"' not in head and "'" not in head:
            comments.setdefault(name, text.rstrip(". "))
    return comments


def commented_config(config: Any) -> str:
    """YAML text of a config with each field's description as a comment above it.

    The text loads back with :func:`load_config` to the same config (comments are ignored).
    """
    out: list[str] = []

    def walk(value: Any, indent: str) -> None:
        docs = field_docs(type(value))
        for f in dataclasses.fields(value):
            item = getattr(value, f.name)
            if f.name in docs:
                out.append(f"{indent}# {docs[f.name]}")
            if dataclasses.is_dataclass(item) and not isinstance(item, type):
                out.append(f"{indent}{f.name}:")
                walk(item, indent + "  ")
                continue
            text = yaml.safe_dump({f.name: config_to_dict(item)}, sort_keys=False, width=10**6).rstrip()
            out.extend(indent + line for line in text.splitlines())

    walk(config, "")
    return "\n".join(out) + "\n"
