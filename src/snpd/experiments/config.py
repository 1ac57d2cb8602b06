"""Typed, validated configuration: YAML <-> :class:`~snpd.experiments.scenario.Scenario`.

A YAML file overrides any parameter of the defaults; unknown keys and wrongly typed values are
rejected with the full key path, before anything runs. Under ``controller``, a ``neuron`` mapping
applies to both neurons and ``neuron_x`` / ``neuron_y`` override one of them.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any

import yaml

from snpd.errors import ParameterError
from snpd.experiments.scenario import Scenario
from snpd.control.formation import NeuronParams

__all__ = ["ConfigError", "scenario_from_dict", "scenario_to_dict", "load_scenario", "read_config_file", "dump_yaml", "merge"]


class ConfigError(ParameterError):
    """A configuration value is invalid; ``name`` is the full key path (``controller.neuron.R``)."""


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge; values of ``override`` win; mappings merge key by key."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def _to_plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [_to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        return value.item()
    return value


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The fully resolved scenario as plain YAML-able data (what ``config.yaml`` of a run holds)."""
    return _to_plain(s)


def dump_yaml(s: Scenario) -> str:
    return yaml.safe_dump(scenario_to_dict(s), sort_keys=False, default_flow_style=None)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_numbers(path: str, v: Any) -> Any:
    """Nested lists of numbers -> nested tuples; reject anything else."""
    if isinstance(v, (list, tuple)):
        return tuple(_check_numbers(f"{path}[{i}]", x) for i, x in enumerate(v))
    if not _is_number(v):
        raise ConfigError(path, v, "must be a number")
    if not math.isfinite(float(v)):
        raise ConfigError(path, v, "must be finite")
    return v


def _convert(path: str, hint: Any, v: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(v, dict):
            raise ConfigError(path, v, f"must be a mapping of {hint.__name__} parameters")
        return _build(hint, v, path)
    if hint is float:
        if not _is_number(v):
            raise ConfigError(path, v, "must be a number")
        return float(v)
    if hint is int:
        if not (isinstance(v, int) and not isinstance(v, bool)):
            raise ConfigError(path, v, "must be an integer")
        return v
    if hint is str:
        if not isinstance(v, str):
            raise ConfigError(path, v, "must be a string")
        return v
    if hint is dict or origin is dict:
        if not isinstance(v, dict):
            raise ConfigError(path, v, "must be a mapping")
        return v
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        if float in args and _is_number(v):
            return float(v)
        for arg in args:
            if arg is not type(None) and (arg is dict or typing.get_origin(arg) is dict) and isinstance(v, dict):
                return v
        if not isinstance(v, (list, tuple)):
            raise ConfigError(path, v, "must be a list of numbers")
        return _check_numbers(path, v)
    if origin is tuple:
        if args and typing.get_origin(args[0]) is dict:  # a list of mappings
            if not isinstance(v, (list, tuple)) or not all(isinstance(x, dict) for x in v):
                raise ConfigError(path, v, "must be a list of mappings")
            return tuple(v)
        if not isinstance(v, (list, tuple)):
            raise ConfigError(path, v, "must be a list of numbers")
        return _check_numbers(path, v)
    return v


def _build(cls: type, data: dict[str, Any], path: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    prefix = f"{path}." if path else ""
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in names:
            raise ConfigError(f"{prefix}{key}", value, f"unknown key; known keys: {', '.join(names)}")
        kwargs[key] = _convert(f"{prefix}{key}", hints[key], value)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ParameterError as exc:
        name = exc.name
        leaf = name.rsplit(".", 1)[-1]
        if not path or name.startswith(path):
            full = name  # already a full key path
        elif leaf in names:
            full = f"{prefix}{leaf}"  # a field of this mapping, named by the class itself
        else:
            full = f"{prefix}{name}"
        raise ConfigError(full, exc.value, exc.reason) from exc


def scenario_from_dict(data: dict[str, Any] | None) -> Scenario:
    """Defaults overridden by ``data`` (nested mappings), validated. Raises :class:`ConfigError`."""
    data = dict(data or {})
    if not isinstance(data, dict):
        raise ConfigError("<root>", data, "the configuration must be a mapping")
    ctrl = data.get("controller")
    if isinstance(ctrl, dict) and "neuron" in ctrl:
        ctrl = dict(ctrl)
        both = ctrl.pop("neuron")
        if not isinstance(both, dict):
            raise ConfigError("controller.neuron", both, "must be a mapping of neuron parameters")
        _build(NeuronParams, both, "controller.neuron")  # so an error names the key the user wrote
        for axis in ("neuron_x", "neuron_y"):
            own = ctrl.get(axis, {})
            if not isinstance(own, dict):
                raise ConfigError(f"controller.{axis}", own, "must be a mapping of neuron parameters")
            ctrl[axis] = merge(both, own)
        data["controller"] = ctrl
    return _build(Scenario, data, "")


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The mapping in a YAML config file (its keys may sit under a top-level ``snpd:``)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError("--config", str(p), "no such file")
    try:
        loaded = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError("--config", str(p), f"is not valid YAML: {exc}") from exc
    if loaded is None:
        loaded = {}
    if not isinstance(loaded, dict):
        raise ConfigError("--config", str(p), "must contain a mapping of parameters")
    if set(loaded) == {"snpd"} and isinstance(loaded["snpd"], dict):
        loaded = loaded["snpd"]
    return loaded


def load_scenario(path: str | Path | None, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read a YAML config file (see :func:`read_config_file`) and apply ``overrides``."""
    data = read_config_file(path) if path is not None else {}
    return scenario_from_dict(merge(data, overrides or {}))
