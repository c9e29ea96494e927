"""YAML configs with ``key.sub=value`` command-line overrides, checked against a schema.

A config is a nested dict. Overrides may only set keys the default config has, except
inside the :data:`OPEN_SECTIONS`: ``env`` (any PandaHuman-v1 option), ``shield`` (any
InvarianceShield option, both checked by building the env) and ``ppo`` (the trainer's
keywords, checked by the trainer: ``agents/ppo_options.py`` for SB3 PPO).
:func:`check_keywords` checks a section against the signature of the function it is
passed to.

Values are typed by :func:`check` against a type such as ``int``, ``list[int] | None`` or
``Annotated[int, Range(low=1)]``; YAML is read with YAML 1.2 scalars, so only ``true`` and
``false`` are booleans (not ``yes``, ``on``) and ``1e-4`` is a number.
"""

from __future__ import annotations

import argparse
import copy
import inspect
import math
import re
import sys
import types
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Union, get_args, get_origin

import yaml

from safe_invariance_env.envs.panda_human import PandaHumanConfig
from safe_invariance_env.errors import ConfigError as ConfigError
from safe_invariance_env.errors import SafeInvarianceError

#: Sections whose keys are open (validated elsewhere, not against the default config).
OPEN_SECTIONS = ("env", "shield", "ppo")


class _Yaml12Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2 booleans and floats (YAML 1.1 reads ``on`` as
    true and ``1e-4`` as a string)."""


_Yaml12Loader.yaml_implicit_resolvers = {
    first: [
        (tag, pattern)
        for tag, pattern in resolvers
        if tag not in ("tag:yaml.org,2002:bool", "tag:yaml.org,2002:float")
    ]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF")
)
_Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$""",
        re.VERBOSE,
    ),
    list("-+0123456789."),
)


def parse_yaml(text: str) -> Any:
    """``text`` as YAML 1.2 (see :class:`_Yaml12Loader`)."""
    return yaml.load(text, Loader=_Yaml12Loader)  # a SafeLoader subclass: no objects


@dataclass(frozen=True)
class Range:
    """Bounds of a number, used as ``Annotated[int, Range(low=1)]``."""

    low: float | None = None
    high: float | None = None
    low_exclusive: bool = False

    def __contains__(self, value: float) -> bool:
        above = self.low is None or (value > self.low if self.low_exclusive else value >= self.low)
        return above and (self.high is None or value <= self.high)

    def __str__(self) -> str:
        if self.low is not None and self.high is not None:
            return f"in {'(' if self.low_exclusive else '['}{self.low:g}, {self.high:g}]"
        if self.low is not None:
            return f"{'>' if self.low_exclusive else '>='} {self.low:g}"
        return f"<= {self.high:g}"


PositiveInt = Annotated[int, Range(low=1)]
NonNegativeInt = Annotated[int, Range(low=0)]
PositiveFloat = Annotated[float, Range(low=0, low_exclusive=True)]
NonNegativeFloat = Annotated[float, Range(low=0)]
Fraction = Annotated[float, Range(low=0, high=1)]

#: Types a YAML value can have, with their description (singular, plural).
_SCALARS: dict[Any, tuple[str, str]] = {
    bool: ("true or false", "booleans"),
    int: ("an integer", "integers"),
    float: ("a finite number", "finite numbers"),
    str: ("a string", "strings"),
    type(None): ("null", "nulls"),
}


class _Mismatch(Exception):
    """``value`` at ``name`` is not of type ``expected``."""

    def __init__(self, name: str, value: Any, expected: Any) -> None:
        super().__init__(name)
        self.name, self.value, self.expected = name, value, expected

    def message(self) -> str:
        return f"expected {describe(self.expected)}, got {self.value!r}"


def describe(expected: Any, plural: bool = False) -> str:
    """``expected`` in words: ``Annotated[int, Range(low=1)]`` → "an integer >= 1"."""
    origin, args = get_origin(expected), get_args(expected)
    if origin is Annotated:
        bounds = " ".join(str(extra) for extra in args[1:] if isinstance(extra, Range))
        return f"{describe(args[0], plural)} {bounds}".strip()
    if origin in (Union, types.UnionType):
        words = [describe(a, plural) for a in _settable(args)] or [describe(args[0], plural)]
        return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} or {words[-1]}"
    if expected in _SCALARS:
        return _SCALARS[expected][plural]
    if origin in (list, Sequence) or expected is list:
        item = describe(args[0], plural=True) if args else "values"
        return f"{'lists' if plural else 'a list'} of {item}"
    if origin in (dict, Mapping) or expected is dict:
        if args and args[1] is not Any:
            item = f"{describe(args[0], True)} to {describe(args[1], True)}"
            return f"{'mappings' if plural else 'a mapping'} of {item}"
        return "mappings" if plural else "a mapping"
    if origin is type:
        return f"a {getattr(args[0], '__name__', args[0])} class (not settable in a config)"
    return f"a {getattr(expected, '__name__', expected)} (not settable in a config)"


def _settable(alternatives: Sequence[Any]) -> list[Any]:
    """The alternatives of a union that a YAML value can be (no functions, no classes)."""
    return [a for a in alternatives if get_origin(a) not in (type, Callable) and a is not Callable]


def _conform(name: str, value: Any, expected: Any) -> Any:
    origin, args = get_origin(expected), get_args(expected)
    if expected is Any:
        return value
    if origin is Annotated:
        try:
            conformed = _conform(name, value, args[0])
        except _Mismatch as mismatch:
            if mismatch.name != name:
                raise
            raise _Mismatch(name, value, expected) from None  # name the bounds too
        if any(isinstance(r, Range) and conformed not in r for r in args[1:]):
            raise _Mismatch(name, value, expected)
        return conformed
    if origin in (Union, types.UnionType):
        nested = None
        for alternative in _settable(args):
            try:
                return _conform(name, value, alternative)
            except _Mismatch as mismatch:
                if mismatch.name != name:  # the value has this shape; a part of it is wrong
                    nested = nested or mismatch
        raise nested or _Mismatch(name, value, expected)
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if expected is bool and isinstance(value, bool):
        return value
    if expected is int and number and isinstance(value, int):
        return value
    if expected is float and number and math.isfinite(value):
        return float(value)
    if expected in (str, type(None)) and isinstance(value, expected):
        return value
    if (origin in (list, Sequence) or expected is list) and isinstance(value, list | tuple):
        item = args[0] if args else Any
        return [_conform(f"{name}[{i}]", v, item) for i, v in enumerate(value)]
    if (origin in (dict, Mapping) or expected is dict) and isinstance(value, Mapping):
        key_type, item = args if args else (Any, Any)
        return {
            _conform(f"{name} key", k, key_type): _conform(f"{name}.{k}", v, item)
            for k, v in value.items()
        }
    raise _Mismatch(name, value, expected)


def check(name: str, value: Any, expected: Any) -> Any:
    """``value`` if it is of type ``expected`` (ints become floats where floats are
    expected), else :class:`ConfigError` "<name>: expected <type>, got <value>"."""
    try:
        return _conform(name, value, expected)
    except _Mismatch as mismatch:
        raise ConfigError(f"{mismatch.name}: {mismatch.message()}") from None


def check_schema(config: Mapping[str, Any], schema: Mapping[str, Any], where: str = "") -> dict:
    """``config`` with every key of ``schema`` it has checked by :func:`check` (a nested
    mapping in ``schema`` checks a section); keys outside ``schema`` are kept as they are."""
    out = dict(config)
    for key, expected in schema.items():
        if key not in out:
            continue
        if isinstance(expected, Mapping):
            section = check(f"{where}{key}", out[key], dict[str, Any])
            out[key] = check_schema(section, expected, f"{where}{key}.")
        else:
            out[key] = check(f"{where}{key}", out[key], expected)
    return out


def argument_type(expected: Any) -> Callable[[str], Any]:
    """An argparse ``type=`` that reads the text as YAML and checks it like :func:`check`,
    so a bad command-line value is refused while the arguments are parsed."""

    def parse(text: str) -> Any:
        try:
            return _conform("", parse_yaml(text), expected)
        except (_Mismatch, yaml.YAMLError):
            raise argparse.ArgumentTypeError(
                f"expected {describe(expected)}, got {text!r}"
            ) from None

    parse.__name__ = describe(expected)  # argparse names the type in some messages
    return parse


def parameter_types(function: Callable[..., Any]) -> dict[str, Any]:
    """The parameters of ``function`` and their annotated types, each resolved alone:
    ``typing.get_type_hints`` fails for the whole signature when one annotation names a type
    imported only for type checkers (SB3 does this); such an annotation becomes ``Any``."""
    namespace = vars(sys.modules[function.__module__])
    out: dict[str, Any] = {}
    for name, parameter in inspect.signature(function).parameters.items():
        annotation = parameter.annotation
        if annotation is inspect.Parameter.empty:
            annotation = Any
        elif isinstance(annotation, str):
            try:
                annotation = eval(annotation, namespace)  # as typing.get_type_hints does
            except NameError:
                annotation = Any
        out[name] = annotation
    return out


def check_keywords(
    where: str,
    options: Mapping[str, Any],
    function: Callable[..., Any],
    reserved: Collection[str] = (),
    narrowed: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """``options`` as keywords of ``function``: unknown and ``reserved`` names are errors,
    values are checked against ``narrowed[name]`` or else the parameter's annotation."""
    hints = parameter_types(function)
    valid = sorted(set(hints) - {"self", *reserved})
    taken = sorted(set(options) & set(reserved))
    if taken:
        raise ConfigError(f"{where}: {taken} cannot be set here (set from the rest of the config)")
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ConfigError(f"{where}: unknown option(s) {unknown}; valid: {valid}")
    narrowed = narrowed or {}
    return {
        key: check(f"{where}.{key}", value, narrowed.get(key, hints[key]))
        for key, value in options.items()
    }


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; missing files and syntax errors raise :class:`ConfigError`."""
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"config file not found: {file}")
    try:
        data = parse_yaml(file.read_text()) or {}
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(
            f"{file}: invalid YAML{where}: {getattr(error, 'problem', error)}"
        ) from None
    if not isinstance(data, dict):
        raise ConfigError(
            f"{file}: expected a mapping of keys to values, got {type(data).__name__}"
        )
    return data


def merge(base: Mapping[str, Any], update: Mapping[str, Any], where: str = "") -> dict[str, Any]:
    """``base`` with ``update`` applied recursively; unknown keys raise :class:`ConfigError`."""
    out = copy.deepcopy(dict(base))
    for key, value in update.items():
        name = f"{where}{key}"
        if where == "" and key in OPEN_SECTIONS:
            if not isinstance(value, Mapping):
                raise ConfigError(f"{name}: expected a mapping, got {value!r}")
            out[key] = {**out.get(key, {}), **value}
            continue
        if key not in out:
            raise ConfigError(f"unknown config key {name!r}; valid keys here: {sorted(out)}")
        if isinstance(out[key], Mapping) and isinstance(value, Mapping):
            out[key] = merge(out[key], value, f"{name}.")
        else:
            out[key] = value
    return out


def parse_overrides(overrides: Sequence[str]) -> dict[str, Any]:
    """``["a.b=1", "c=[1, 2]"]`` → ``{"a": {"b": 1}, "c": [1, 2]}`` (values parsed as YAML)."""
    out: dict[str, Any] = {}
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"override {item!r}: expected KEY=VALUE, e.g. ppo.learning_rate=1e-4")
        try:
            value = parse_yaml(text)
        except yaml.YAMLError:
            raise ConfigError(f"override {item!r}: value is not valid YAML") from None
        node = out
        *parents, leaf = key.strip().split(".")
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {part!r} is set twice")
        node[leaf] = value
    return out


def check_env_options(options: Mapping[str, Any]) -> None:
    """Raise :class:`ConfigError` for an env option PandaHuman-v1 does not have."""
    try:
        PandaHumanConfig.from_options(options)
    except SafeInvarianceError as error:
        raise ConfigError(f"env: {error}") from None


def dumps(config: Mapping[str, Any]) -> str:
    """The resolved config as YAML text."""
    return yaml.safe_dump(dict(config), sort_keys=False)


def dump(config: Mapping[str, Any], path: str | Path) -> None:
    """Write the resolved config as YAML."""
    Path(path).write_text(dumps(config))
