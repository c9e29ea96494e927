"""YAML configs with ``key.sub=value`` command-line overrides, checked against a schema.

A config is a nested dict. Overrides may only set keys the default config has, except
inside ``env`` (any PandaHuman-v0 option), ``shield`` (any InvarianceShield option, both
checked by building the env) and ``ppo`` (any SB3 PPO keyword, checked against PPO's
signature).
"""

from __future__ import annotations

import copy
import inspect
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from safe_invariance_env.envs.panda_human import PandaHumanConfig
from safe_invariance_env.errors import ConfigError as ConfigError

#: Sections whose keys are open (validated elsewhere, not against the default config).
OPEN_SECTIONS = ("env", "shield", "ppo")


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; missing files and syntax errors raise :class:`ConfigError`."""
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"config file not found: {file}")
    try:
        data = yaml.safe_load(file.read_text()) or {}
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
            value = yaml.safe_load(text)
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
    """Raise :class:`ConfigError` for an env option PandaHuman-v0 does not have."""
    try:
        PandaHumanConfig.from_options(options)
    except (ValueError, TypeError) as error:
        raise ConfigError(f"env: {error}") from None


def check_ppo_options(options: Mapping[str, Any]) -> None:
    """Raise :class:`ConfigError` for a keyword SB3's PPO does not take."""
    from stable_baselines3 import PPO

    valid = set(inspect.signature(PPO.__init__).parameters) - {"self", "policy", "env"}
    unknown = sorted(set(options) - valid)
    if unknown:
        raise ConfigError(f"ppo: unknown option(s) {unknown}; valid: {sorted(valid)}")


def dump(config: Mapping[str, Any], path: str | Path) -> None:
    """Write the resolved config as YAML."""
    Path(path).write_text(yaml.safe_dump(dict(config), sort_keys=False))
